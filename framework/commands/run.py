"""``depal run``: run a config on capture directories and write result.json files."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from framework.errors import DepalError, OutputExistsError

if TYPE_CHECKING:
    from framework.config import RecordingSpec
    from framework.engine import Engine
    from framework.recording import RerunRecorder


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a config on capture directories, write result.json",
                       description="Run the pipeline on one or more capture directories (FORMATS.md).")
    p.add_argument("scenes", nargs="+", metavar="SCENE_DIR", help="capture directories")
    p.add_argument("--config", help="pipeline YAML (default: configs/default.yaml)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--out", help="result file (one scene only; default SCENE_DIR/result.json)")
    out.add_argument("--out-dir", help="write DIR/<scene>.json for each scene")
    p.add_argument("--overwrite", action="store_true", help="replace existing result files")
    p.add_argument("--quiet", action="store_true", help="do not print the item table")
    p.add_argument("--frame", choices=("camera", "pallet"), default="camera",
                   help="frame of the printed positions: camera (default) or the pallet frame set by the "
                        "config's cell.pallet_from_camera (result.json stays in the camera frame, FORMATS.md)")
    p.add_argument("--record", nargs="?", const="", default=None, metavar="FILE.rrd",
                   help="record every stage to a Rerun file (default recordings/<scene>-<UTC time>.rrd; "
                        "several scenes go into one file); the config's recording: section also turns it on")
    p.set_defaults(func=main)


def recording_path(args: argparse.Namespace, spec: RecordingSpec, first_scene: Path) -> Path | None:
    """Where to record, or None: ``--record FILE`` beats the config's ``recording.path``; either
    ``--record`` or ``recording.enabled`` turns it on; the default is
    ``recordings/<scene>-<UTC time>.rrd``."""
    from datetime import UTC, datetime

    enabled = args.record is not None or spec.enabled
    if not enabled:
        return None
    if args.record:
        return Path(args.record)
    if spec.path:
        return Path(spec.path)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path("recordings") / f"{first_scene.resolve().name}-{stamp}.rrd"


def output_path(scene: Path, args: argparse.Namespace) -> Path:
    if args.out:
        return Path(args.out)
    if args.out_dir:
        return Path(args.out_dir) / f"{scene.resolve().name}.json"
    return scene / "result.json"


def main(args: argparse.Namespace) -> int:
    import sys

    from framework.commands.common import resolve_config
    from framework.engine import Engine

    scenes = [Path(s) for s in args.scenes]
    if args.out and len(scenes) > 1:
        raise DepalError("--out takes one scene; use --out-dir DIR for several")
    outs = [output_path(s, args) for s in scenes]
    first_for: dict[Path, Path] = {}
    for scene, o in zip(scenes, outs, strict=True):
        other = first_for.setdefault(o.resolve(), scene)
        if other is not scene:
            raise DepalError(f"scenes {other} and {scene} would both write {o}; give each scene once, "
                             "with distinct directory names")
    if not args.overwrite:
        for o in outs:
            if o.exists():
                raise OutputExistsError(o)
    engine = Engine.from_file(resolve_config(args.config))
    record_path = recording_path(args, engine.loaded.config.recording, scenes[0])
    if record_path is not None and record_path.exists():
        raise OutputExistsError(record_path)
    recorder = None
    if record_path is not None:
        from framework.recording import RerunRecorder

        recorder = RerunRecorder(record_path, engine.loaded.config.recording)
    try:
        failed = _run_all(args, engine, scenes, outs, recorder)
    finally:
        if recorder is not None and recorder.close() is not None:
            print(f"recording ({recorder.steps} scene(s)) -> {record_path}", file=sys.stderr)
    return failed


def _run_all(args: argparse.Namespace, engine: Engine, scenes: list[Path], outs: list[Path],
             recorder: RerunRecorder | None) -> int:
    import sys

    from framework.commands.common import item_table
    from framework.io import load_capture, write_result

    observers = [recorder] if recorder is not None else []
    failed: list[tuple[Path, str]] = []
    for index, (scene, out) in enumerate(zip(scenes, outs, strict=True)):
        try:
            capture = load_capture(scene)
            result = engine.run(capture, index=index, observers=observers)
            write_result(out, result, overwrite=args.overwrite)
        except DepalError as exc:
            if len(scenes) == 1:
                raise
            failed.append((scene, str(exc)))
            print(f"depal: error: {exc}", file=sys.stderr)
            continue
        if not args.quiet:
            frame = engine.loaded.config.cell.transform() if getattr(args, "frame", "camera") == "pallet" else None
            print(item_table(result, frame_from_camera=frame))
            print(f"  -> {out}")
    if failed:
        print(f"depal: {len(failed)} of {len(scenes)} scene(s) failed:", file=sys.stderr)
        for scene, msg in failed:
            print(f"  {scene}: {msg}", file=sys.stderr)
        return 1
    return 0
