"""Row-gap split of a pack (beyond the seed paper): packs side by side with a small gap or
misaligned.

Two packs standing side by side with a gap of a few millimetres link into one component: each
edge across the gap is only a few per cent longer than the pack's spacing, inside the median
cut's tolerance. But the edges across the gap are longer *together*: the gap runs straight
through the lattice, between two rows. This rule finds the lattice rows along each of the
pack's two lattice axes and tests every boundary between consecutive rows: when the edges that
cross it are longer than the pack's other edges of that direction by at least ``min_gap_m`` and
by ``z`` standard errors of the difference (the noise measured on the pack's own edges), and
almost all of them are longer than the others' median, the pack is cut there. The same test on
the sideways component of the crossing edges finds two packs shifted along the boundary (the
paper's "misalignment": a 10 mm shift lengthens a 66 mm edge by only 0.8 mm, which no length
test sees, but it turns every crossing edge by the same 10 mm). Parts are tested
again, so three packs in a row come apart. Nothing changes inside one pack with a regular
lattice, whatever its spacing; packs pressed together with *no* gap (exactly aligned) are left
to the lattice prior.

Units: metres. Inputs are product-top centres of one pack (camera frame), its kept edges and
its plane normal.
"""

from __future__ import annotations

import numpy as np

from framework.robust import MAD_TO_SIGMA, sorted_row_medians

_AXIS_TOL_DEG = 20.0
"""Edges within this angle of a lattice axis are that axis's edges."""
_ROW_BREAK = 0.5
"""A new row starts where consecutive projections on an axis differ by this x spacing."""
_MIN_CONSISTENT = 0.8
"""Fraction of the crossing edges that must be longer than the other edges' median."""
_MEDIAN_SE = 1.2533
"""Standard error of a median relative to a mean's (sqrt(pi / 2)), for normal noise."""
MIN_EDGE_SIGMA_M = 0.0005
"""Floor of the per-edge noise estimate (centroid jitter), metres."""


def plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane with unit ``normal``."""
    n = np.asarray(normal, dtype=np.float64)
    e1 = np.cross(n, [0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def plane_xy(centres: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(K, 2) coordinates of ``centres`` in the plane with unit ``normal`` (:func:`plane_axes`),
    about their mean."""
    e1, e2 = plane_axes(normal)
    c = centres - centres.mean(axis=0)
    return np.stack([c @ e1, c @ e2], axis=1)


