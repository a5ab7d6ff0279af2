"""Pose estimator ``cylinder_ransac``: a cylinder fitted to a group's points and normals, for
kegs, drums and big rolls lying on their side (paper 3.2.3 allows a cylinder RANSAC in place of
the plane fitter).

Units and frames: metres, the camera frame (OpenCV: x right, y down, z forward = down for a
camera above the pallet); angles in degrees in params, radians inside.

Method:

1. Points of the group (``regions.pixels_of``) and the capture's shared organised-cloud normals
   (``capture.normals``, oriented towards the camera); pixels without a point or normal are left
   out.
2. RANSAC with a seeded numpy Generator: a minimal sample is two points with normals; the axis
   direction is ``n1 x n2``, the axis point the midpoint of the closest approach of the two
   normal lines, the radius the mean distance of the two points from that axis. All hypotheses
   are scored at once on a random subset of the points (matrix products, no per-point loop);
   a point supports a hypothesis when its distance to the surface is below
   ``distance_threshold_m`` and its normal is within ``normal_threshold_deg`` of the radial
   direction. The cost is MSAC (truncated squared distance).
3. Levenberg-Marquardt refinement in numpy of axis point, direction and radius on the inliers
   (two rounds, the inliers re-selected in between), then the extent along the axis from robust
   percentiles (corrected for the trimmed tails) of the points on the surface (distance test
   only: the capture's smoothed normals near an end mix in the cap or floor).

Pose (FORMATS.md): the top face is the rectangle bounding the cylinder seen from above. +x is
along the axis, +z is the direction perpendicular to the axis that points most towards the
camera, i.e. the component perpendicular to the axis of the optical axis reversed (camera -z;
for a camera looking straight down this is "up", so the origin lands on the cylinder's highest
line, as in the ground truth of a horizontal top face; the ray to the camera centre would tilt
it by atan(x/z) for off-centre items). Origin: the axis midpoint moved by the radius along +z.
Size: [length, diameter, diameter] (the third value is the height of a lying cylinder); when
the cylinder is shorter than its diameter, x and y are swapped (rotation by 90 deg about +z) so
x >= y.

Standing cylinders (axis within ``max_axis_tilt_deg`` of the image plane is "lying"; steeper is
standing) are not handled: from above only their flat top disc is visible, which is the plane
fitter's job, so the estimator returns a :class:`~framework.types.PoseFailure` advising
``plane_ransac`` (a region of only the flat disc fails earlier, as flat: parallel normals or a
radius above ``max_radius_m``; one that shows some of the side fails on the axis tilt).

Score in [0, 1]: inlier ratio x (1 - inlier RMS distance / ``distance_threshold_m``). Every
expected failure (too few points, flat, radius out of range, too few inliers, standing axis,
diverged refinement) is a returned ``PoseFailure`` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field, model_validator

from framework.hookspecs import hookimpl
from framework.registry import StageRegistry
from framework.stages import POSE, Stage, StageParams
from framework.types import Capture, Group, Item, PoseFailure, Regions

OPTICAL_AXIS = np.array([0.0, 0.0, 1.0])
"""The camera's viewing direction in its own frame; -OPTICAL_AXIS points towards the camera."""


@dataclass(frozen=True)
class Cylinder:
    """An infinite cylinder: a point on the axis (3,) m, the unit axis direction (3,), radius m."""

    point: np.ndarray
    axis: np.ndarray
    radius: float


