"""Writes an evaluation as report.md (Table 1 style, errors, FP, merges, splits, latency per
config side by side), report.csv (a row per config and category), report.json (everything,
with per-scene detail) and rates.png (bar chart). Lengths in mm, angles in degrees."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from framework.errors import DepalError, OutputExistsError
from framework.evaluation.chart import rate_chart
from framework.evaluation.metrics import ERROR_FIELDS
from framework.evaluation.runner import EvalReport
from framework.evaluation.summary import ALL, ConfigSummary, ErrorStats, scene_to_json, summary_to_json
from framework.io import atomic_write, write_json

REPORT_FILES: tuple[str, ...] = ("report.md", "report.csv", "report.json", "rates.png")
"""The files a report directory holds."""

ERROR_LABELS: dict[str, str] = {
    "translation_mm": "translation error mm",
    "normal_deg": "normal error deg",
    "inplane_deg": "in-plane x error deg",
    "size_x_mm": "size error x mm",
    "size_y_mm": "size error y mm",
}


def _f(x: float, digits: int = 1) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def _err_cell(e: ErrorStats) -> str:
    return "-" if e.n == 0 else f"{_f(e.mean)} / {_f(e.median)} / {_f(e.p95)}"


def table1_rows(report: EvalReport) -> list[list[str]]:
    """Header plus one row per category: ``rate% (recognised / scored)`` for each run."""
    rows = [["category", *[r.spec.name for r in report.runs]]]
    for cat in report.categories:
        rows.append([cat, *[r.summary.categories[cat].cell() for r in report.runs]])
    return rows


def _metric_cells(s: ConfigSummary) -> list[str]:
    errs = s.categories[ALL].errors
    cells = [_err_cell(errs[f]) for f in ERROR_FIELDS]
    cells += [f"{_f(s.fp_per_scene, 2)} ({s.false_positives} total)", str(s.occluded_partial), str(s.merges),
              str(s.splits),
              _f(s.latency_median_ms), _f(s.latency_p95_ms), f"{len(s.failed)} / {s.n_scenes}"]
    return cells


def metric_rows(report: EvalReport) -> list[list[str]]:
    """Header plus one row per metric, each run side by side."""
    labels = [ERROR_LABELS[f] + " (mean / median / p95)" for f in ERROR_FIELDS]
    labels += ["false positives per scene", "detections on occluded items, IoU < threshold (not false positives)",
               "merges", "splits", "latency ms median", "latency ms p95",
               "failed scenes"]
    cols = [_metric_cells(r.summary) for r in report.runs]
    return [["metric", *[r.spec.name for r in report.runs]],
            *[[lab, *[c[i] for c in cols]] for i, lab in enumerate(labels)]]


def refusal_rows(report: EvalReport) -> list[list[str]]:
    """Header plus one row per kind of refusal (items found but not offered, the results'
    failures), each run's count side by side, most frequent first; just the header when none."""
    totals: dict[str, int] = {}
    for r in report.runs:
        for kind, n in r.summary.refusals.items():
            totals[kind] = totals.get(kind, 0) + n
    kinds = sorted(totals, key=lambda k: (-totals[k], k))
    return [["refused as", *[r.spec.name for r in report.runs]],
            *[[kind, *[str(r.summary.refusals.get(kind, 0)) for r in report.runs]] for kind in kinds]]


