"""Aggregates per-scene scores of one config into per-category recognition rates and error
statistics (millimetres, degrees, milliseconds)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from framework.evaluation.metrics import ERROR_FIELDS, SceneScore

PAPER_CATEGORIES: tuple[str, ...] = ("case", "box", "boxes", "grains", "packs", "paper_rolls", "cylinders",
                                     "bottles")
"""The seed paper's Table 1 rows, in its order."""
ALL = "all"
"""The overall row."""


def category_order(categories: Iterable[str]) -> tuple[str, ...]:
    """Report order: the paper's categories that occur, then the others alphabetically, then ``all``."""
    present = set(categories) - {ALL}
    paper = [c for c in PAPER_CATEGORIES if c in present]
    return (*paper, *sorted(present - set(PAPER_CATEGORIES)), ALL)


@dataclass(frozen=True)
class ErrorStats:
    """Mean, median and 95th percentile of one error over ``n`` recognised items (NaN if none)."""

    n: int
    mean: float
    median: float
    p95: float

    @classmethod
    def of(cls, values: np.ndarray) -> ErrorStats:
        v = np.asarray(values, dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return cls(0, float("nan"), float("nan"), float("nan"))
        return cls(int(v.size), float(v.mean()), float(np.median(v)), float(np.percentile(v, 95)))

    def to_json(self) -> dict[str, Any]:
        return {"n": self.n, "mean": _num(self.mean), "median": _num(self.median), "p95": _num(self.p95)}


@dataclass(frozen=True)
class CategoryStats:
    """Recognised / scored ground-truth items of one category and their error statistics."""

    scored: int
    recognised: int
    errors: dict[str, ErrorStats]

    @property
    def rate(self) -> float | None:
        """Recognition rate in [0, 1], or None when nothing was scored."""
        return self.recognised / self.scored if self.scored else None

    def cell(self) -> str:
        """Table 1 style: ``97.0% (32 / 33)``."""
        rate = self.rate
        pct = f"{100.0 * rate:.1f}%" if rate is not None else "-"
        return f"{pct} ({self.recognised} / {self.scored})"


@dataclass(frozen=True)
class ConfigSummary:
    """One config over a dataset: per-category stats (in report order, ending with ``all``),
    false positives, merges, splits, latency, and the scenes whose run failed."""

    name: str
    categories: dict[str, CategoryStats]
    n_scenes: int
    failed: tuple[tuple[str, str], ...]
    detections: int
    false_positives: int
    fp_per_scene: float
    occluded_partial: int
    """Detections paired with an occluded item below the IoU threshold: not false positives
    (FORMATS.md section 2), reported so the stricter reading is known too."""
    merges: int
    splits: int
    latency_median_ms: float
    latency_p95_ms: float
    refusals: dict[str, int] = field(default_factory=dict)
    """Items found but not offered (the results' failures), counted by kind, most frequent first."""


def _num(x: float) -> float | None:
    return round(float(x), 4) if np.isfinite(x) else None


def _stats(scores: Sequence[SceneScore], category: str | None) -> CategoryStats:
    scored = recognised = 0
    errs: dict[str, list[np.ndarray]] = {f: [] for f in ERROR_FIELDS}
    for s in scores:
        sel = s.scored if category is None else s.scored & (np.asarray(s.categories) == category)
        scored += int(sel.sum())
        recognised += int((s.recognised & sel).sum())
        for f in ERROR_FIELDS:
            errs[f].append(getattr(s, f)[sel & s.recognised])
    return CategoryStats(scored=scored, recognised=recognised,
                         errors={f: ErrorStats.of(np.concatenate(v) if v else np.zeros(0)) for f, v in errs.items()})


def summarise(name: str, scores: Sequence[SceneScore], categories: Sequence[str]) -> ConfigSummary:
    """Aggregate ``scores`` (one per scene) over ``categories`` (report order, may end with ``all``).

    False positives per scene and latency are over the scenes that ran; a failed scene counts
    only through its unrecognised items.
    """
    per_cat = {c: _stats(scores, None if c == ALL else c) for c in categories}
    ok = [s for s in scores if not s.failed]
    lat = np.array([s.latency_ms for s in ok if s.latency_ms is not None], dtype=np.float64)
    fp = sum(s.false_positives for s in ok)
    return ConfigSummary(
        name=name, categories=per_cat, n_scenes=len(scores),
        failed=tuple((s.scene, s.error or "") for s in scores if s.failed),
        detections=sum(s.n_detections for s in ok), false_positives=fp,
        fp_per_scene=fp / len(ok) if ok else float("nan"),
        occluded_partial=sum(s.occluded_partial for s in ok),
        merges=sum(s.merges for s in ok), splits=sum(s.splits for s in ok),
        latency_median_ms=float(np.median(lat)) if lat.size else float("nan"),
        latency_p95_ms=float(np.percentile(lat, 95)) if lat.size else float("nan"),
        refusals=dict(sorted(Counter(k for s in ok for k in s.refusals).items(), key=lambda kv: (-kv[1], kv[0]))))


def summary_to_json(summary: ConfigSummary) -> dict[str, Any]:
    """A JSON-ready mapping of a summary (NaN becomes null)."""
    return {
        "name": summary.name,
        "categories": {c: {"scored": st.scored, "recognised": st.recognised,
                           "rate": _num(st.rate) if st.rate is not None else None,
                           "errors": {f: e.to_json() for f, e in st.errors.items()}}
                       for c, st in summary.categories.items()},
        "scenes": summary.n_scenes,
        "failed_scenes": [{"scene": s, "error": e} for s, e in summary.failed],
        "detections": summary.detections,
        "false_positives": summary.false_positives,
        "fp_per_scene": _num(summary.fp_per_scene),
        "occluded_partial_matches": summary.occluded_partial,
        "merges": summary.merges,
        "splits": summary.splits,
        "latency_ms": {"median": _num(summary.latency_median_ms), "p95": _num(summary.latency_p95_ms)},
        "refusals": dict(summary.refusals),
    }


def scene_to_json(score: SceneScore) -> dict[str, Any]:
    """Per-scene facts for report.json: counts, failures, and each item's IoU and errors."""
    items = []
    for i, gid in enumerate(score.gt_ids):
        row: dict[str, Any] = {"id": gid, "category": score.categories[i], "scored": bool(score.scored[i]),
                               "recognised": bool(score.recognised[i]), "iou": _num(score.iou[i]),
                               "detection": int(score.matched_det[i])}
        if score.recognised[i]:
            row.update({f: _num(getattr(score, f)[i]) for f in ERROR_FIELDS})
        items.append(row)
    return {"scene": score.scene, "error": score.error, "scored": score.n_scored,
            "recognised": score.n_recognised, "detections": score.n_detections,
            "false_positives": score.false_positives, "occluded_partial_matches": score.occluded_partial,
            "merges": score.merges, "splits": score.splits,
            "latency_ms": _num(score.latency_ms) if score.latency_ms is not None else None,
            "refusals": dict(Counter(score.refusals)), "items": items}