class CylinderRansac(Stage):
    """Cylinder RANSAC with normals plus Levenberg-Marquardt refinement: pose and size of a
    cylinder lying on its side (top face = the rectangle bounding it seen from above)."""

    kind = POSE
    name = "cylinder_ransac"

    class Params(StageParams):
        distance_threshold_m: float = Field(default=0.005, gt=0.0, le=0.1)
        """A point supports a cylinder when its distance to the surface is below this (metres)."""
        normal_threshold_deg: float = Field(default=20.0, gt=0.0, le=90.0)
        """... and its normal is within this angle of the cylinder's radial direction (degrees)."""
        min_radius_m: float = Field(default=0.03, gt=0.0)
        """Smallest plausible radius (metres); hypotheses and fits below it are rejected."""
        max_radius_m: float = Field(default=1.0, gt=0.0)
        """Largest plausible radius (metres); a flat face fits only huge radii, so it fails here."""
        iterations: int = Field(default=128, ge=1, le=10000)
        """Number of non-degenerate RANSAC hypotheses scored (two points with normals each)."""
        score_points: int = Field(default=1024, ge=16, le=100000)
        """Hypotheses are scored on a random subset of this many points (all when fewer)."""
        min_pair_angle_deg: float = Field(default=5.0, gt=0.0, lt=90.0)
        """A sample whose two normals are closer than this (degrees) gives no usable axis."""
        refine_iterations: int = Field(default=15, ge=0, le=200)
        """Levenberg-Marquardt iterations per refinement round (0: keep the RANSAC model)."""
        refine_points: int = Field(default=4096, ge=16, le=1000000)
        """At most this many inliers (a random subset) enter the refinement."""
        min_inlier_ratio: float = Field(default=0.5, gt=0.0, le=1.0)
        """Fail when fewer than this fraction of the group's points support the refined cylinder."""
        min_points: int = Field(default=50, ge=6)
        """Fail when the group has fewer valid points (with a normal) than this."""
        max_axis_tilt_deg: float = Field(default=30.0, ge=0.0, lt=90.0)
        """Largest angle between the axis and the image plane for a lying cylinder (degrees);
        a steeper axis is a standing cylinder and fails, advising plane_ransac for its top disc."""
        extent_trim: float = Field(default=0.01, ge=0.0, lt=0.25)
        """Fraction of the surface points ignored at each end of the axis when measuring the length; the
        length is rescaled by 1 / (1 - 2 * extent_trim), exact for points uniform along the axis."""

        @model_validator(mode="after")
        def _radius_range(self) -> CylinderRansac.Params:
            if self.min_radius_m >= self.max_radius_m:
                raise ValueError(f"min_radius_m ({self.min_radius_m}) must be below max_radius_m "
                                 f"({self.max_radius_m})")
            return self

    params: Params

    def estimate(self, capture: Capture, regions: Regions, group: Group) -> Item | PoseFailure:
        """Fit a lying cylinder to the group; an :class:`Item` or a :class:`PoseFailure`."""
        ids = tuple(int(r) for r in group.region_ids)
        idx = regions.pixels_of(ids)
        pts = capture.points.reshape(-1, 3)[idx].astype(np.float64)
        nrm = capture.normals.reshape(-1, 3)[idx].astype(np.float64)
        ok = np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1)
        fit = fit_cylinder(pts[ok], nrm[ok], self.params, np.random.default_rng(self.seed))
        if isinstance(fit, str):
            return PoseFailure(fit, region_ids=ids)
        pose, size, score = fit
        return Item(kind="box", pose=pose, size=size, score=score, region_ids=ids)