def text_table(rows: list[list[str]]) -> str:
    """Rows as an aligned plain-text table (first row is the header)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(rows: list[list[str]]) -> str:
    """Rows as a GitHub markdown table (first row is the header)."""
    out = ["| " + " | ".join(rows[0]) + " |", "|" + "|".join(["---"] + ["---:"] * (len(rows[0]) - 1)) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(out)


def markdown(report: EvalReport) -> str:
    """The report.md text."""
    names = ", ".join(r.spec.name for r in report.runs)
    p = report.params
    parts = [
        "# depal evaluation", "",
        f"Dataset `{report.dataset}`: {len(report.scenes)} scene(s). Runs: {names}.", "",
        f"An item is recognised when the one-to-one greedy match of its projected top-face bounding "
        f"rectangle has IoU >= {p.min_iou:g} (FORMATS.md section 4); occluded items are not scored. "
        f"A false positive is a detection not matched to a scored item with IoU >= {p.min_iou:g}; one "
        f"paired with an occluded item is not one, at any overlap (FORMATS.md section 2). "
        f"Merges / splits: a rectangle holding >= {100 * p.cover_fraction:g}% of each of two others.", "",
        "## Recognition rate", "", markdown_table(table1_rows(report)), "",
        "## Errors of recognised items, false positives, merges, splits, latency", "",
        markdown_table(metric_rows(report)), "",
        "![recognition rate per category](rates.png)", ""]
    refused = refusal_rows(report)
    if len(refused) > 1:
        parts += ["## Items found but not offered (the results' failures), by kind", "",
                  markdown_table(refused), ""]
    if report.failed:
        parts += ["## Failed scenes", ""]
        parts += [f"- {run} / `{scene}`: {err}" for run, scene, err in report.failed]
        parts.append("")
    if report.skipped:
        parts += [f"Skipped (no gt.json): {', '.join(report.skipped)}", ""]
    return "\n".join(parts)


def csv_text(report: EvalReport) -> str:
    """The report.csv text: one row per run and category."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["config", "category", "scored", "recognised", "rate_pct"]
    for f in ERROR_FIELDS:
        head += [f"{f}_mean", f"{f}_median", f"{f}_p95"]
    w.writerow(head)
    for r in report.runs:
        for cat in report.categories:
            st = r.summary.categories[cat]
            row: list[Any] = [r.spec.name, cat, st.scored, st.recognised,
                              "" if st.rate is None else round(100.0 * st.rate, 2)]
            for f in ERROR_FIELDS:
                e = st.errors[f]
                row += ["" if e.n == 0 else round(v, 3) for v in (e.mean, e.median, e.p95)]
            w.writerow(row)
    return buf.getvalue()


def report_json(report: EvalReport) -> dict[str, Any]:
    """The report.json mapping: params, categories, per-run summaries and per-scene scores."""
    return {
        "format": "depal.eval/1",
        "dataset": report.dataset,
        "scenes": list(report.scenes),
        "skipped": list(report.skipped),
        "categories": list(report.categories),
        "params": report.params.model_dump(),
        "runs": [{**summary_to_json(r.summary), "config": str(r.spec.path) if r.spec.path else None,
                  "per_scene": [scene_to_json(s) for s in r.scores]} for r in report.runs],
    }


def chart_image(report: EvalReport) -> np.ndarray:
    """The rates.png image: (H, W, 3) uint8 BGR."""
    series = [(r.spec.name, [r.summary.categories[c].rate for c in report.categories]) for r in report.runs]
    return rate_chart(report.categories, series)


def write_report(report: EvalReport, out_dir: str | Path, overwrite: bool = False) -> list[Path]:
    """Write the four report files atomically; refuses (before writing any) when one exists
    and ``overwrite`` is not set. Returns the paths written."""
    out = Path(out_dir)
    check_report_dir(out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    md, csv_t = markdown(report), csv_text(report)
    json.dumps(report_json(report), allow_nan=False)  # fail before writing anything
    ok, png = cv2.imencode(".png", chart_image(report))
    if not ok:
        raise DepalError(f"{out / 'rates.png'}: could not encode the chart")
    paths = [
        atomic_write(out / "report.md", lambda p: p.write_text(md, encoding="utf-8"), overwrite=overwrite),
        atomic_write(out / "report.csv", lambda p: p.write_text(csv_t, encoding="utf-8"), overwrite=overwrite),
        write_json(out / "report.json", report_json(report), overwrite=overwrite),
        atomic_write(out / "rates.png", lambda p: p.write_bytes(png.tobytes()), overwrite=overwrite),
    ]
    return paths


def check_report_dir(out_dir: str | Path, overwrite: bool) -> None:
    """Raise :class:`OutputExistsError` if a report file exists there and ``overwrite`` is off."""
    if overwrite:
        return
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DepalError(f"{out}: exists and is not a directory")
    for name in REPORT_FILES:
        if (out / name).exists():
            raise OutputExistsError(out / name)
