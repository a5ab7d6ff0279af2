"""Pose estimator ``plane_ransac``: a plane and a minimum-area rectangle per group (paper 3.1, 3.2.3).

Units: metres, degrees; frame: the camera frame (OpenCV: x right, y down, z forward). The
returned pose is ``camera_from_item`` per FORMATS.md: origin at the top-face centre, +z the
plane normal towards the camera, +x along the rectangle's longer side (sign chosen so +x has
a non-negative camera-x component), proper rotation.

Steps:

1. The group's pixels' points; a RANSAC plane (Open3D tensor ``segment_plane``, seeded with
   ``o3d.utility.random.seed(seed)`` before each call, all iterations run so the result is
   reproducible) on an evenly strided subsample of at most ``ransac_max_points``, two
   least-squares refits on a larger subsample, then inliers over all points.
2. **Box** (no ``spacing_m`` in the group's info): the inlier pixels as an image mask (with
   ``bridge_dropouts``, unmeasured pixels next to inliers join it, so a dark, speckled face
   stays solid), opened by a ``border_trim_m`` square (thin spurs of flying pixels go), and
   only its large 8-connected parts kept (stray coplanar pixels go; a face split by dropouts
   stays whole); of those, the measured inliers give the rectangle.
   Their outer contours are projected into the plane and ``cv2.minAreaRect`` gives centre,
   axes and size; a side along the pixel grid is
   pushed out by ``edge_expand_px`` pixels, because its contour pixel centres lie on average
   half a pixel inside the true edge (see :func:`edge_inset_m`).
3. **Pack** (``spacing_m`` in info, from ``surface_graph``): the product centres are projected
   into the plane; their minimum-area rectangle grown by half the spacing on each side bounds
   the products' outlines (rows x spacing by cols x spacing, the ground-truth definition).
   With ``pack_lattice_axes`` the rectangle's sides follow the products' lattice instead
   (:func:`lattice_rect`), so a pack with a top missing keeps the axes of its rows.

4. Beyond the paper, with ``max_covered_fraction`` < 1: the measured pixels inside the returned
   rectangle's projection that lie ``cover_height_m`` or more above its plane are counted
   (:func:`covered_fraction`); above that fraction the item fails as "covered": another item
   rests on it (its visible part is not the item) or its rectangle reaches over a taller one.

Score in [0, 1]: (fraction of the group's points that are kept plane inliers) x (rectangle
fill: the kept pixels' metric area for a box, products x spacing^2 for a pack, over the
rectangle's area, capped at 1). Expected failures are a returned :class:`PoseFailure`.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field

from framework.hookspecs import hookimpl
from framework.plane_fit import fit_plane
from framework.registry import StageRegistry
from framework.stages import POSE, Stage, StageParams
from framework.types import Capture, Group, Item, PoseFailure, Regions
from plugins.pack_rows import lattice_direction, rows_along


# -- numeric helpers ---------------------------------------------------------------------------
def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two (3,) vectors with the same products and differences, without its
    per-call overhead (~60 us).

    Returns
    -------
    (3,) array of the inputs' result dtype.
    """
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right-handed in-plane axes (e1, e2) with ``e1 x e2 = normal``; e1 follows camera x.

    Parameters
    ----------
    normal : (3,) unit vector.

    Returns
    -------
    e1, e2 : (3,) unit vectors.
    """
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ normal) * normal
    e1 /= np.linalg.norm(e1)
    return e1, cross3(normal, e1)


def min_area_rect(coords: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Minimum-area rectangle of 2D points, long side first.

    Parameters
    ----------
    coords : (K, 2) float64 in-plane coordinates, metres (K >= 1).

    Returns
    -------
    centre : (2,) rectangle centre.
    long_axis : (2,) unit direction of the longer side ((1, 0) for a single point).
    size : (long, short) side lengths, metres.
    """
    off = coords.mean(axis=0)
    rect = cv2.minAreaRect((coords - off).astype(np.float32))
    corners = cv2.boxPoints(rect).astype(np.float64)
    e0, e1 = corners[1] - corners[0], corners[2] - corners[1]
    l0, l1 = float(np.linalg.norm(e0)), float(np.linalg.norm(e1))
    if l1 > l0:
        e0, l0, l1 = e1, l1, l0
    axis = e0 / l0 if l0 > 0 else np.array([1.0, 0.0])
    return np.asarray(rect[0], dtype=np.float64) + off, axis, (l0, l1)


