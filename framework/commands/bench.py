"""``depal bench``: latency per stage (median and p95 over repeated in-process runs), memory,
recording overhead, size and item sweeps, and an Open3D-only peer baseline on the same captures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from framework.errors import DepalError, OutputExistsError

QUICK = {"scenes": 1, "repeats": 2, "resolutions": ["160x128", "320x256"], "items": [4], "scene_scale": 0.25,
         "large": "640x480"}
"""``--quick`` defaults (CI smoke use); explicit arguments override them."""
FULL = {"scenes": 5, "repeats": 5, "resolutions": ["640x480", "1280x1024", "2064x1544"], "items": [4, 16, 48],
        "scene_scale": 1.0, "large": "4096x3000"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench", help="time every stage (median, p95), memory, recording overhead, sweeps, Open3D peer baseline",
        description="Render synthetic scenes (or load --dataset), warm up (one untimed run per scene), then run the "
                    "pipeline in-process several times per scene with no observer, with a disabled recorder and "
                    "(--record) recording to a temporary file; print per-stage median and p95 ms, peak memory, "
                    "a size sweep (same layout at several resolutions, same field of view), an item sweep, and an "
                    "Open3D-only baseline (voxel grid, floor plane, DBSCAN, plane + rectangle per cluster) timed and "
                    "scored on the same captures. Timings depend on the machine and its load: compare numbers from "
                    "one run.")
    p.add_argument("--config", help="pipeline YAML (default: configs/default.yaml)")
    p.add_argument("--dataset", metavar="DIR", help="time scenes of a dataset directory (capture + gt.json) instead "
                                                    "of rendering random synthetic ones")
    p.add_argument("--scenes", type=int, help=f"scenes to time (default {FULL['scenes']}, quick {QUICK['scenes']})")
    p.add_argument("--repeats", type=int, help=f"timed runs per scene and mode (default {FULL['repeats']})")
    p.add_argument("--resolution", nargs="+", metavar="WxH",
                   help=f"size sweep resolutions (default {' '.join(FULL['resolutions'])})")
    p.add_argument("--items", nargs="+", type=int, metavar="N",
                   help=f"item sweep counts (default {' '.join(map(str, FULL['items']))})")
    p.add_argument("--large", metavar="WxH", help=f"large capture whose peak RSS is measured (default {FULL['large']})")
    p.add_argument("--no-large", action="store_true", help="skip the large-capture memory probe")
    p.add_argument("--scene-scale", type=float, help="image scale of the random synthetic scenes (default 1.0 = "
                                                     "1280x1024; quick 0.25)")
    p.add_argument("--mix", default="table1", help="synthetic mix of the random scenes (default table1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic scenes and of the peer's RANSAC")
    p.add_argument("--record", action="store_true", help="also time recording to a Rerun file (temp dir, deleted)")
    p.add_argument("--json", metavar="OUT", help="write every figure to this JSON file (atomically)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.add_argument("--quick", action="store_true", help="small and fast (CI smoke): 1 scene at scale 0.25, 2 repeats, "
                                                        "sweeps at 160x128 and 320x256 with 4 items, 640x480 probe")
    p.set_defaults(func=main)


def _pick(args: argparse.Namespace, name: str, dest: str | None = None) -> object:
    value = getattr(args, dest or name)
    if value is not None:
        return value
    return (QUICK if args.quick else FULL)[name]


def options_from_args(args: argparse.Namespace):  # noqa: ANN201 - imported lazily
    """The :class:`~framework.bench.runner.BenchOptions` of the command line."""
    from framework.bench.runner import BenchOptions
    from framework.bench.scenes import parse_resolution
    from framework.commands.common import resolve_config

    scenes, repeats = int(_pick(args, "scenes")), int(_pick(args, "repeats"))
    if scenes < 1 or repeats < 1:
        raise DepalError("--scenes and --repeats must be >= 1")
    items = tuple(int(n) for n in _pick(args, "items"))
    if any(n < 1 or n > 200 for n in items):
        raise DepalError(f"--items: counts must be within 1..200, got {list(items)}")
    scale = float(_pick(args, "scene_scale"))
    if not 0.05 < scale <= 2.0:
        raise DepalError(f"--scene-scale must be within (0.05, 2], got {scale}")
    config = resolve_config(args.config)
    if not config.is_file():
        raise DepalError(f"{config}: config file not found")
    large = None if args.no_large else parse_resolution(str(_pick(args, "large")))
    return BenchOptions(config=config, scenes=scenes, repeats=repeats,
                        resolutions=tuple(parse_resolution(r) for r in _pick(args, "resolutions", "resolution")),
                        items=items, record=args.record, dataset=Path(args.dataset) if args.dataset else None,
                        scene_scale=scale, large=large, seed=args.seed, mix=args.mix)


def main(args: argparse.Namespace) -> int:
    from framework.bench.report import format_text, write_bench_json
    from framework.bench.runner import run_bench

    options = options_from_args(args)
    if args.json and Path(args.json).exists() and not args.overwrite:
        raise OutputExistsError(args.json)
    doc = run_bench(options, log=lambda m: print(m, file=sys.stderr, flush=True))
    print(format_text(doc))
    if args.json:
        write_bench_json(args.json, doc, overwrite=args.overwrite)
        print(f"figures -> {args.json}", file=sys.stderr)
    return 0
