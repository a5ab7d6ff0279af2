"""The segmenter's image-wide noise statistics, of the whole view when it is given a crop.

``watershed_edges`` scales its cues by the sensor's noise, measured over the whole image: the
robust spread of depth differences between neighbours (the depth-step threshold) and of the
curvature (the crease scale). When the engine hands it only the work area (the load and a
margin of floor, ``framework.work_area``), the same statistics over the crop alone would be
another number, since the floor, which fills much of a view, is flat and lies farther away.
So a cropped capture's statistics are taken over its :attr:`~framework.types.Capture.parent`:

- depth differences are cheap: they are sampled on the whole view directly, on the same
  pixels as over the whole image (:func:`step_sigma`);
- the curvature needs normals and local means, whose cost is what the crop saves. Its samples
  inside the crop come from the crop's own map; outside it, from a regular subset of square
  tiles (one in ``n`` along each axis, :data:`OUTSIDE_SAMPLES`), each computed with the chain the segmenter
  uses on its own window of the view (so its samples are the whole view's), and weighted by the
  share of the outside they stand for (:func:`outside_samples`, which needs only the view, and
  :func:`curvature_sigma`). The crop's samples within reach
  of its border (where the local windows are cut) count as outside.

Every statistic is ``1.4826 x median(|x|)`` over an every-``SAMPLE_STRIDE``-th-pixel grid of the
image, as :func:`framework.robust.robust_sigma` computes it; the crop starts on that grid
(``framework.work_area.GRID_ALIGN_PX``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from framework.robust import MAD_TO_SIGMA, NOISE_SAMPLE_STRIDE, robust_sigma, sigma_about_zero
from framework.types import Capture

SAMPLE_STRIDE = NOISE_SAMPLE_STRIDE
"""Every this-many-th pixel along both axes is a sample of a noise statistic."""
TILE_PX = 64
"""Side of a tile of the view outside the crop whose curvature samples are computed."""
OUTSIDE_SAMPLES = 5000
"""About this many samples of the outside are computed: one tile in ``n`` along each axis, ``n``
the whole number that keeps at least this many (every tile of a small view; one in 3 at
1280 x 1024 with the load in half of it). The median of 5000 samples is within ~2% of the
outside's own."""
NORMAL_REACH_PX = 3
"""Pixels the normals at a pixel depend on beyond it (5 x 5 box, then a 3 x 3 Sobel)."""


def step_sigma(capture: Capture, k: int, axis: int) -> float:
    """Robust sigma of the depth differences ``k`` pixels apart along ``axis`` (1 = along rows)
    between valid pixels of the whole view, on the samples :func:`framework.robust.robust_sigma` takes of
    the full difference image (only those rows and columns are differenced)."""
    view = capture.view
    s = SAMPLE_STRIDE
    z = view.points[..., 2]
    if axis == 1:
        a, b = np.s_[::s, k::s], np.s_[::s, :-k:s]
    else:
        a, b = np.s_[k::s, ::s], np.s_[:-k:s, ::s]
    za, zb = z[a], z[b]
    pair = view.valid_at(*a) & view.valid_at(*b)
    return sigma_about_zero(za[pair] - zb[pair])


@dataclass(frozen=True)
class OutsideSamples:
    """Curvature samples of the view outside a crop's exact part (:func:`outside_samples`)."""

    values: np.ndarray
    """Sorted ``|curvature|`` samples of the computed tiles."""
    weight: float
    """How many of the view's outside samples each one stands for."""