_NEIGHBOUR_REL = 1.25
"""Two centres are lattice neighbours when they are closer than this times the nearer of their
own nearest-neighbour distances (a square lattice's diagonals, 1.41 spacings, are not; of
oblong products only the shorter side's neighbours are, which give the same axes)."""


def lattice_rect(xy: np.ndarray, spacing: float, min_agreement: float
                 ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]] | None:
    """:func:`min_area_rect`'s output for product centres ``xy`` (K, 2), but with the sides along
    the products' lattice: the direction (mod 90 deg) of the centre-to-centre vectors of
    neighbours (see ``_NEIGHBOUR_REL``), their lengths as weights, refined by :func:`lattice_turn`
    (rows about ``spacing`` apart). A pack seen in part (a top missing at a corner or inside)
    keeps the axes of its rows, where the minimum-area rectangle of an L or a staircase of
    centres turns off them. None when no centre has a neighbour, or when the vectors agree with
    one square lattice by less than ``min_agreement``
    (:func:`plugins.pack_rows.lattice_direction`), for which the minimum-area rectangle stays."""
    if len(xy) < 2 or not spacing > 0:
        return None
    i, j = np.triu_indices(len(xy), k=1)
    vec = xy[j] - xy[i]
    length = np.linalg.norm(vec, axis=1)
    # each centre's nearest neighbour (pieces of one top share a centre: not their own neighbours)
    dist = np.full((len(xy), len(xy)), np.inf)
    dist[i, j] = dist[j, i] = np.where(length > 0, length, np.inf)
    nearest = dist.min(axis=1)
    near = (length > 0) & (length <= _NEIGHBOUR_REL * np.minimum(nearest[i], nearest[j]))
    if not near.any():
        return None
    theta, agreement = lattice_direction(vec[near])
    if agreement < min_agreement:
        return None
    u = np.array([np.cos(theta), np.sin(theta)])
    t, s = xy @ u, xy @ np.array([-u[1], u[0]])
    theta += float(np.arctan(lattice_turn(t, s, spacing)))
    u = np.array([np.cos(theta), np.sin(theta)])
    w = np.array([-u[1], u[0]])
    t, s = xy @ u, xy @ w
    lo, hi = np.array([t.min(), s.min()]), np.array([t.max(), s.max()])
    mid = 0.5 * (lo + hi)
    centre = mid[0] * u + mid[1] * w
    lt, ls = float(hi[0] - lo[0]), float(hi[1] - lo[1])
    return (centre, u, (lt, ls)) if lt >= ls else (centre, w, (ls, lt))


def lattice_turn(t: np.ndarray, s: np.ndarray, spacing: float) -> float:
    """Slope (tan of the turn) that aligns axes ``(t, s)`` with a lattice of centres close to
    them: the rows (centres of one ``s`` level, :func:`plugins.pack_rows.rows_along`) run along
    ``t`` turned by ``d``, so within a row ``s`` grows by ``d`` per unit of ``t``, and within a
    column ``t`` by ``-d`` per unit of ``s``; ``d`` is the least-squares slope over all rows and
    columns at once (every product, over the pack's whole extent, so it is steadier than the
    neighbour directions it starts from). 0 with no row or column of two centres."""
    num = den = 0.0
    for along, across in ((t, s), (s, t)):
        line = rows_along(across, spacing)
        n = np.bincount(line).astype(np.float64)
        da = along - (np.bincount(line, weights=along) / n)[line]
        dc = across - (np.bincount(line, weights=across) / n)[line]
        sign = 1.0 if along is t else -1.0
        num += sign * float(da @ dc)
        den += float(da @ da)
    return num / den if den > 0 else 0.0


def pose_from_rect(normal: np.ndarray, origin: np.ndarray, e1: np.ndarray, e2: np.ndarray,
                   centre2d: np.ndarray, axis2d: np.ndarray) -> np.ndarray:
    """camera_from_item from an in-plane rectangle.

    Parameters
    ----------
    normal : (3,) plane normal towards the camera (item +z).
    origin : (3,) point of the plane the 2D coordinates are measured from.
    e1, e2 : (3,) in-plane axes of the 2D coordinates.
    centre2d : (2,) rectangle centre.
    axis2d : (2,) unit long-side direction (item +x, flipped to a non-negative camera x).

    Returns
    -------
    (4, 4) float64 proper rigid transform.
    """
    x = axis2d[0] * e1 + axis2d[1] * e2
    x /= np.linalg.norm(x)
    if x[0] < -1e-9 or (abs(x[0]) <= 1e-9 and x[1] < 0):
        x = -x
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, cross3(normal, x), normal
    pose[:3, 3] = origin + centre2d[0] * e1 + centre2d[1] * e2
    return pose


