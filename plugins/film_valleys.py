"""Film-valley split of a pack (beyond the seed paper): packs pressed together with no gap.

Shrink film is taut over a pack's products and wraps down over its edges. Between the products
of one pack the sensor sees it (where it returns light at all) at one level below the product
tops; where two packs touch, each film rounds down into the joint, so the film seen in the gaps
along that lattice line lies lower than along the lines on either side of it. Packs pressed
together exactly aligned give the surface graph nothing to cut at (equal spacing, no gap, no
shift: the paper's known failure), but this valley runs along the whole joint.

The rule works on one pack's lattice and the measured points between its products (not on any
product top, below the tops' plane): along each lattice axis, for every line between two rows
with at least ``min_side_rows`` rows on each side, the median height of the gap points in a
narrow band around the line is compared, bin by bin along the line (one bin per product), with
the lines one row to either side (their mean; the one with data where the other has none). The
line is a joint when, in the median over its bins, it lies at least ``min_drop_m`` below them,
and below them in at least 70% of the bins, and the rows on both sides of it hold at least 80%
of the pack's columns (whole sides of two packs, not the ragged edge of a pack seen in part).
The deepest joint is cut; the parts are tested again.
Where the film returns nothing, nothing is cut.

Units: metres; inputs are in the pack plane (2D coordinates) plus heights along its normal.
"""

from __future__ import annotations

import cv2
import numpy as np

from framework.robust import segment_medians
from plugins.pack_rows import lattice_angle, rows_along

_BAND_REL = 0.125
"""Half-width of a line's band, x the row spacing: the film dips most right at the joint."""
_MIN_BIN_SAMPLES = 8
"""Gap points a bin needs for its median."""
MIN_BINS = 2
"""Bins with a median on the line and on a line beside it that a joint needs."""
_MIN_FULL_ROW = 0.8
"""Share of the pack's columns each of the two rows beside a joint must hold."""
_MIN_CONSISTENT = 0.7
"""Fraction of those bins where the line lies below its neighbours' mean."""
_AXIS_TOL_DEG = 20.0
"""Edges within this angle of a lattice axis are that axis's edges (as in :mod:`plugins.pack_rows`)."""


def line_medians(ft: np.ndarray, fw: np.ndarray, fh: np.ndarray, lines: np.ndarray, band: float,
                 w0: float, bin_w: float, n_bins: int) -> np.ndarray:
    """(L, B) median gap height per line and bin (NaN with fewer than ``_MIN_BIN_SAMPLES`` points).

    ``ft`` / ``fw``: gap points' coordinates across / along the lines; ``fh``: their heights;
    ``lines``: (L,) increasing line positions on the ``ft`` axis, bands of half-width ``band``
    not overlapping; bins of width ``bin_w`` from ``w0``."""
    n_lines = len(lines)
    out = np.full(n_lines * n_bins, np.nan)
    if n_lines == 0 or n_bins <= 0:
        return out.reshape(n_lines, max(n_bins, 0))
    k = np.clip(np.searchsorted(0.5 * (lines[:-1] + lines[1:]), ft), 0, n_lines - 1)  # nearest line
    j = np.floor((fw - w0) / bin_w).astype(np.int64)
    ok = (np.abs(ft - lines[k]) <= band) & (j >= 0) & (j < n_bins)
    groups, group, counts = np.unique(k[ok] * n_bins + j[ok], return_inverse=True, return_counts=True)
    full = counts >= _MIN_BIN_SAMPLES
    out[groups[full]] = segment_medians(fh[ok].astype(np.float64), group, counts)[full]
    return out.reshape(n_lines, n_bins)