def fit_cylinder(points: np.ndarray, normals: np.ndarray, params: CylinderRansac.Params,
                 rng: np.random.Generator) -> tuple[np.ndarray, tuple[float, float, float], float] | str:
    """Fit a lying cylinder and turn it into a top-face pose; a failure reason string otherwise.

    Parameters
    ----------
    points : (N, 3) float64 camera-frame metres, all finite.
    normals : (N, 3) float64 unit normals towards the camera, all finite.
    params : the estimator's params.
    rng : seeded generator; the only source of randomness.

    Returns
    -------
    (pose (4, 4) camera_from_item, size (x, y, height) metres, score in [0, 1]) or a reason.
    """
    p = params
    n = len(points)
    if n < p.min_points:
        return f"too few points: {n} with a normal < min_points {p.min_points}"
    origin = points.mean(axis=0)
    local = points - origin
    cos_thr = float(np.cos(np.radians(p.normal_threshold_deg)))
    hyp = cylinder_hypotheses(local, normals, p.iterations, float(np.sin(np.radians(p.min_pair_angle_deg))),
                              p.min_radius_m, p.max_radius_m, rng)
    if hyp is None:
        return ("no usable cylinder hypothesis: normal pairs are nearly parallel or give a radius outside "
                f"[{p.min_radius_m}, {p.max_radius_m}] m (a flat surface? fit it with plane_ransac)")
    sub = rng.choice(n, size=p.score_points, replace=False) if n > p.score_points else np.arange(n)
    cost = msac_costs(local[sub], normals[sub], *hyp, p.distance_threshold_m, cos_thr)
    best = int(np.argmin(cost))
    cyl = Cylinder(hyp[0][best], hyp[1][best], float(hyp[2][best]))
    inl = np.zeros(n, dtype=bool)
    for _ in range(2):
        inl = inliers(local, normals, cyl, p.distance_threshold_m, cos_thr)
        if inl.sum() < 6:
            return f"only {int(inl.sum())} of {n} points support the best cylinder"
        use = np.flatnonzero(inl)
        if use.size > p.refine_points:
            use = rng.choice(use, size=p.refine_points, replace=False)
        cyl = refine_cylinder(local[use], cyl, p.refine_iterations)
        if not (np.isfinite(cyl.point).all() and np.isfinite(cyl.axis).all() and np.isfinite(cyl.radius)):
            return "cylinder refinement diverged"
    inl = inliers(local, normals, cyl, p.distance_threshold_m, cos_thr)
    ratio = float(inl.mean())
    if cyl.radius > p.max_radius_m:
        return (f"fitted radius {cyl.radius:.3f} m above max_radius_m={p.max_radius_m} "
                "(a nearly flat surface: fit it with plane_ransac)")
    if cyl.radius < p.min_radius_m:
        return f"fitted radius {cyl.radius:.4f} m below min_radius_m={p.min_radius_m}"
    if ratio < p.min_inlier_ratio:
        return f"only {ratio:.0%} of {n} points support the cylinder, below min_inlier_ratio={p.min_inlier_ratio}"
    tilt = float(np.degrees(np.arcsin(min(1.0, abs(float(cyl.axis @ OPTICAL_AXIS))))))
    if tilt > p.max_axis_tilt_deg:
        return (f"cylinder axis {tilt:.1f} deg out of the image plane (> max_axis_tilt_deg="
                f"{p.max_axis_tilt_deg}): a standing cylinder; fit its top disc with plane_ransac")
    # the extent uses distance alone: the smoothed normals of the last few pixels before an end
    # mix in the end cap or the floor and would fail the normal test, shortening the cylinder
    on_surface = np.abs(surface_distance(local, cyl)) < p.distance_threshold_m
    lo, hi = axis_extent(local[on_surface], cyl, p.extent_trim)
    rms = float(np.sqrt(np.mean(surface_distance(local[inl], cyl) ** 2)))
    mid = cyl.point + cyl.axis * (lo + hi) / 2.0 + origin
    pose, size = top_face_pose(mid, cyl.axis, cyl.radius, hi - lo)
    score = float(np.clip(ratio * (1.0 - rms / p.distance_threshold_m), 0.0, 1.0))
    return pose, size, score


