"""Peak memory of one pipeline run in a fresh process, so that nothing else the benchmark did
(rendering, other sizes) raises the high-water mark.

``python -m framework.bench.memprobe SCENE_DIR CONFIG`` loads the capture directory, builds the
engine, notes the start-up high-water mark, then runs the capture twice, each time after
resetting the mark to the current RSS where the OS allows (Linux ``clear_refs``): the first
run of a process (lazy initialisation included, as a cell sees after a restart) and a second,
steady one. It prints one JSON line: ``startup_peak_rss_mib``, ``first_run_peak_rss_mib``,
``first_run_increase_mib``, ``rss_before_run_mib``, ``rss_peak_mib`` (the process's own
high-water mark after the second run: Linux VmHWM, the figure ``getrusage`` gives for the
process's address space; ``getrusage`` itself would include the parent's mark at the fork),
``run_increase_mib``, ``peak_reset`` (False: the peaks may be the start-up one), ``total_ms``
(second run), ``items``, ``width``, ``height``. :func:`probe` starts it and parses that line.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from framework.errors import DepalError
from framework.types import Capture


def probe(capture: Capture, config: Path, timeout_s: float = 1800.0) -> dict[str, Any]:
    """Write ``capture`` to a temporary directory and measure one run of it in a child process."""
    from framework.io import write_capture

    with tempfile.TemporaryDirectory(prefix="depal-memprobe-") as tmp:
        scene = Path(tmp) / capture.name
        write_capture(scene, capture, intensity_bits=16)
        proc = subprocess.run([sys.executable, "-m", "framework.bench.memprobe", str(scene), str(config)],
                              capture_output=True, text=True, timeout=timeout_s, check=False)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-3:]
        raise DepalError(f"memory probe of {capture.name} failed (exit {proc.returncode}): {' | '.join(tail)}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _measured_run(engine: Any, capture: Capture, startup: float) -> tuple[float, float, bool, Any]:
    """(RSS before, RSS high-water mark after, whether the mark was reset, result) of one run."""
    from framework.bench.timing import current_rss_mib, fresh, own_peak_rss_mib, reset_peak_rss

    reset = reset_peak_rss()
    before = current_rss_mib() if reset else None
    result = engine.run(fresh(capture))
    return (before if before is not None else startup), own_peak_rss_mib(), reset, result


def main(argv: list[str]) -> int:
    from framework.bench.timing import own_peak_rss_mib
    from framework.engine import Engine
    from framework.io import load_capture

    scene_dir, config = argv
    engine = Engine.from_file(config)
    capture = load_capture(scene_dir)
    startup = own_peak_rss_mib()
    first_before, first_peak, reset, _ = _measured_run(engine, capture, startup)
    before, peak, reset2, result = _measured_run(engine, capture, startup)
    print(json.dumps({"startup_peak_rss_mib": round(startup, 1),
                      "first_run_peak_rss_mib": round(first_peak, 1),
                      "first_run_increase_mib": round(first_peak - first_before, 1),
                      "rss_before_run_mib": round(before, 1), "rss_peak_mib": round(peak, 1),
                      "run_increase_mib": round(peak - before, 1), "peak_reset": reset and reset2,
                      "total_ms": round(float(result.timing_ms.get("total", 0.0)), 1), "items": len(result.items),
                      "width": capture.camera.width, "height": capture.camera.height}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