def inner_rect(capture: Capture, reach_px: int) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)`` in view pixels of the part of a crop whose curvature equals the
    whole view's: the crop less a band of ``reach_px`` (rounded up to the sample grid) along
    each side that is not the view's border."""
    vh, vw = capture.view.shape
    (r0, c0), (h, w) = capture.origin, capture.shape
    m = -(-(reach_px + 1) // SAMPLE_STRIDE) * SAMPLE_STRIDE
    return (r0 + (m if r0 > 0 else 0), r0 + h - (m if r0 + h < vh else 0),
            c0 + (m if c0 > 0 else 0), c0 + w - (m if c0 + w < vw else 0))


def outside_samples(capture: Capture, deviation: Callable[[Capture], np.ndarray],
                    reach_px: int) -> OutsideSamples | None:
    """The outside's share of a crop's curvature statistic, from the view alone; None for a
    capture that is no crop or when nothing of the view lies outside.

    ``deviation`` computes the curvature map of a capture (the segmenter's own chain);
    ``reach_px`` is how far from a pixel its value depends on the points.
    """
    if capture.parent is None:
        return None
    view, s = capture.parent, SAMPLE_STRIDE
    ir0, ir1, ic0, ic1 = inner = inner_rect(capture, reach_px)
    grid = view.valid_at(np.s_[::s], np.s_[::s])  # (the crop starts on the grid, and so does inner)
    n_outside = int(grid.sum()) - int(grid[ir0 // s:(ir1 - 1) // s + 1, ic0 // s:(ic1 - 1) // s + 1].sum())
    every = max(1, int(np.sqrt(max(n_outside, 0) / OUTSIDE_SAMPLES)))
    tiles = _outside_tiles(view.shape, inner, every)
    if n_outside <= 0 or not tiles:
        return None
    values = np.abs(_tile_samples(view, tiles, inner, deviation, reach_px))
    if not values.size:
        return None
    return OutsideSamples(np.sort(values), n_outside / values.size)


def curvature_sigma(capture: Capture, dev: np.ndarray, outside: OutsideSamples | None, reach_px: int) -> float:
    """Robust sigma of the curvature ``dev`` over the whole view of ``capture``: for a capture
    that is no crop the median over ``dev``'s samples; for a crop, over its samples in
    :func:`inner_rect` and, weighted, the ``outside`` ones (module docstring)."""
    s = SAMPLE_STRIDE
    valid = capture.valid
    if capture.parent is None:
        return robust_sigma(dev, valid, s)
    (r0, c0) = capture.origin
    ir0, ir1, ic0, ic1 = inner_rect(capture, reach_px)
    part = np.s_[ir0 - r0:ir1 - r0:s, ic0 - c0:ic1 - c0:s]
    inner = np.abs(dev[part][valid[part]])
    if outside is None:
        return sigma_about_zero(inner)
    return MAD_TO_SIGMA * _weighted_median(np.sort(inner), outside.values, outside.weight)


def _weighted_median(a: np.ndarray, b: np.ndarray, w: float) -> float:
    """Median of the sorted samples ``a`` (weight 1 each) and ``b`` (weight ``w`` each): the
    smallest sample with at least half the total weight at or below it."""
    half = 0.5 * (a.size + w * b.size)
    at_a = np.arange(1, a.size + 1) + w * np.searchsorted(b, a, side="right")
    at_b = np.searchsorted(a, b, side="right") + w * np.arange(1, b.size + 1)
    best = [x[np.argmax(f >= half)] for x, f in ((a, at_a), (b, at_b)) if f.size and f[-1] >= half]
    return float(min(best))


def _outside_tiles(shape: tuple[int, int], inner: tuple[int, int, int, int],
                   every: int) -> list[tuple[int, int, int, int]]:
    """Every ``every``-th cell ``(r0, r1, c0, c1)`` of a :data:`TILE_PX` grid over the
    view (clipped to it) that is not wholly inside ``inner``."""
    vh, vw = shape
    ir0, ir1, ic0, ic1 = inner
    step = TILE_PX * every
    off = TILE_PX * (every // 2)
    out = []
    for r in range(off, vh, step):
        for c in range(off, vw, step):
            r1, c1 = min(vh, r + TILE_PX), min(vw, c + TILE_PX)
            if not (r >= ir0 and r1 <= ir1 and c >= ic0 and c1 <= ic1):
                out.append((r, r1, c, c1))
    return out


def _tile_samples(view: Capture, tiles: list[tuple[int, int, int, int]], inner: tuple[int, int, int, int],
                  deviation: Callable[[Capture], np.ndarray], reach_px: int) -> np.ndarray:
    """Curvature samples of the tiles outside ``inner`` (the view's sample grid, valid pixels).

    The tiles, each with enough context that its samples equal the whole view's, are stacked
    into one capture (invalid between them and beyond the view, which the segmenter's
    normalised box filters treat as they treat the view's border) and computed in one call.
    On the view's outermost rows and columns the whole view's curvature is 0 (its Sobel
    derivatives reflect the border, so the tangent across it vanishes and the normal is
    unknown); those samples are set so here.
    """
    vh, vw = view.shape
    s = SAMPLE_STRIDE
    ctx = reach_px + NORMAL_REACH_PX + 1
    side = TILE_PX + 2 * ctx
    per_row = int(np.ceil(np.sqrt(len(tiles))))  # a square mosaic: OpenCV's filters are slow on thin strips
    n_rows = -(-len(tiles) // per_row)
    pts = np.full((n_rows * side, per_row * side, 3), np.nan, np.float32)
    ys, xs, border = [], [], []
    for i, (r0, r1, c0, c1) in enumerate(tiles):
        a0, a1, b0, b1 = max(0, r0 - ctx), min(vh, r1 + ctx), max(0, c0 - ctx), min(vw, c1 + ctx)
        # mosaic position of view pixel (0, 0) for this tile
        top, left = (i // per_row) * side + ctx - r0, (i % per_row) * side + ctx - c0
        pts[top + a0:top + a1, left + b0:left + b1] = view.points[a0:a1, b0:b1]
        rows = np.arange(r0 + (-r0) % s, r1, s)
        cols = np.arange(c0 + (-c0) % s, c1, s)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        out = ~((rr >= inner[0]) & (rr < inner[1]) & (cc >= inner[2]) & (cc < inner[3]))
        rr, cc = rr[out], cc[out]
        ys.append(rr + top)
        xs.append(cc + left)
        border.append((rr == 0) | (rr == vh - 1) | (cc == 0) | (cc == vw - 1))
    cam = replace(view.camera, width=pts.shape[1], height=pts.shape[0])
    mosaic = Capture(np.zeros(pts.shape[:2], np.float32), pts, cam, name=view.name)
    dev = deviation(mosaic)
    y, x = np.concatenate(ys), np.concatenate(xs)
    values = np.where(np.concatenate(border), np.float32(0), dev[y, x])
    return values[mosaic.valid[y, x]]
