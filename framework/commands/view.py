"""``depal view``: open a recording in the Rerun viewer, or say how to where there is no display."""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from framework.errors import CaptureError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open a recording in the Rerun viewer",
                       description="Open a depal .rrd recording in the Rerun viewer (rerun-sdk's 'rerun').")
    p.add_argument("recording", metavar="FILE.rrd", help="the recording")
    p.set_defaults(func=main)


def has_display() -> bool:
    """A local viewer window can open: macOS or Windows, or an X11/Wayland display is set."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_executable() -> str | None:
    """The ``rerun`` command next to this Python (the venv), else on PATH."""
    local = Path(sys.executable).with_name("rerun")
    return str(local) if local.is_file() else shutil.which("rerun")


def main(args: argparse.Namespace) -> int:
    import rerun

    path = Path(args.recording)
    if not path.is_file():
        raise CaptureError(path, "recording not found")
    exe = viewer_executable()
    version = rerun.__version__
    if exe is None or not has_display():
        why = "no display found (DISPLAY/WAYLAND_DISPLAY unset)" if exe else "the 'rerun' viewer is not installed"
        print(f"{why}. To look at {path}:\n"
              f"  - on a machine with a display and rerun-sdk=={version}: rerun {path}\n"
              f"  - or serve it to a browser from here: rerun --web-viewer {path} (then open the printed URL)")
        return 0
    print(f"opening {path} in the Rerun viewer {version}")
    return subprocess.call([exe, str(path)])