def lattice_components(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each edge vector's part along its lattice axis and across it (:func:`lattice_angle`):
    ``second`` (E,) bool, the edge lies along the second axis; ``length`` (E,) its extent along
    its axis (positive); ``shift`` (E,) its extent across, signed as if the edge pointed along
    its axis's positive direction."""
    theta = lattice_angle(vec)
    a, b = vec @ np.array([np.cos(theta), np.sin(theta)]), vec @ np.array([-np.sin(theta), np.cos(theta)])
    second = np.abs(b) > np.abs(a)
    return second, np.where(second, np.abs(b), np.abs(a)), np.where(second, a * np.sign(b), b * np.sign(a))


def lattice_angle(vectors_2d: np.ndarray) -> float:
    """Direction (radians) of a square-ish lattice's first axis from its edge vectors (mod 90 deg)."""
    return lattice_direction(vectors_2d)[0]


def lattice_direction(vectors_2d: np.ndarray) -> tuple[float, float]:
    """:func:`lattice_angle` and how well the edge vectors agree with one square lattice:
    ``|sum w e^(4 i theta)| / sum w`` with their lengths ``w`` as weights (1 when every vector
    lies along one of two perpendicular axes, 0 for a hexagonal lattice's three directions)."""
    ang = np.arctan2(vectors_2d[:, 1], vectors_2d[:, 0])
    w = np.linalg.norm(vectors_2d, axis=1)
    z = (w * np.exp(4j * ang)).sum()
    total = float(w.sum())
    return float(np.angle(z) / 4.0), (abs(z) / total if total > 0 else 0.0)


def rows_along(t: np.ndarray, spacing: float) -> np.ndarray:
    """Row index of every projection ``t`` (rows split where sorted values jump > half a spacing)."""
    order = np.argsort(t, kind="stable")
    jumps = np.diff(t[order]) > _ROW_BREAK * spacing
    rows = np.empty(len(t), dtype=np.int64)
    rows[order] = np.concatenate([[0], np.cumsum(jumps)])
    return rows


def _spread(values: np.ndarray, ref: float, floor_m: float = MIN_EDGE_SIGMA_M) -> float:
    """Robust standard deviation of ``values`` about ``ref`` (1.4826 MAD), at least ``floor_m``."""
    return max(MAD_TO_SIGMA * float(np.median(np.abs(values - ref))), floor_m)


def _masked_medians(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``np.median(values[row])`` for every row of the (R, E) bool ``mask`` (rows with at least
    one True), exactly: the middle value, or the mean of the middle two."""
    return sorted_row_medians(np.sort(np.where(mask, values, np.inf), axis=1), mask.sum(axis=1))


def _excess_rows(values: np.ndarray, cross: np.ndarray, other: np.ndarray, z: float, minimum: float,
                 min_sigma_m: float = MIN_EDGE_SIGMA_M) -> tuple[np.ndarray, np.ndarray]:
    """Per row of the (R, E) bool masks ``cross`` and ``other`` (each row with at least one
    crossing and one other edge): the median excess of ``values[cross]`` over ``values[other]``
    (0 unless nearly all crossing edges agree in sign), and the excess it needs: at least
    ``minimum`` and ``z`` standard errors of the difference of the two medians, with the per-edge
    noise at least ``min_sigma_m``."""
    ref = _masked_medians(values, other)
    spread = MAD_TO_SIGMA * _masked_medians(np.abs(values[None, :] - ref[:, None]), other)
    sigma = np.maximum(spread, min_sigma_m)
    excess = _masked_medians(values, cross) - ref  # the median: one noisy edge is no gap
    n_c, n_o = cross.sum(axis=1), other.sum(axis=1)
    agree = (np.sign(values[None, :] - ref[:, None]) == np.sign(excess)[:, None]) & cross
    excess = np.where(agree.sum(axis=1) / np.maximum(n_c, 1) < _MIN_CONSISTENT, 0.0, excess)  # not all agree
    need = np.maximum(minimum, z * _MEDIAN_SE * sigma * np.sqrt(1.0 / n_c + 1.0 / n_o))
    return excess, need


def best_row_cut(xy: np.ndarray, pairs: np.ndarray, min_gap_m: float, z: float, min_part: int,
                 min_shift_m: float | None = None, min_sigma_m: float = MIN_EDGE_SIGMA_M) -> np.ndarray | None:
    """Bool side per node of the strongest row-gap cut of one pack, or None when no boundary
    between lattice rows passes the test (see the module docstring).

    Parameters
    ----------
    xy : (K, 2) centres in the pack plane, metres.
    pairs : (E, 2) local node indices of the pack's edges.
    min_gap_m : smallest median excess length of the crossing edges along the axis, metres.
    z : required excess in standard errors.
    min_part : nodes each side needs.
    min_shift_m : smallest median sideways shift of the crossing edges (packs misaligned by
        that much); None: ``min_gap_m``.
    min_sigma_m : floor of the per-edge noise (:func:`edge_noise` of the packs linked with it).
    """
    if len(pairs) < 3 or len(xy) < 2 * min_part:
        return None
    shift_min = min_gap_m if min_shift_m is None else min_shift_m
    vec = xy[pairs[:, 1]] - xy[pairs[:, 0]]
    theta = lattice_angle(vec)
    best: tuple[float, np.ndarray] | None = None
    for th in (theta, theta + np.pi / 2):
        u = np.array([np.cos(th), np.sin(th)])
        a = vec @ u
        b = vec @ np.array([-u[1], u[0]])
        cos = np.abs(a) / np.maximum(np.linalg.norm(vec, axis=1), 1e-12)
        along = cos >= np.cos(np.radians(_AXIS_TOL_DEG))
        if along.sum() < 3:
            continue
        flip = np.where(a < 0, -1.0, 1.0)  # every edge oriented along +u
        a, b = a * flip, b * flip
        rows = rows_along(xy @ u, float(np.median(a[along])))
        ra, rb = rows[pairs[:, 0]], rows[pairs[:, 1]]
        lo = np.minimum(ra, rb)
        axis_edges = along & (np.abs(ra - rb) == 1)
        # every boundary between consecutive rows at once: row r of the masks is boundary r
        bounds = np.arange(int(rows.max()))
        cross = axis_edges[None, :] & (lo[None, :] == bounds[:, None])
        other = axis_edges[None, :] & ~cross
        n_side = (rows[None, :] > bounds[:, None]).sum(axis=1)
        ok = (cross.sum(axis=1) >= 2) & (other.sum(axis=1) >= 2) & (np.minimum(n_side, len(rows) - n_side) >= min_part)
        if not ok.any():
            continue
        cand = bounds[ok]
        gap, need_gap = _excess_rows(a, cross[ok], other[ok], z, min_gap_m, min_sigma_m)  # packs apart along u
        shift, need_shift = _excess_rows(b, cross[ok], other[ok], z, shift_min, min_sigma_m)  # ... or shifted
        scores = np.maximum(gap / need_gap, np.abs(shift) / need_shift)
        for r, score in zip(cand.tolist(), scores.tolist(), strict=True):
            if score >= 1.0 and (best is None or score > best[0]):
                best = (score, rows > r)
    return None if best is None else best[1]


def best_bridge_cut(xy: np.ndarray, pairs: np.ndarray, min_gap_m: float, z: float, min_part: int,
                    min_shift_m: float, min_sigma_m: float = MIN_EDGE_SIGMA_M) -> np.ndarray | None:
    """Bool side per node of the strongest bridge cut of one pack, or None.

    A bridge is an edge whose removal disconnects the pack. Two packs misaligned by a fraction
    of a product often touch through one pair of products only: rows do not run through both,
    so :func:`best_row_cut` sees no boundary, but the one edge is turned off the lattice axes by
    the misalignment (or lengthened by the gap). A bridge with at least ``min_part`` nodes each
    side is cut when its sideways shift from its lattice axis exceeds ``min_shift_m``, or its
    length exceeds the median of its axis's other edges by ``min_gap_m``, each by ``z``
    standard deviations of the pack's own edges as well (one edge: no standard error).

    Parameters
    ----------
    xy, pairs, min_gap_m, z, min_part, min_sigma_m : as in :func:`best_row_cut`.
    min_shift_m : smallest sideways shift, metres.
    """
    import networkx as nx

    if len(pairs) < 3 or len(xy) < 2 * min_part:
        return None
    graph = nx.Graph()
    graph.add_nodes_from(range(len(xy)))
    graph.add_edges_from(map(tuple, pairs.tolist()))
    bridges = {frozenset(e) for e in nx.bridges(graph)}
    if not bridges:
        return None
    second, length, shift = lattice_components(xy[pairs[:, 1]] - xy[pairs[:, 0]])
    shift = np.abs(shift)
    is_bridge = np.array([frozenset(e) in bridges for e in pairs.tolist()])
    best: tuple[float, np.ndarray] | None = None
    for k in np.flatnonzero(is_bridge):
        other = ~is_bridge & (second == second[k])
        if other.sum() < 2:
            continue
        ref_len, ref_shift = float(np.median(length[other])), float(np.median(shift[other]))
        sig_len = _spread(length[other], ref_len, min_sigma_m)
        sig_shift = _spread(shift[other], ref_shift, min_sigma_m)
        score = max((length[k] - ref_len) / max(min_gap_m, z * sig_len),
                    (shift[k] - ref_shift) / max(min_shift_m, z * sig_shift))
        if score < 1.0 or (best is not None and score <= best[0]):
            continue
        graph.remove_edge(*pairs[k].tolist())
        side_nodes = nx.node_connected_component(graph, int(pairs[k, 0]))
        graph.add_edge(*pairs[k].tolist())
        side = np.zeros(len(xy), dtype=bool)
        side[list(side_nodes)] = True
        if min(side.sum(), (~side).sum()) >= min_part:
            best = (score, side)
    return None if best is None else best[1]


def row_gap_split(centres: np.ndarray, normal: np.ndarray, pairs: np.ndarray, min_gap_m: float, z: float,
                  min_part: int = 2, min_shift_m: float | None = None, bridges: bool = False,
                  bridge_min_part: int = 3, min_sigma_m: float = MIN_EDGE_SIGMA_M) -> np.ndarray:
    """Part index per node after cutting a pack at every row gap, recursively.

    Parameters
    ----------
    centres : (K, 3) product-top centres, metres.
    normal : (3,) unit pack plane normal.
    pairs : (E, 2) local node indices (0..K-1) of the pack's kept edges.
    min_gap_m, z, min_part, min_shift_m, min_sigma_m : see :func:`best_row_cut`.
    bridges : also cut at bridges (:func:`best_bridge_cut`) with ``bridge_min_part`` nodes each side.

    Returns
    -------
    (K,) int64 part labels 0..P-1 (all 0 when nothing is cut).
    """
    xy = plane_xy(centres, normal)
    labels = np.zeros(len(centres), dtype=np.int64)
    todo = [np.arange(len(centres))]
    next_label = 1
    while todo:
        nodes = todo.pop()
        local = np.full(len(centres), -1, dtype=np.int64)
        local[nodes] = np.arange(len(nodes))
        inside = (local[pairs[:, 0]] >= 0) & (local[pairs[:, 1]] >= 0) if len(pairs) else np.zeros(0, bool)
        side = best_row_cut(xy[nodes], local[pairs[inside]], min_gap_m, z, min_part, min_shift_m, min_sigma_m)
        if side is None and bridges:
            side = best_bridge_cut(xy[nodes], local[pairs[inside]], min_gap_m, z, bridge_min_part,
                                   min_gap_m if min_shift_m is None else min_shift_m, min_sigma_m)
        if side is None:
            continue
        labels[nodes[side]] = next_label
        next_label += 1
        todo.extend([nodes[side], nodes[~side]])
    _, labels = np.unique(labels, return_inverse=True)
    return labels.astype(np.int64)


def edge_noise(centres: np.ndarray, normal: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(2 E,) deviations of one pack's edges from its lattice, metres: each edge's length along
    its lattice axis and its sideways shift (:func:`lattice_components`), less the median of its
    axis's edges. Pooled over the packs of a surface-graph component, their spread is the centres'
    noise that one small pack's few edges understate (three edges of a 2 x 2 pack can agree by
    chance to a millimetre under 5 mm noise)."""
    if len(pairs) < 3:
        return np.zeros(0)
    xy = plane_xy(centres, normal)
    second, length, shift = lattice_components(xy[pairs[:, 1]] - xy[pairs[:, 0]])
    out = []
    for axis in (False, True):
        on = second == axis
        if on.sum() >= 2:
            out += [length[on] - np.median(length[on]), shift[on] - np.median(shift[on])]
    return np.concatenate(out) if out else np.zeros(0)
