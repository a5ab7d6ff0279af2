"""Per-capture geometry shared by all stages: validity, NaN-safe smoothing, normals, and the
metric area of each pixel. Everything is vectorised over the organised HxWx3 point map (metres,
camera frame: x right, y down, z forward)."""

from __future__ import annotations

import cv2
import numpy as np

_ONES = np.ones((1, 3), dtype=np.float32)


def channel_sum(a: np.ndarray) -> np.ndarray:
    """(H, W) sum of the 3 channels of an (H, W, 3) float32 array (NaN and inf propagate)."""
    return cv2.transform(np.ascontiguousarray(a, dtype=np.float32), _ONES)


def valid_mask(points: np.ndarray) -> np.ndarray:
    """Pixels with a finite measurement in front of the camera.

    Parameters
    ----------
    points : (H, W, 3) float32, metres, NaN where nothing was measured.

    Returns
    -------
    (H, W) bool.
    """
    with np.errstate(invalid="ignore"):
        return np.isfinite(channel_sum(points)) & (points[..., 2] > 0)


def masked_box_filter(values: np.ndarray, valid: np.ndarray, ksize: int) -> np.ndarray:
    """Mean of ``values`` over a ``ksize`` square window using only valid pixels.

    Invalid pixels never contribute (normalised convolution), so a hole does not poison its
    neighbours. Where a window holds no valid pixel the output is NaN.

    Parameters
    ----------
    values : (H, W) or (H, W, C) float array; invalid entries may hold anything.
    valid : (H, W) bool.
    ksize : odd window size in pixels.
    """
    weight = valid.astype(np.float32)
    filled = np.where(valid[..., None] if values.ndim == 3 else valid, values, np.float32(0)).astype(
        np.float32, copy=False)
    kernel = (ksize, ksize)
    num = cv2.boxFilter(filled, -1, kernel, normalize=False, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(weight, -1, kernel, normalize=False, borderType=cv2.BORDER_CONSTANT)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den[..., None] if values.ndim == 3 else num / den
    out[den < 0.5] = np.nan
    return out


def normals_from_points(points: np.ndarray, valid: np.ndarray, ksize: int = 5) -> np.ndarray:
    """Unit surface normals of an organised cloud, oriented towards the camera.

    The point map is smoothed with :func:`masked_box_filter`, differentiated with Sobel along
    both image axes, and the two tangents crossed.

    Parameters
    ----------
    points : (H, W, 3) float32 metres.
    valid : (H, W) bool.
    ksize : smoothing window in pixels.

    Returns
    -------
    (H, W, 3) float32; NaN at invalid pixels.
    """
    smooth = masked_box_filter(points, valid, ksize)
    known = np.isfinite(smooth[..., 2])
    smooth[~known] = 0.0
    du = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    dv = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    ux, uy, uz = cv2.split(du)
    vx, vy, vz = cv2.split(dv)
    px, py, pz = cv2.split(smooth)
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    # orient towards the camera (n . p < 0) and normalise in one scale factor
    facing = nx * px + ny * py + nz * pz
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(facing > 0, np.float32(-1.0), np.float32(1.0)) / norm
    scale[~valid | ~known | (norm == 0)] = np.nan
    return cv2.merge([nx * scale, ny * scale, nz * scale])


def pixel_area_m2(points: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """Projected metric area of each pixel: ``z^2 / (fx fy)`` square metres, the area a pixel
    covers on a plane facing the camera at depth z. Tilt is corrected per region (from the
    region's mean normal) rather than per pixel, where normals are unreliable at edges.

    Returns
    -------
    (H, W) float32 square metres; 0 at invalid pixels.
    """
    z = points[..., 2]
    area = (z * z) * np.float32(1.0 / (fx * fy))
    return np.where(np.isfinite(area) & (z > 0), area, 0.0).astype(np.float32)


def tilt_factor(normal: np.ndarray, centroid: np.ndarray, min_cos: float = 0.25) -> np.ndarray:
    """``1 / cos`` of the angle between surface normals and viewing rays, clipped at
    ``1 / min_cos``: how much more area a tilted surface has than its projection.

    Parameters
    ----------
    normal, centroid : (N, 3) unit normals and camera-frame points.

    Returns
    -------
    (N,) float64 >= 1; 1 where the normal is unknown.
    """
    ray = centroid / np.linalg.norm(centroid, axis=1, keepdims=True)
    cos = np.abs(np.einsum("nc,nc->n", normal, ray))
    cos = np.where(np.isfinite(cos), np.clip(cos, min_cos, 1.0), 1.0)
    return 1.0 / cos