def edge_inset_m(axis: np.ndarray, size_x_m: float, size_y_m: float, pitch_m: float,
                 expand_px: float) -> tuple[float, float]:
    """Expected inset of a rectangle's contour pixel centres from its true edges, per side.

    A side running along the pixel grid has all its boundary pixel centres at the same
    sub-pixel offset, on average half a pixel inside; a side at any other angle sweeps through
    all offsets within one pixel of run-out, so its extreme pixel centres touch the edge. The
    full ``expand_px`` applies to grid-aligned sides and fades to 0 once a side drifts by one
    pixel across its length.

    Parameters
    ----------
    axis : (3,) the rectangle's +x axis in the camera frame (its x, y parts give the image angle).
    size_x_m, size_y_m : measured side lengths, metres.
    pitch_m : pixel footprint on the plane, metres.
    expand_px : inset of a grid-aligned side, pixels.

    Returns
    -------
    (inset of the sides bounding x, inset of the sides bounding y), metres.
    """
    ang = np.arctan2(axis[1], axis[0])
    off = abs(np.sin(2.0 * ang)) / 2.0  # ~ sine of the angle to the nearest image axis
    run_y = size_y_m / pitch_m * off    # drift of the sides that bound x (they run along y)
    run_x = size_x_m / pitch_m * off
    return (expand_px * pitch_m * max(0.0, 1.0 - run_y), expand_px * pitch_m * max(0.0, 1.0 - run_x))


def main_parts(mask: np.ndarray, trim_px: int, keep_fraction: float) -> np.ndarray:
    """Open a binary mask by a ``2 trim_px + 1`` square, keep its large 8-connected parts.

    The largest part is kept, and every part at least ``keep_fraction`` of its size (a face
    split by a line of dropouts); smaller parts (stray pixels) are removed.

    Parameters
    ----------
    mask : (h, w) uint8 {0, 1}, with at least ``trim_px + 1`` empty pixels of border.
    trim_px : opening radius in pixels (0: no opening).
    keep_fraction : in (0, 1]; 1 keeps only the largest part.

    Returns
    -------
    (h, w) bool (all False when nothing survives).
    """
    if trim_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * trim_px + 1, 2 * trim_px + 1))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    n, lab = cv2.connectedComponents(mask, connectivity=8)
    if n < 2:
        return np.zeros(mask.shape, dtype=bool)
    if n == 2:
        return lab == 1
    sizes = np.bincount(lab.ravel(), minlength=n)
    sizes[0] = 0
    keep = sizes >= keep_fraction * sizes.max()
    keep[0] = False
    return keep[lab]


