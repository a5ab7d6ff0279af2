"""Seeded RANSAC plane fitting shared by the pose estimators and the engine's work area.

Open3D's tensor ``segment_plane`` with ``probability=1`` (every iteration runs, so a fixed seed
gives a reproducible plane), then least-squares refits on the inliers. Metres, camera frame.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)


def fit_plane(points: np.ndarray, threshold_m: float, iterations: int, ransac_points: int,
              refit_points: int, seed: int, refits: int = 2) -> tuple[np.ndarray, float, np.ndarray, np.ndarray] | None:
    """Seeded RANSAC plane (Open3D tensor API) plus least-squares refits on its inliers.

    RANSAC runs on an evenly strided subsample of at most ``ransac_points`` (one numpy ->
    Open3D conversion) with ``probability=1`` (all iterations): Open3D's early stop is not
    reproducible under a fixed seed, a full run is. The refits use a strided subsample of at
    most ``refit_points``; the full set is only classified once against the result.

    Parameters
    ----------
    points : (N, 3) float32, metres, all finite.
    threshold_m : inlier distance, metres.
    iterations : RANSAC iterations.
    ransac_points, refit_points : subsample size bounds.
    seed : seeds Open3D's generator right before the call.
    refits : least-squares refit rounds (inliers recomputed each round).

    Returns
    -------
    ``(normal (3,), offset, inliers (N,) bool, centre (3,))`` with ``normal . x + offset = 0``,
    the normal towards the camera (``normal . centre < 0``) and ``centre`` the mean of the
    refit inliers; or None when no plane is found.
    """
    n = len(points)
    sub = np.ascontiguousarray(points[::max(1, -(-n // ransac_points))], dtype=np.float32)
    o3d.utility.random.seed(int(seed))
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor.from_numpy(sub))
    model, _ = cloud.segment_plane(distance_threshold=float(threshold_m), ransac_n=3,
                                   num_iterations=int(iterations), probability=1.0)
    m = model.numpy().astype(np.float64)
    norm = np.linalg.norm(m[:3]) if m.shape == (4,) else 0.0
    if not np.isfinite(m).all() or norm < 1e-12:
        return None
    normal, offset = m[:3] / norm, m[3] / norm
    ref = points[::max(1, -(-n // refit_points))].astype(np.float64)
    for _ in range(max(1, refits)):
        near = ref[np.abs(ref @ normal + offset) <= threshold_m]
        if len(near) < 3:
            return None
        mu = near.mean(axis=0)
        q = near - mu
        _, v = np.linalg.eigh(q.T @ q)
        normal = v[:, 0]
        offset = float(-normal @ mu)
    if normal @ mu > 0:
        normal, offset = -normal, -offset
    mask = np.abs(points @ normal.astype(np.float32) + np.float32(offset)) <= threshold_m
    return normal, offset, mask, mu
