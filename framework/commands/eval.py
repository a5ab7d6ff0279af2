"""``depal eval``: score configs on a dataset the way the seed paper does (FORMATS.md section 4)
and write a report comparing them side by side."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from framework.evaluation.runner import EvalReport

DEFAULT_REPORT_ROOT = Path("out") / "eval"
"""Reports go to ``out/eval/<dataset name>`` unless ``--out`` says otherwise."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval", help="score configs on a dataset of captures with gt.json; write a report",
        description="Run each config on every scene (a directory with capture.json and gt.json directly "
                    "under DATASET_DIR), score it as in the seed paper (IoU >= 0.5 of projected top-face "
                    "rectangles, occluded items not scored), print the Table 1 style rates and write "
                    "report.md, report.csv, report.json and rates.png. Exit 1 when some scene failed.")
    p.add_argument("dataset", metavar="DATASET_DIR", help="directory of scene directories")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="pipeline YAML; repeat to compare configs (reported by file stem)")
    p.add_argument("--out", metavar="REPORT_DIR", help="report directory (default out/eval/<dataset name>)")
    p.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                   help="worker processes (results do not depend on it)")
    p.add_argument("--gt-as-results", action="store_true",
                   help="also score the ground truth itself as detections (a self-check: must give 100%%)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report's files")
    p.add_argument("--limit", type=_positive_int, metavar="N", help="only the first N scenes (sorted by name)")
    p.set_defaults(func=main)


def _warn_self_check(report: EvalReport) -> None:
    """The ground truth scored as detections must recognise every scored item; say so if not."""
    import sys

    from framework.evaluation.runner import GT_RUN_NAME
    from framework.evaluation.summary import ALL

    for run in report.runs:
        st = run.summary.categories[ALL]
        if run.spec.name == GT_RUN_NAME and st.recognised != st.scored:
            missed = [f"{s.scene}/{gid}" for s in run.scores if not s.failed
                      for gid, ok, sc in zip(s.gt_ids, s.recognised, s.scored, strict=True) if sc and not ok]
            print(f"depal: warning: ground-truth self-check recognised {st.recognised} of {st.scored} items; "
                  f"not recognised: {', '.join(missed[:10]) or 'items of failed scenes'} (a face behind the "
                  "camera or a degenerate pose in gt.json?)", file=sys.stderr)


def main(args: argparse.Namespace) -> int:
    import sys

    from framework.errors import DepalError
    from framework.evaluation.report import (
        check_report_dir,
        metric_rows,
        refusal_rows,
        table1_rows,
        text_table,
        write_report,
    )
    from framework.evaluation.runner import evaluate

    if not args.config and not args.gt_as_results:
        raise DepalError("nothing to evaluate: give --config FILE (repeatable) or --gt-as-results")
    out = Path(args.out) if args.out else DEFAULT_REPORT_ROOT / Path(args.dataset).resolve().name
    check_report_dir(out, args.overwrite)
    report = evaluate(args.dataset, args.config, gt_as_results=args.gt_as_results, workers=args.workers,
                      limit=args.limit)
    for name in report.skipped:
        print(f"depal: note: skipped {name} (capture without gt.json)", file=sys.stderr)
    print(f"{report.dataset}: {len(report.scenes)} scene(s)")
    print(text_table(table1_rows(report)))
    print()
    print(text_table(metric_rows(report)))
    refused = refusal_rows(report)
    if len(refused) > 1:  # items found but not offered (merged packs, covered faces, duplicates, ...)
        print()
        print(text_table(refused))
    write_report(report, out, overwrite=args.overwrite)
    print(f"report -> {out}")
    _warn_self_check(report)
    if report.failed:
        print(f"depal: {len(report.failed)} scene run(s) failed:", file=sys.stderr)
        for run, scene, err in report.failed:
            print(f"  {run} / {scene}: {err}", file=sys.stderr)
        return 1
    return 0
