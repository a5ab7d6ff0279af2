"""``depal demo``: render the bundled demo layout, run a config on it, print the items and their
score against the demo's exact ground truth, and write a Rerun recording of every stage."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from framework.commands.common import PACKAGE_ROOT

DEMO_LAYOUT = PACKAGE_ROOT / "configs" / "layouts" / "demo.yaml"
DEMO_RECORDING = Path("recordings") / "demo.rrd"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the default config on the bundled demo scene and score it",
                       description="Render configs/layouts/demo.yaml (mixed cartons and two adjacent bottle "
                                   "packs), run a config on it, print the items and the paper's score against "
                                   "the exact ground truth, and record every stage to recordings/demo.rrd.")
    p.add_argument("--config", help="pipeline YAML (default: configs/default.yaml)")
    p.add_argument("--layout", default=str(DEMO_LAYOUT), help="scene layout YAML (default: the demo layout)")
    p.add_argument("--record", default=str(DEMO_RECORDING), metavar="FILE.rrd",
                   help="recording file (default recordings/demo.rrd; an existing file is kept and a "
                        "time-stamped name used instead unless --overwrite)")
    p.add_argument("--no-record", action="store_true", help="do not write a recording")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording file")
    p.add_argument("--save-scene", metavar="DIR", help="also write the rendered capture and gt.json to DIR")
    p.set_defaults(func=main)


def recording_target(args: argparse.Namespace) -> Path | None:
    """The recording path: the requested one, or a time-stamped sibling when it exists."""
    if args.no_record:
        return None
    path = Path(args.record)
    if path.exists():
        if args.overwrite:
            path.unlink()
        else:
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            path = path.with_name(f"{path.stem}-{stamp}{path.suffix}")
    return path


def main(args: argparse.Namespace) -> int:
    from framework.commands.common import item_table, resolve_config
    from framework.engine import Engine
    from framework.evaluation import score_scene
    from framework.evaluation.summary import category_order, summarise
    from framework.io import write_capture, write_gt

    engine = Engine.from_file(resolve_config(args.config))
    source_cls = engine.registry.get("scene_source", "synthetic").cls
    source = source_cls(source_cls.Params(layout_file=str(args.layout)), seed=0)
    scene = source.generate(0)
    capture = scene.capture
    if args.save_scene:
        write_capture(args.save_scene, capture, sensor=scene.sensor, overwrite=args.overwrite)
        write_gt(Path(args.save_scene) / "gt.json", list(scene.ground_truth), overwrite=args.overwrite)
    record_path = recording_target(args)
    recorder = None
    if record_path is not None:
        from framework.recording import RerunRecorder

        recorder = RerunRecorder(record_path, engine.loaded.config.recording)
    try:
        result = engine.run(capture, observers=[recorder] if recorder is not None else [])
    finally:
        if recorder is not None:
            recorder.close()
    print(item_table(result))
    score = score_scene(scene.ground_truth, result, capture.camera, scene="demo")
    summary = summarise(engine.loaded.files[-1], [score], category_order(score.categories))
    print("score (recognised when the IoU of projected top-face rectangles >= 0.5):")
    for cat, stats in summary.categories.items():
        print(f"  {cat:<12} {stats.cell()}")
    print(f"  false positives: {score.false_positives}, merges: {score.merges}, splits: {score.splits}")
    if record_path is not None:
        print(f"recording -> {record_path}  (view it with: depal view {record_path})", file=sys.stderr)
    return 0
