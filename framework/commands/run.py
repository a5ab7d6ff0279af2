"""``depal run``: run a config on capture directories and write result.json files."""

from __future__ import annotations

import argparse
from pathlib import Path

from framework.errors import DepalError, OutputExistsError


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
    p.set_defaults(func=main)


def output_path(scene: Path, args: argparse.Namespace) -> Path:
    if args.out:
        return Path(args.out)
    if args.out_dir:
        return Path(args.out_dir) / f"{scene.resolve().name}.json"
    return scene / "result.json"


def main(args: argparse.Namespace) -> int:
    import sys

    from framework.commands.common import item_table, resolve_config
    from framework.engine import Engine
    from framework.io import load_capture, write_result

    scenes = [Path(s) for s in args.scenes]
    if args.out and len(scenes) > 1:
        raise DepalError("--out takes one scene; use --out-dir DIR for several")
    outs = [output_path(s, args) for s in scenes]
    if not args.overwrite:
        for o in outs:
            if o.exists():
                raise OutputExistsError(o)
    engine = Engine.from_file(resolve_config(args.config))
    failed: list[tuple[Path, str]] = []
    for index, (scene, out) in enumerate(zip(scenes, outs, strict=True)):
        try:
            capture = load_capture(scene)
            result = engine.run(capture, index=index)
            write_result(out, result, overwrite=args.overwrite)
        except DepalError as exc:
            if len(scenes) == 1:
                raise
            failed.append((scene, str(exc)))
            print(f"depal: error: {exc}", file=sys.stderr)
            continue
        if not args.quiet:
            print(item_table(result))
            print(f"  -> {out}")
    if failed:
        print(f"depal: {len(failed)} of {len(scenes)} scene(s) failed:", file=sys.stderr)
        for scene, msg in failed:
            print(f"  {scene}: {msg}", file=sys.stderr)
        return 1
    return 0
