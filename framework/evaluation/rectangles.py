"""Projected top-face rectangles and their IoU (FORMATS.md section 4).

Poses are 4x4 ``camera_from_item`` (metres, OpenCV camera frame); rectangles are axis-aligned
in pixels, ``[u0, v0, u1, v1]`` with continuous coordinates (pixel centres at integers), not
clipped to the image. A rectangle whose corners are not all in front of the camera is invalid
(NaN) and overlaps nothing.
"""

from __future__ import annotations

import numpy as np

from framework.types import Camera

_UNIT_CORNERS = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def top_face_corners(poses: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Camera-frame corners of many top-face rectangles.

    Parameters
    ----------
    poses : (N, 4, 4) camera_from_item.
    sizes : (N, >=2) metres; the first two values are the x and y extents.

    Returns
    -------
    (N, 4, 3) float64 metres.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    sizes = np.asarray(sizes, dtype=np.float64)
    if len(poses) == 0:
        return np.zeros((0, 4, 3))
    sizes = sizes.reshape(len(poses), -1)[:, :2]
    local = _UNIT_CORNERS[None, :, :] * sizes[:, None, :]  # (N, 4, 2)
    rot_xy = poses[:, :3, :2]  # (N, 3, 2): item x and y axes in the camera frame
    return np.einsum("nij,nkj->nki", rot_xy, local) + poses[:, None, :3, 3]


def project_rectangles(poses: np.ndarray, sizes: np.ndarray, camera: Camera) -> np.ndarray:
    """Axis-aligned 2D bounding rectangles of projected top faces.

    Parameters
    ----------
    poses : (N, 4, 4) camera_from_item.
    sizes : (N, >=2) metres.
    camera : the capture's pinhole intrinsics.

    Returns
    -------
    (N, 4) float64 ``[u0, v0, u1, v1]`` pixels; NaN rows for faces not fully in front of the camera.
    """
    corners = top_face_corners(poses, sizes)
    if corners.shape[0] == 0:
        return np.zeros((0, 4))
    z = corners[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = camera.fx * corners[..., 0] / z + camera.cx
        v = camera.fy * corners[..., 1] / z + camera.cy
    rects = np.stack([u.min(axis=1), v.min(axis=1), u.max(axis=1), v.max(axis=1)], axis=1)
    rects[~(z > 0).all(axis=1)] = np.nan
    return rects


def rect_area(rects: np.ndarray) -> np.ndarray:
    """(N,) pixel areas of (N, 4) rectangles; 0 for invalid (NaN) ones."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    area = (rects[:, 2] - rects[:, 0]) * (rects[:, 3] - rects[:, 1])
    return np.where(np.isfinite(area), np.maximum(area, 0.0), 0.0)


def intersection_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) pixel areas of the pairwise intersections of (N, 4) and (M, 4) rectangles."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    w = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    h = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(w, 0.0, None) * np.clip(h, 0.0, None)
    return np.where(np.isfinite(inter), inter, 0.0)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) intersection over union of every pair of (N, 4) and (M, 4) rectangles; 0 where
    the union is empty or a rectangle is invalid."""
    inter = intersection_matrix(a, b)
    union = rect_area(a)[:, None] + rect_area(b)[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = inter / union
    return np.where(union > 0, iou, 0.0)


def coverage_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) fraction of each ``a`` rectangle's area that lies inside each ``b`` rectangle."""
    inter = intersection_matrix(a, b)
    area = rect_area(a)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = inter / area
    return np.where(area > 0, frac, 0.0)
