"""``depal replay``: re-run a recording's stored captures (with its config or another one) and
print what changed against the recorded items."""

from __future__ import annotations

import argparse
from pathlib import Path

from framework.errors import DepalError, OutputExistsError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="re-run a recording (optionally with another config), diff the items",
                       description="Rebuild the captures stored in a depal .rrd recording, run them again with "
                                   "the recorded config (or --config), and print the items that were added, "
                                   "removed or moved (mm, deg). No other files are needed.")
    p.add_argument("recording", metavar="FILE.rrd", help="a recording written by depal run --record")
    p.add_argument("--config", help="run with this pipeline YAML instead of the recorded config")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--out", help="write the new result.json (recording of one scene only)")
    out.add_argument("--out-dir", help="write DIR/<scene>.json for each scene")
    p.add_argument("--record", metavar="NEW.rrd", help="record the replay into a new file")
    p.add_argument("--match-mm", type=float, default=100.0,
                   help="a replayed item within this distance of a recorded one is the same item (default 100)")
    p.add_argument("--overwrite", action="store_true", help="replace existing result files")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from framework.io import write_result
    from framework.replay import describe_diff, read_recording, replay

    if args.match_mm <= 0:
        raise DepalError(f"--match-mm must be > 0, got {args.match_mm}")
    rec = read_recording(args.recording)
    if not rec.scenes:
        raise DepalError(f"{args.recording}: holds no recorded capture")
    if args.out and len(rec.scenes) > 1:
        raise DepalError(f"{args.recording} holds {len(rec.scenes)} scenes; use --out-dir DIR")
    outs: list[Path | None] = [None] * len(rec.scenes)
    if args.out:
        outs = [Path(args.out)]
    elif args.out_dir:
        outs = [Path(args.out_dir) / f"{s.capture.name}.json" for s in rec.scenes]
    for o in outs:
        if o is not None and o.exists() and not args.overwrite:
            raise OutputExistsError(o)
    if args.record and Path(args.record).exists():
        raise OutputExistsError(args.record)
    used = args.config or "the recorded config"
    print(f"replaying {len(rec.scenes)} scene(s) from {args.recording} with {used}")
    outcomes = replay(rec, config=args.config, record_to=args.record, max_match_m=args.match_mm / 1000.0)
    failed = 0
    for outcome, out in zip(outcomes, outs, strict=True):
        name = outcome.scene.capture.name
        if outcome.result is None:
            failed += 1
            print(f"{name}: replay failed: {outcome.error}")
            continue
        if outcome.diff is None:
            print(f"{name}: the recorded run failed ({'; '.join(outcome.scene.errors) or 'no result'}); "
                  f"now {len(outcome.result.items)} item(s)")
        else:
            print(describe_diff(name, outcome.diff))
        if out is not None:
            write_result(out, outcome.result, overwrite=args.overwrite)
            print(f"  -> {out}")
    if args.record:
        print(f"recorded the replay to {args.record}")
    return 1 if failed else 0