def cylinder_hypotheses(points: np.ndarray, normals: np.ndarray, count: int, min_sin: float,
                        min_radius: float, max_radius: float, rng: np.random.Generator,
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Up to ``count`` cylinders, each from a random pair of points with normals.

    The axis is ``n1 x n2``; the axis point the midpoint of the closest approach of the lines
    ``p1 + t n1`` and ``p2 + u n2``; the radius the mean distance of ``p1``, ``p2`` from the axis.
    Pairs with ``|n1 x n2| < min_sin`` or a radius outside ``[min_radius, max_radius]`` are
    dropped. Four times ``count`` pairs are drawn; the first ``count`` usable ones are kept.

    Parameters
    ----------
    points, normals : (N, 3) float64, metres / unit vectors.

    Returns
    -------
    (C (K, 3) axis points, A (K, 3) unit axes, R (K,) radii in metres), K <= count; None if K = 0.
    """
    n = len(points)
    i = rng.integers(0, n, size=4 * count)
    j = rng.integers(0, n, size=4 * count)
    p1, p2, n1, n2 = points[i], points[j], normals[i], normals[j]
    axis = np.cross(n1, n2)
    s = np.linalg.norm(axis, axis=1)
    keep = s >= min_sin
    p1, p2, n1, n2, axis, s = p1[keep], p2[keep], n1[keep], n2[keep], axis[keep], s[keep]
    axis /= s[:, None]
    w0 = p1 - p2
    b = np.einsum("ij,ij->i", n1, n2)
    d = np.einsum("ij,ij->i", n1, w0)
    e = np.einsum("ij,ij->i", n2, w0)
    denom = s * s  # 1 - b^2 for unit normals
    t = (b * e - d) / denom
    u = (e - b * d) / denom
    centre = 0.5 * (p1 + t[:, None] * n1 + p2 + u[:, None] * n2)
    radius = 0.5 * (_axis_distance(p1, centre, axis) + _axis_distance(p2, centre, axis))
    keep = np.isfinite(radius) & (radius >= min_radius) & (radius <= max_radius)
    if not keep.any():
        return None
    return centre[keep][:count], axis[keep][:count], radius[keep][:count]


def _axis_distance(p: np.ndarray, c: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Row-wise distance of points (K, 3) from axes through c (K, 3) along unit a (K, 3), m."""
    dv = p - c
    along = np.einsum("ij,ij->i", dv, a)
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", dv, dv) - along * along, 0.0))


def msac_costs(points: np.ndarray, normals: np.ndarray, centres: np.ndarray, axes: np.ndarray,
               radii: np.ndarray, threshold: float, cos_thr: float) -> np.ndarray:
    """MSAC cost of every hypothesis on every point, with matrix products (float32, in place).

    A point's cost is its squared surface distance when it is an inlier (distance below
    ``threshold`` and normal within ``arccos(cos_thr)`` of the outward radial direction), else
    ``threshold**2``.

    Parameters
    ----------
    points, normals : (M, 3) float64, points centred near the origin (float32 keeps ~0.1 um).
    centres, axes : (K, 3) float64 axis points (m) and unit axes; radii : (K,) m.

    Returns
    -------
    (K,) float64 summed cost in m^2 (lower is better).
    """
    f32 = np.float32
    p, nv = points.astype(f32), normals.astype(f32)
    c, a = centres.astype(f32), axes.astype(f32)
    # contiguous (3, K) right operands: a transposed view makes float32 matmul take a slow path
    a_t, c_t = np.ascontiguousarray(a.T), np.ascontiguousarray(c.T)
    along = p @ a_t                                                   # (M, K) axial coordinate
    along -= np.einsum("ij,ij->i", c, a)[None, :]
    rho = p @ (-2.0 * c_t)                                            # |p - c|^2 - along^2
    rho += np.einsum("ij,ij->i", p, p)[:, None]
    rho += np.einsum("ij,ij->i", c, c)[None, :]
    rho -= along * along
    np.maximum(rho, f32(1e-12), out=rho)
    np.sqrt(rho, out=rho)
    radial_n = nv @ a_t                                               # radial . n =
    radial_n *= along                                                 # (p - c) . n - along (a . n)
    np.subtract(nv @ c_t, radial_n, out=radial_n)
    np.subtract(np.einsum("ij,ij->i", p, nv)[:, None], radial_n, out=radial_n)
    ok = radial_n > f32(cos_thr) * rho                                # outward: faces the camera
    rho -= radii.astype(f32)[None, :]
    np.abs(rho, out=rho)                                              # surface distance
    ok &= rho < f32(threshold)
    rho *= rho
    rho -= f32(threshold * threshold)                                 # d^2 - t^2 < 0 for inliers
    rho *= ok
    return rho.sum(axis=0, dtype=np.float64) + threshold * threshold * len(p)


def _axial(points: np.ndarray, cyl_point: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offsets (N, 3), axial coordinates (N,) m and distances from the axis (N,) m."""
    dv = points - cyl_point
    t = dv @ axis
    rho = np.sqrt(np.maximum(np.einsum("ij,ij->i", dv, dv) - t * t, 0.0))
    return dv, t, rho


def surface_distance(points: np.ndarray, cyl: Cylinder) -> np.ndarray:
    """(N,) signed distance (m) of points (N, 3) from the cylinder surface (+ outside)."""
    return _axial(points, cyl.point, cyl.axis)[2] - cyl.radius


def inliers(points: np.ndarray, normals: np.ndarray, cyl: Cylinder, threshold: float,
            cos_thr: float) -> np.ndarray:
    """(N,) bool: within ``threshold`` m of the surface and the normal within ``arccos(cos_thr)``
    of the outward radial direction (a camera-facing normal on the visible side of a convex
    cylinder points outwards; the line diametrically opposite, e.g. the floor under the axis,
    has the opposite sign and is rejected).

    Parameters
    ----------
    points, normals : (N, 3) float64.
    """
    dv, t, rho = _axial(points, cyl.point, cyl.axis)
    radial_n = np.einsum("ij,ij->i", dv, normals) - t * (normals @ cyl.axis)
    return (np.abs(rho - cyl.radius) < threshold) & (radial_n > cos_thr * rho)


def _perpendicular_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) completing unit ``a`` (3,) to an orthonormal basis."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def refine_cylinder(points: np.ndarray, cyl: Cylinder, iterations: int, tol: float = 1e-6) -> Cylinder:
    """Levenberg-Marquardt least squares of ``surface_distance`` over axis point, direction, radius.

    Five parameters per step in the local frame (a, u, v) of the current axis: the direction
    tilts by (alpha, beta) towards (u, v), the axis point moves by (gamma, delta) along (u, v),
    the radius by epsilon. Analytic Jacobian of ``rho - r``: ``-t (e.u)``, ``-t (e.v)``,
    ``-(e.u)``, ``-(e.v)``, ``-1`` with ``t`` the axial coordinate and ``e`` the unit radial
    (``e.u = (p - c).u / rho`` since ``a.u = 0``).

    Parameters
    ----------
    points : (N, 3) float64 inlier points, metres.
    cyl : starting cylinder.
    iterations : maximum LM steps.
    tol : stop when a step moves the axis point, radius (m) and direction (rad) less than this.

    Returns
    -------
    The refined cylinder; its axis point is the one nearest the points' centroid.
    """
    c, a, r = cyl.point.copy(), cyl.axis.copy(), float(cyl.radius)
    centroid = points.mean(axis=0)
    c = c + ((centroid - c) @ a) * a

    def cost_of(c: np.ndarray, a: np.ndarray, r: float) -> float:
        dv = points - c
        t = dv @ a
        f = np.sqrt(np.maximum(np.einsum("ij,ij->i", dv, dv) - t * t, 0.0)) - r
        return float(f @ f)

    cost = cost_of(c, a, r)
    lam = 1e-3
    for _ in range(iterations):
        u, v = _perpendicular_basis(a)
        dv = points - c
        q = dv @ np.stack([a, u, v], axis=1)                          # (N, 3): t, (p-c).u, (p-c).v
        rho = np.maximum(np.hypot(q[:, 1], q[:, 2]), 1e-12)
        f = rho - r
        eu, ev = q[:, 1] / rho, q[:, 2] / rho
        t = q[:, 0]
        jac = np.stack([-t * eu, -t * ev, -eu, -ev, -np.ones_like(f)], axis=1)
        jtj = jac.T @ jac
        g = jac.T @ f
        step = None
        for _ in range(10):
            try:
                trial = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            a_new = a + trial[0] * u + trial[1] * v
            a_new /= np.linalg.norm(a_new)
            c_new = c + trial[2] * u + trial[3] * v
            r_new = r + float(trial[4])
            cost_new = cost_of(c_new, a_new, r_new)
            if cost_new <= cost:
                c, a, r, cost, step = c_new, a_new, r_new, cost_new, trial
                lam = max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
        if step is None or float(np.abs(step).max()) < tol:
            break
    c = c + ((centroid - c) @ a) * a
    return Cylinder(c, a, r)


def axis_extent(points: np.ndarray, cyl: Cylinder, trim: float) -> tuple[float, float]:
    """Robust extent (lo, hi) in metres of points (N, 3) along the axis, from ``cyl.point``.

    The ``trim`` and ``1 - trim`` quantiles of the axial coordinates are widened by the trimmed
    fraction, which is exact when the points are uniform along the axis (pixels of a lying
    cylinder seen from above).
    """
    t = (points - cyl.point) @ cyl.axis
    if trim <= 0.0:
        return float(t.min()), float(t.max())
    q_lo, q_hi = np.quantile(t, [trim, 1.0 - trim])
    pad = (q_hi - q_lo) * trim / (1.0 - 2.0 * trim)
    return float(q_lo - pad), float(q_hi + pad)


def top_face_pose(axis_mid: np.ndarray, axis: np.ndarray, radius: float,
                  length: float) -> tuple[np.ndarray, tuple[float, float, float]]:
    """camera_from_item of the rectangle bounding a lying cylinder seen from above, and its size.

    Parameters
    ----------
    axis_mid : (3,) camera-frame midpoint of the axis segment, metres.
    axis : (3,) unit axis direction (not parallel to the optical axis).
    radius, length : metres.

    Returns
    -------
    (pose (4, 4), (x, y, height) metres): +x along the axis (sign: towards camera +x, or +y on a
    tie), +z the perpendicular to the axis nearest camera -z, origin ``axis_mid + radius * z``,
    size (length, diameter, diameter); x and y swapped (90 deg about +z) if length < diameter.
    """
    x = axis / np.linalg.norm(axis)
    if x[0] < -1e-9 or (abs(x[0]) <= 1e-9 and x[1] < 0):
        x = -x
    up = -OPTICAL_AXIS
    z = up - (up @ x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    diameter = 2.0 * radius
    size = (float(length), diameter, diameter)
    if length < diameter:
        x, y = y, -x
        size = (diameter, float(length), diameter)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    pose[:3, 3] = axis_mid + radius * z
    return pose, size


@hookimpl
def depal_register_stages(registry: StageRegistry) -> None:
    registry.add(CylinderRansac)
