"""The scorer's thresholds (FORMATS.md section 4): one validated, documented model."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class EvalParams(BaseModel):
    """How detections are judged against ground truth. Ratios are unitless in [0, 1]."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)

    min_iou: float = Field(default=0.5, gt=0.0, le=1.0)
    """A ground-truth item is recognised when its one-to-one match has at least this IoU of the
    projected 2D bounding rectangles (0.5 in the seed paper)."""
    cover_fraction: float = Field(default=0.5, gt=0.0, le=1.0)
    """Merges and splits: a rectangle counts as covered by another when at least this fraction of
    its area lies inside it."""
    square_rel_tol: float = Field(default=0.05, ge=0.0, lt=1.0)
    """A top face whose y extent is within this fraction of its x extent is square: its in-plane
    x axis is then only defined up to 90 deg, and the in-plane error is folded accordingly."""