def plane_pixel_area_m2(points: np.ndarray, normal: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """Metric area each pixel covers on a plane: ``z^3 / (fx fy |n . p|)``.

    Parameters
    ----------
    points : (N, 3) camera-frame points on the plane, metres.
    normal : (3,) plane unit normal.

    Returns
    -------
    (N,) square metres.
    """
    z = points[:, 2]
    return z ** 3 / (fx * fy * np.maximum(np.abs(points @ normal), 1e-9))


_COVER_SAMPLES = 4096  # pixels of a face's rectangle examined by covered_fraction (evenly strided)


def covered_fraction(capture: Capture, corners: np.ndarray, normal: np.ndarray, origin: np.ndarray,
                     height_m: float) -> float:
    """Fraction of the measured pixels inside a top face's projected rectangle (an evenly
    strided sample of about ``_COVER_SAMPLES`` of them) that lie at least ``height_m`` above
    its plane (along ``normal``, towards the camera); 0 when none of
    its pixels is measured or it projects outside the image.

    Parameters
    ----------
    corners : (4, 3) camera-frame corners of the top face; normal, origin : (3,) its plane.
    """
    h, w = capture.shape
    uv = capture.camera.project(np.asarray(corners, dtype=np.float64))
    if not np.isfinite(uv).all():
        return 0.0
    u0, v0 = (max(0, int(np.floor(x))) for x in uv.min(axis=0))
    u1, v1 = min(w, int(np.ceil(uv[:, 0].max())) + 1), min(h, int(np.ceil(uv[:, 1].max())) + 1)
    if u1 <= u0 or v1 <= v0:
        return 0.0
    inside = np.zeros((v1 - v0, u1 - u0), np.uint8)
    cv2.fillConvexPoly(inside, np.round(uv - (u0, v0)).astype(np.int32), 1)
    step = max(1, int(np.sqrt(inside.size / _COVER_SAMPLES)))  # an evenly strided sample of the face
    rows, cols = slice(v0, v1, step), slice(u0, u1, step)
    sel = (inside[::step, ::step] > 0) & capture.valid[rows, cols]
    if not sel.any():
        return 0.0
    normal32 = np.asarray(normal, dtype=np.float32)
    heights = capture.points[rows, cols][sel] @ normal32 - np.float32(np.dot(origin, normal))
    return float(np.count_nonzero(heights >= height_m)) / float(heights.size)


class PlaneRansac(Stage):
    """RANSAC plane + minimum-area rectangle: a box top, or a pack from its product centres."""

    kind = POSE
    name = "plane_ransac"

    class Params(StageParams):
        distance_threshold_m: float = Field(default=0.005, gt=0.0, le=0.1)
        """A point is a plane inlier within this distance of the plane."""
        ransac_iterations: int = Field(default=50, ge=1, le=100000)
        """RANSAC iterations, all of them run (50 miss every all-inlier triple with probability
        (1 - 0.5^3)^50 = 1e-3 when half the points are inliers)."""
        ransac_max_points: int = Field(default=500, ge=3)
        """RANSAC runs on an evenly strided subsample of at most this many points."""
        refit_max_points: int = Field(default=5000, ge=3)
        """The least-squares refits use an evenly strided subsample of at most this many points."""
        min_points: int = Field(default=20, ge=3)
        """Groups with fewer measured pixels fail ("too few points")."""
        min_inlier_ratio: float = Field(default=0.3, ge=0.0, le=1.0)
        """The plane must explain at least this fraction of the group's points."""
        curved_band_m: float = Field(default=0.04, ge=0.0, le=0.5)
        """When the plane explains too little (a bulged sack top), the mean plane of the points
        within this distance is the top face instead; 0 disables it."""
        curved_min_gain: float = Field(default=0.2, ge=0.0, le=10.0)
        """A box face is taken as curved, its rectangle bounding every point within
        ``curved_band_m``, when that band holds this fraction more points than the strict inliers."""
        border_trim_m: float = Field(default=0.003, ge=0.0, le=0.1)
        """Box: the inlier mask is opened by a square of this half-size, removing thinner spurs."""
        keep_part_fraction: float = Field(default=0.25, gt=0.0, le=1.0)
        """Box: besides the largest inlier part, parts at least this fraction of its size are kept
        (a face split by a line of dropouts); smaller ones are strays."""
        bridge_dropouts: bool = False
        """Box: unmeasured pixels between inliers (a closing by the trimming square) count as the
        face for the border trimming and the part sizes (a dark, speckled face is not eaten to
        its solid patches); the rectangle still comes from measured inliers only."""
        edge_expand_px: float = Field(default=0.5, ge=0.0, le=5.0)
        """Box: a rectangle side along the pixel grid is pushed out by this many pixel footprints."""
        min_side_m: float = Field(default=0.01, gt=0.0)
        """A rectangle with a shorter side is degenerate (failure)."""
        max_covered_fraction: float = Field(default=1.0, ge=0.0, le=1.0)
        """Beyond the paper: an item whose top-face rectangle lies more than this fraction under
        surfaces ``cover_height_m`` or more above it fails ("covered"): another item rests on it,
        or the rectangle reaches over a taller neighbour. 1 disables the check."""
        cover_height_m: float = Field(default=0.05, gt=0.0, le=2.0)
        """A measured point this far above the top-face plane covers the face, metres."""
        pack_lattice_axes: bool = False
        """Beyond the paper: a pack's rectangle has its sides along its products' lattice (the
        directions between neighbouring centres) instead of being the minimum-area rectangle of
        the centres, which turns off the rows when a top is missing at a corner or inside."""
        lattice_min_agreement: float = Field(default=0.5, ge=0.0, le=1.0)
        """``pack_lattice_axes``: how well the neighbour directions must agree with one square
        lattice (1 perfectly, 0 hexagonal); below, the minimum-area rectangle stays."""
        max_pack_side_m: float = Field(default=0.0, ge=0.0, le=10.0)
        """Beyond the paper, 0 = off: a pack whose rectangle is longer than this is not offered but
        returned as a failure ("merged packs?"): packs pressed together with no visible gap came out
        as one, and a robot sent to it would grab several at once."""
        max_pack_products: int = Field(default=0, ge=0, le=100000)
        """Beyond the paper, 0 = off: likewise for a pack of more products than this."""

    params: Params

    def estimate(self, capture: Capture, regions: Regions, group: Group) -> Item | PoseFailure:
        """Pose and size of one group, or a :class:`PoseFailure` with the reason."""
        out = self._estimate(capture, regions, group)
        p = self.params
        if isinstance(out, Item) and p.max_covered_fraction < 1.0:
            covered = covered_fraction(capture, out.top_corners(), out.pose[:3, 2], out.center, p.cover_height_m)
            if covered > p.max_covered_fraction:
                return PoseFailure(f"covered: {covered:.0%} of its top face lies under surfaces "
                                   f"{p.cover_height_m * 100:.0f} cm or more above it (max_covered_fraction "
                                   f"{p.max_covered_fraction})", region_ids=out.region_ids)
        return out

    def _estimate(self, capture: Capture, regions: Regions, group: Group) -> Item | PoseFailure:
        p = self.params
        ids = tuple(int(r) for r in group.region_ids)
        idx = regions.pixels_of(ids)
        if idx.size < p.min_points:
            return PoseFailure(f"too few points: {idx.size} < min_points {p.min_points}", region_ids=ids)
        flat = capture.points.reshape(-1, 3)
        pts = np.take(flat, idx, axis=0)
        fit = fit_plane(pts, p.distance_threshold_m, p.ransac_iterations, p.ransac_max_points,
                        p.refit_max_points, self.seed)
        if fit is None:
            return PoseFailure("no plane found", region_ids=ids)
        normal, offset, inl, origin = fit
        ratio = float(inl.mean())
        if ratio < p.min_inlier_ratio and p.curved_band_m > p.distance_threshold_m:
            # a soft or bulged top (a sack, a domed lid) is no plane at the sensor's precision:
            # take the mean plane of the points within a wider band as its top face
            wide = fit_plane(pts, p.curved_band_m, p.ransac_iterations, p.ransac_max_points,
                             p.refit_max_points, self.seed)
            if wide is not None and float(wide[2].mean()) >= p.min_inlier_ratio:
                normal, offset, inl, origin = wide
                ratio = float(inl.mean())
        if ratio < p.min_inlier_ratio:
            return PoseFailure(f"plane explains only {ratio:.0%} of {idx.size} points "
                               f"(min_inlier_ratio {p.min_inlier_ratio})", region_ids=ids)
        e1, e2 = plane_basis(normal)
        spacing = group.info.get("spacing_m") if group.info else None
        if spacing is not None and np.isfinite(spacing) and spacing > 0:
            return self._pack(regions, group, ids, float(spacing), normal, origin, e1, e2, ratio)
        if p.curved_band_m > p.distance_threshold_m:
            # a curved top (a sack, a domed lid): when the band around the plane holds clearly more
            # of the region than the strict inliers, the face is the band (its rim drops below the
            # strict distance but belongs to the top face); a flat face keeps its strict inliers so
            # flying pixels near it do not widen the rectangle
            band = np.abs(pts @ normal.astype(np.float32) + np.float32(offset)) <= p.curved_band_m
            if band.sum() > (1.0 + p.curved_min_gain) * inl.sum():
                inl = band
        return self._box(capture, ids, idx, inl, normal, origin, e1, e2)

    def _box(self, capture: Capture, ids: tuple[int, ...], idx: np.ndarray, inl: np.ndarray,
             normal: np.ndarray, origin: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> Item | PoseFailure:
        p = self.params
        cam = capture.camera
        _, w = capture.shape
        f = 0.5 * (cam.fx + cam.fy)
        pitch = float(origin[2]) / f  # metres per pixel on the plane (view-aligned approximation)
        trim = int(round(p.border_trim_m / pitch)) if pitch > 0 else 0
        v, u = np.divmod(idx[inl], w)
        pad = trim + 1
        u0, v0 = int(u.min()) - pad, int(v.min()) - pad
        shape = (int(v.max()) - v0 + 1 + pad, int(u.max()) - u0 + 1 + pad)
        mask = np.zeros(shape, dtype=np.uint8)
        mask[v - v0, u - u0] = 1
        dense = mask
        if p.bridge_dropouts:
            # a dark or shiny face loses scattered pixels: they belong to it, or the opening below
            # would eat a speckled face down to its few solid patches
            h_img = capture.shape[0]
            ys, xs = slice(max(v0, 0), min(v0 + shape[0], h_img)), slice(max(u0, 0), min(u0 + shape[1], w))
            invalid = np.ones(shape, dtype=bool)
            invalid[ys.start - v0:ys.stop - v0, xs.start - u0:xs.stop - u0] = ~capture.valid[ys, xs]
            # a closing fills the gaps between inliers but does not grow the face's outline, so a
            # sparse fragment is not turned into a face the trimming would keep
            k = np.ones((2 * max(trim, 1) + 1,) * 2, np.uint8)
            near = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k) > 0
            dense = (mask > 0) | (invalid & near)
            dense[:pad] = dense[-pad:] = False
            dense[:, :pad] = dense[:, -pad:] = False
            dense = dense.astype(np.uint8)
        part = main_parts(dense, trim, p.keep_part_fraction)
        kept = int(part.sum())
        part &= mask > 0  # measured inliers only: their points give the rectangle
        if int(part.sum()) < p.min_points:
            return PoseFailure(f"too few points after border trimming: {int(part.sum())} < min_points "
                               f"{p.min_points}", region_ids=ids)
        contours, _ = cv2.findContours(part.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cont = np.concatenate([c.reshape(-1, 2) for c in contours])
        flat = capture.points.reshape(-1, 3)
        rim = flat[(cont[:, 1] + v0) * w + cont[:, 0] + u0].astype(np.float64) - origin
        centre, axis, (sx, sy) = min_area_rect(np.stack([rim @ e1, rim @ e2], axis=1))
        gx, gy = edge_inset_m(axis[0] * e1 + axis[1] * e2, sx, sy, pitch, p.edge_expand_px)
        sx, sy = sx + 2.0 * gx, sy + 2.0 * gy
        if sy < p.min_side_m:
            return PoseFailure(f"degenerate rectangle: {sx:.3f} x {sy:.3f} m (min_side_m {p.min_side_m})",
                               region_ids=ids)
        kept_area = float(kept * plane_pixel_area_m2(origin[None, :], normal, cam.fx, cam.fy)[0])
        fill = min(1.0, kept_area / (sx * sy))
        score = float(np.clip(int(part.sum()) / idx.size, 0.0, 1.0) * fill)
        pose = pose_from_rect(normal, origin, e1, e2, centre, axis)
        return Item(kind="box", pose=pose, size=(sx, sy), score=score, region_ids=ids)

    def _pack(self, regions: Regions, group: Group, ids: tuple[int, ...], spacing: float, normal: np.ndarray,
              origin: np.ndarray, e1: np.ndarray, e2: np.ndarray, ratio: float) -> Item | PoseFailure:
        p = self.params
        centres = group.info.get("centres_m")
        if centres is None or np.shape(centres) != (len(ids), 3):
            centres = regions.centroid[[regions.index_of[r] for r in ids]]
        rel = np.asarray(centres, dtype=np.float64) - origin
        xy = np.stack([rel @ e1, rel @ e2], axis=1)
        aligned = lattice_rect(xy, spacing, p.lattice_min_agreement) if p.pack_lattice_axes else None
        centre, axis, (sx, sy) = aligned if aligned is not None else min_area_rect(xy)
        sx, sy = sx + spacing, sy + spacing
        if sy < p.min_side_m:
            return PoseFailure(f"degenerate rectangle: {sx:.3f} x {sy:.3f} m (min_side_m {p.min_side_m})",
                               region_ids=ids)
        products = len(np.unique(np.asarray(centres), axis=0))  # pieces of one top share its centre
        too_long = 0.0 < p.max_pack_side_m < sx
        if too_long or 0 < p.max_pack_products < products:
            limit = (f"max_pack_side_m {p.max_pack_side_m:g}" if too_long
                     else f"max_pack_products {p.max_pack_products}")
            return PoseFailure(f"merged packs? a {sx:.3f} x {sy:.3f} m pack of {products} products is larger than "
                               f"one pack ({limit}): packs pressed together with no visible gap, not offered",
                               region_ids=ids)
        fill = min(1.0, products * spacing * spacing / (sx * sy))
        pose = pose_from_rect(normal, origin, e1, e2, centre, axis)
        return Item(kind="shrink_wrap", pose=pose, size=(sx, sy), score=float(ratio * fill), region_ids=ids)


@hookimpl
def depal_register_stages(registry: StageRegistry) -> None:
    registry.add(PlaneRansac)
