"""Per-capture geometry shared by all stages: validity, NaN-safe smoothing, normals, and the
metric area of each pixel. Everything is vectorised over the organised HxWx3 point map (metres,
camera frame: x right, y down, z forward)."""

from __future__ import annotations

import cv2
import numpy as np


def valid_mask(points: np.ndarray) -> np.ndarray:
    """Pixels with a finite measurement in front of the camera.

    Parameters
    ----------
    points : (H, W, 3) float32, metres, NaN where nothing was measured.

    Returns
    -------
    (H, W) bool.
    """
    return np.isfinite(points).all(axis=2) & (points[..., 2] > 0)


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
    filled = np.where(valid[..., None] if values.ndim == 3 else valid, values, 0).astype(np.float32)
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
    filled = np.nan_to_num(smooth, nan=0.0)
    du = cv2.Sobel(filled, cv2.CV_32F, 1, 0, ksize=3)
    dv = cv2.Sobel(filled, cv2.CV_32F, 0, 1, ksize=3)
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=2, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    # orient towards the camera: n . p < 0
    flip = np.einsum("hwc,hwc->hw", n, np.nan_to_num(points)) > 0
    n[flip] *= -1
    n[~valid | ~np.isfinite(smooth).all(axis=2) | (norm[..., 0] == 0)] = np.nan
    return n.astype(np.float32)


def pixel_area_m2(points: np.ndarray, normals: np.ndarray, fx: float, fy: float,
                  min_cos: float = 0.25) -> np.ndarray:
    """Metric area of the surface seen by each pixel.

    A pixel at depth z covers ``z^2 / (fx fy)`` square metres of a fronto-parallel plane; a
    surface tilted by angle theta to the viewing ray covers ``1 / cos(theta)`` times more
    (clipped at ``1 / min_cos`` so grazing noise does not explode).

    Returns
    -------
    (H, W) float32 square metres; 0 at invalid pixels.
    """
    z = points[..., 2]
    rng = np.linalg.norm(points, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(np.einsum("hwc,hwc->hw", normals, points)) / rng
    cos = np.where(np.isfinite(cos), np.clip(cos, min_cos, 1.0), 1.0)
    area = (z * z) / (fx * fy) / cos
    return np.where(np.isfinite(area), area, 0.0).astype(np.float32)
