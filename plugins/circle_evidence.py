"""How well circles explain a region's mask: the hole-filled mask, the distance to its outline,
and a circle's outline support and disc coverage (used by the ``area_circle`` classifier and
the touching-discs split). Frames: pixel coordinates of a crop around the region."""

from __future__ import annotations

import functools

import cv2
import numpy as np

_N_SAMPLES = 72  # points sampled on a circle to measure outline support
_MIN_OBSERVED_ARC = 0.5  # with dropouts: share of the circumference that must be observed ...
_MIN_VISIBLE_DISC = 0.35  # ... and of the disc that must be region


def hole_filled(mask: np.ndarray) -> np.ndarray:
    """A (h, w) uint8 0/255 mask with the holes of its blobs filled (outer contours drawn filled)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros_like(mask)
    if contours:
        cv2.drawContours(filled, contours, -1, 255, thickness=cv2.FILLED)
    return filled


def outline_distance(filled: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The longest outer outline of a hole-filled mask, ``(M, 2)`` x/y crop pixels, and the
    (h, w) float32 distance (px) of every pixel to it; None for an empty mask."""
    contours, _ = cv2.findContours(filled, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    outline = max(contours, key=len).reshape(-1, 2)
    edge_img = np.full(filled.shape, 255, np.uint8)
    edge_img[outline[:, 1], outline[:, 0]] = 0
    return outline, cv2.distanceTransform(edge_img, cv2.DIST_L2, 3)


@functools.lru_cache(maxsize=1)
def unit_circle() -> tuple[np.ndarray, np.ndarray]:
    """(cos t, sin t) of the ``_N_SAMPLES`` evenly spaced angles (each (_N_SAMPLES,) float64)."""
    t = np.linspace(0.0, 2.0 * np.pi, _N_SAMPLES, endpoint=False)
    return np.cos(t), np.sin(t)


def circle_evidence(filled: np.ndarray, outline_dist: np.ndarray, circle: tuple[float, float, float],
                    tol_px: float, unknown: np.ndarray | None = None) -> tuple[float, float]:
    """How well a circle explains a region: outline support and disc coverage.

    Parameters
    ----------
    filled : (h, w) uint8 0/255 hole-filled region mask.
    outline_dist : (h, w) float32 distance (px) to the nearest outline pixel.
    circle : (cx, cy, r) in crop pixels.
    tol_px : outline distance counted as support.
    unknown : optional (h, w) bool, pixels without depth next to the region (a specular lid's
        dropouts): circumference points there are not counted, disc pixels there count as
        covered.

    Returns
    -------
    (edge_support, coverage), both in [0, 1]: fraction of the (observed) circumference within
    ``tol_px`` of the outline (points outside the crop count as unsupported) and fraction of the
    disc's pixels inside the region (or unknown).
    """
    cx, cy, r = circle
    h, w = filled.shape
    cos_t, sin_t = unit_circle()
    xs, ys = np.rint(cx + r * cos_t).astype(int), np.rint(cy + r * sin_t).astype(int)
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    support = np.zeros(_N_SAMPLES, bool)
    support[inside] = outline_dist[ys[inside], xs[inside]] <= tol_px
    disc = np.zeros_like(filled)
    cv2.circle(disc, (int(round(cx)), int(round(cy))), max(1, int(round(r))), 255, thickness=-1)
    n_disc = int(np.count_nonzero(disc))
    if unknown is None:
        coverage = float(np.count_nonzero(disc & filled)) / n_disc if n_disc else 0.0
        return float(support.mean()), coverage
    observed = np.ones(_N_SAMPLES, bool)
    observed[inside] = ~unknown[ys[inside], xs[inside]]
    if observed.mean() < _MIN_OBSERVED_ARC:
        return 0.0, 0.0
    known_cover = np.where(unknown, 255, filled).astype(np.uint8)
    coverage = float(np.count_nonzero(disc & known_cover)) / n_disc if n_disc else 0.0
    visible = float(np.count_nonzero(disc & filled)) / n_disc if n_disc else 0.0
    if visible < _MIN_VISIBLE_DISC:
        return 0.0, 0.0
    return float(support[observed].mean()), coverage