def off_products(gap_xy: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """(M,) bool: points farther than ``radius`` from every centre (in the plane).

    The centres' discs are drawn into a raster of ``radius`` / 16 cells (at least 0.5 mm) over
    the points' extent; a point is on a product when its cell is."""
    keep = np.ones(len(gap_xy), dtype=bool)
    if not len(gap_xy) or not len(centres) or radius <= 0:
        return keep
    lo = np.minimum(gap_xy.min(axis=0), centres.min(axis=0)) - radius
    hi = np.maximum(gap_xy.max(axis=0), centres.max(axis=0)) + radius
    cell = max(radius / 16.0, 0.0005, float((hi - lo).max()) / 8000.0)
    shape = tuple(int(x) for x in np.ceil((hi - lo) / cell)[::-1] + 1)  # rows = y, cols = x
    disc = np.zeros(shape, dtype=np.uint8)
    shift = 4  # sub-cell precision of the circle centres (1/16 cell)
    cc = np.round((centres - lo) / cell * (1 << shift)).astype(np.int64)
    r = int(round(radius / cell * (1 << shift)))
    for cx, cy in cc:
        cv2.circle(disc, (int(cx), int(cy)), r, 1, thickness=-1, lineType=cv2.LINE_8, shift=shift)
    ij = np.floor((gap_xy - lo) / cell).astype(np.int64)
    return disc[ij[:, 1], ij[:, 0]] == 0


def line_drop(med: np.ndarray, k: int) -> np.ndarray:
    """(B,) how far line ``k`` of ``med`` (:func:`line_medians`, (L, B)) lies below the lines
    beside it, bin by bin: their mean, or the one seen in that bin; NaN where none is seen."""
    both = med[[j for j in (k - 1, k + 1) if 0 <= j < len(med)]]
    seen = np.isfinite(both)
    beside = np.where(seen, both, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)
    beside[~seen.any(axis=0)] = np.nan
    return beside - med[k]


def rows_line_medians(row_t: np.ndarray, w: np.ndarray, u: np.ndarray, s_t: float, s_w: float,
                      gap_xy: np.ndarray, gap_h: np.ndarray) -> np.ndarray:
    """:func:`line_medians` of the lines halfway between consecutive lattice rows (at positions
    ``row_t`` along the unit axis ``u``, rows ``s_t`` apart), in bins of ``s_w`` along the lines
    over the products' extent ``w`` (their coordinates across ``u``): (R - 1, B)."""
    w_axis = np.array([-u[1], u[0]])
    lines = 0.5 * (row_t[:-1] + row_t[1:])
    w0 = float(w.min()) - 0.5 * s_w
    n_bins = int(np.ceil((float(w.max()) + 0.5 * s_w - w0) / s_w))
    return line_medians(gap_xy @ u, gap_xy @ w_axis, gap_h, lines, _BAND_REL * s_t, w0, s_w, n_bins)


def joint_drops(xy: np.ndarray, rows: np.ndarray, gap_xy: np.ndarray, gap_h: np.ndarray,
                axis: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Median film drop at each line between consecutive rows of a lattice.

    Parameters
    ----------
    xy : (K, 2) product-top centres in the pack plane, metres.
    rows : (K,) row index of each product along one lattice axis (0 .. R-1, every row holding
        at least two products).
    gap_xy, gap_h : gap points off the products (:func:`off_products`), their heights.
    axis : (2,) direction across the rows; by default from the first row's centroid to the last's,
        which holds for a complete lattice only (rows of unequal extent tilt it).

    Returns
    -------
    drop : (R - 1,) median over the line's bins of :func:`line_drop` (NaN with no bin seen, and
        everywhere when a row index holds no product); line ``k`` lies between rows ``k`` and ``k + 1``.
    bins : (R - 1,) bins that median is taken over.
    """
    n_rows = int(rows.max()) + 1 if len(rows) else 0
    drop, bins = np.full(max(n_rows - 1, 0), np.nan), np.zeros(max(n_rows - 1, 0), dtype=np.int64)
    if n_rows < 2 or (np.bincount(rows, minlength=n_rows) == 0).any():
        return drop, bins  # (a row index holding no product: no lattice to read the joints of)
    row_pos = np.array([xy[rows == r].mean(axis=0) for r in range(n_rows)])
    u = row_pos[-1] - row_pos[0] if axis is None else np.asarray(axis, dtype=np.float64).copy()
    u /= max(float(np.linalg.norm(u)), 1e-12)
    w_axis = np.array([-u[1], u[0]])
    t, w = row_pos @ u, xy @ w_axis
    steps = [np.diff(np.sort(w[rows == r])) for r in range(n_rows)]
    steps = np.concatenate(steps)
    if (np.diff(t) <= 0).any() or not steps.size:
        return drop, bins  # no lattice along u
    s_t, s_w = float(np.median(np.diff(t))), float(np.median(steps))
    med = rows_line_medians(t, w, u, s_t, s_w, gap_xy, gap_h)
    for k in range(len(med)):
        d = line_drop(med, k)
        d = d[np.isfinite(d)]
        bins[k] = len(d)
        if len(d):
            drop[k] = float(np.median(d))
    return drop, bins


def best_valley_cut(xy: np.ndarray, pairs: np.ndarray, gap_xy: np.ndarray, gap_h: np.ndarray,
                    min_drop_m: float, min_side_rows: int = 2, min_part: int = 2) -> np.ndarray | None:
    """Bool side per node of the deepest film-valley cut of one pack, or None.

    Parameters
    ----------
    xy : (K, 2) product-top centres in the pack plane, metres.
    pairs : (E, 2) local node indices of the pack's edges (they give the lattice axes).
    gap_xy : (M, 2) gap points (between products) in the same plane coordinates.
    gap_h : (M,) their heights along the plane normal (negative: below the tops), metres.
    min_drop_m : required median depth of the valley below the lines one row to either side.
    min_side_rows : rows each part needs along the cut axis.
    min_part : nodes each part needs.
    """
    if len(pairs) < 3 or len(xy) < 2 * min_part or len(gap_h) < _MIN_BIN_SAMPLES:
        return None
    vec = xy[pairs[:, 1]] - xy[pairs[:, 0]]
    lengths = np.linalg.norm(vec, axis=1)
    theta = lattice_angle(vec)
    best: tuple[float, np.ndarray] | None = None
    for th in (theta, theta + np.pi / 2):
        u = np.array([np.cos(th), np.sin(th)])
        w_axis = np.array([-u[1], u[0]])
        cos = np.abs(vec @ u) / np.maximum(lengths, 1e-12)
        along, across = cos >= np.cos(np.radians(_AXIS_TOL_DEG)), cos <= np.sin(np.radians(_AXIS_TOL_DEG))
        if along.sum() < 2 or across.sum() < 1:
            continue
        s_t, s_w = float(np.median(lengths[along])), float(np.median(lengths[across]))
        t, w = xy @ u, xy @ w_axis
        rows = rows_along(t, s_t)
        n_rows = int(rows.max()) + 1
        if n_rows < 2 * min_side_rows:
            continue
        per_row = np.bincount(rows, minlength=n_rows)
        n_cols = int(rows_along(w, s_w).max()) + 1
        row_pos = np.array([t[rows == r].mean() for r in range(n_rows)])
        med = rows_line_medians(row_pos, w, u, s_t, s_w, gap_xy, gap_h)
        for k in range(min_side_rows - 1, n_rows - min_side_rows):
            # line k lies between rows k and k + 1; its neighbours are lines k - 1 and k + 1
            if k - 1 < 0 or k + 1 >= len(med):
                continue
            if min(per_row[k], per_row[k + 1]) < _MIN_FULL_ROW * n_cols:
                continue  # the rows either side of a joint are whole pack sides
            drop = line_drop(med, k)
            valid = np.isfinite(drop)
            if valid.sum() < MIN_BINS:
                continue
            d = drop[valid]
            depth = float(np.median(d))
            side = rows > k
            if depth < min_drop_m or float((d > 0).mean()) < _MIN_CONSISTENT \
                    or min(side.sum(), (~side).sum()) < min_part:
                continue
            if best is None or depth > best[0]:
                best = (depth, side)
    return None if best is None else best[1]


def film_valley_split(xy: np.ndarray, pairs: np.ndarray, gap_xy: np.ndarray, gap_h: np.ndarray,
                      min_drop_m: float, min_side_rows: int = 2, min_part: int = 2) -> np.ndarray:
    """(K,) int64 part label per node after cutting a pack at every film valley, recursively
    (all 0 when nothing is cut); arguments as :func:`best_valley_cut`, except that ``gap_xy`` may
    hold any points below the tops: those within half the median edge length of a product centre
    (on a product) are left out here. A part's lines lie between its own rows only."""
    labels = np.zeros(len(xy), dtype=np.int64)
    if len(pairs) < 3 or len(gap_h) < _MIN_BIN_SAMPLES:
        return labels
    half = 0.5 * float(np.median(np.linalg.norm(xy[pairs[:, 1]] - xy[pairs[:, 0]], axis=1)))
    off = off_products(gap_xy, xy, half)
    todo = [(np.arange(len(xy)), gap_xy[off], gap_h[off])]
    next_label = 1
    while todo:
        nodes, pts, hts = todo.pop()
        local = np.full(len(xy), -1, dtype=np.int64)
        local[nodes] = np.arange(len(nodes))
        inside = (local[pairs[:, 0]] >= 0) & (local[pairs[:, 1]] >= 0) if len(pairs) else np.zeros(0, bool)
        side = best_valley_cut(xy[nodes], local[pairs[inside]], pts, hts, min_drop_m, min_side_rows, min_part)
        if side is None:
            continue
        labels[nodes[side]] = next_label
        next_label += 1
        for part in (nodes[side], nodes[~side]):  # each part keeps the points over its own extent
            lo, hi = xy[part].min(axis=0) - 2 * half, xy[part].max(axis=0) + 2 * half
            within = ((pts >= lo) & (pts <= hi)).all(axis=1)
            todo.append((part, pts[within], hts[within]))
    _, labels = np.unique(labels, return_inverse=True)
    return labels.astype(np.int64)
