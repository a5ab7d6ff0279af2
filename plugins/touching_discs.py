"""Beyond the paper: a box-sized region that is several equal product tops touching (paper-roll
or can tops pressed together, joined where their outlines meet), found as equal discs.

Two touching discs of radius R leave a gap narrower than a pixel for about sqrt(R x pixel) on
either side of their contact, so the segmentation joins them through a neck far wider than its
seed erosion; their union then passes the box-area threshold. A carton face is a rectangle: its
pixels fill ~95% of its minimum-area rectangle, equal touching discs only pi / 4 of it. So a box
region whose rectangle fill is low is searched for Hough circles of one product-top radius; it
is split when at least two equal, non-overlapping circles, each mostly inside the region and
following its outline, together cover the region.
Frames: pixel coordinates of a crop around the region; radii in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from plugins.circle_evidence import circle_evidence, outline_distance

_MAX_CANDIDATES = 40  # Hough circles examined per region
_MIN_CENTRE_SEP = 1.6  # chosen circles' centres are at least this many radii apart (not overlapping)
_MAX_NEIGHBOUR_SEP = 2.4  # ... and each has another within this many radii (touching, one cluster)
_RADIUS_TOL = 0.15  # radii within this fraction of their median: one product type


@dataclass(frozen=True)
class DiscRule:
    """When a region is a cluster of equal touching discs."""

    max_rect_fill: float = 0.88
    """Regions filling more of their minimum-area rectangle are rectangles, not searched."""
    min_edge_support: float = 0.4
    """Share of each circle's circumference on the region's outline (neighbours hide the rest)."""
    min_coverage: float = 0.9
    """Share of each disc inside the hole-filled region."""
    min_union_cover: float = 0.9
    """Share of the region's pixels within the discs."""


def rect_fill(filled: np.ndarray) -> float:
    """Pixels of a (h, w) uint8 0/255 hole-filled mask over its minimum-area rectangle's area."""
    contours, _ = cv2.findContours(filled, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return 0.0
    (_, _), (a, b), _ = cv2.minAreaRect(np.concatenate(contours))
    return float(np.count_nonzero(filled)) / max((a + 1.0) * (b + 1.0), 1.0)


def touching_discs(mask: np.ndarray, filled: np.ndarray, radius_px: tuple[float, float], tol_px: float,
                   rule: DiscRule) -> np.ndarray | None:
    """The equal touching discs a region is made of, or None when it is not such a cluster.

    Parameters
    ----------
    mask, filled : (h, w) uint8 0/255 region mask on a padded crop, and the same hole-filled.
    radius_px : (min, max) product-top radius in pixels at the region's depth.
    tol_px : outline tolerance in pixels.

    Returns
    -------
    (K, 3) float64 cx, cy, r (crop pixels), K >= 2, or None.
    """
    rmin, rmax = radius_px
    if max(filled.shape) < 4 * rmin or rect_fill(filled) > rule.max_rect_fill:
        return None
    found_outline = outline_distance(filled)
    if found_outline is None:
        return None
    _, outline_dist = found_outline
    votes = max(8, int(0.3 * 2.0 * np.pi * max(rmin, 2.0)))
    found = cv2.HoughCircles(cv2.GaussianBlur(filled, (5, 5), 1.0), cv2.HOUGH_GRADIENT, dp=1,
                             minDist=max(2.0, _MIN_CENTRE_SEP * rmin), param1=100, param2=votes,
                             minRadius=max(1, int(np.floor(rmin))), maxRadius=max(2, int(np.ceil(rmax))))
    if found is None:
        return None
    scored = []
    for cx, cy, r in np.asarray(found, dtype=np.float64).reshape(-1, 3)[:_MAX_CANDIDATES]:
        if not rmin <= r <= rmax:
            continue
        support, coverage = circle_evidence(filled, outline_dist, (cx, cy, r), tol_px)
        if support >= rule.min_edge_support and coverage >= rule.min_coverage:
            scored.append((support, cx, cy, r))
    chosen: list[tuple[float, float, float]] = []
    for _, cx, cy, r in sorted(scored, reverse=True):
        if all(np.hypot(cx - x, cy - y) >= _MIN_CENTRE_SEP * max(r, q) for x, y, q in chosen):
            chosen.append((cx, cy, r))
    if len(chosen) < 2:
        return None
    discs = np.array(chosen)
    r_med = float(np.median(discs[:, 2]))
    if np.abs(discs[:, 2] - r_med).max() > _RADIUS_TOL * r_med:
        return None
    sep = np.hypot(discs[:, None, 0] - discs[None, :, 0], discs[:, None, 1] - discs[None, :, 1])
    np.fill_diagonal(sep, np.inf)
    if sep.min(axis=1).max() > _MAX_NEIGHBOUR_SEP * r_med:
        return None
    ys, xs = np.nonzero(mask)
    near = np.hypot(xs[:, None] - discs[None, :, 0], ys[:, None] - discs[None, :, 1]) <= discs[None, :, 2] + tol_px
    if near.any(axis=1).mean() < rule.min_union_cover:
        return None
    return discs


def disc_parts(pix: np.ndarray, width: int, discs: np.ndarray, tol_px: float) -> np.ndarray:
    """(P,) int part per pixel: 1 + index of the nearest disc centre, 0 beyond every disc.

    Parameters
    ----------
    pix : (P,) flat image indices; width : image width; discs : (K, 3) u, v, r in image pixels.
    """
    vv, uu = np.divmod(pix, width)
    d = np.hypot(uu[:, None] - discs[None, :, 0], vv[:, None] - discs[None, :, 1])
    nearest = np.argmin(d, axis=1)
    within = d[np.arange(pix.size), nearest] <= discs[nearest, 2] + tol_px
    return np.where(within, nearest + 1, 0)
