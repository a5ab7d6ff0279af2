"""Whether a small region's slope is measured or only noise.

A product top is level; a sloped fragment (a bottle's shoulder, a fold of film) is not, and the
classifier tells them apart by the region's tilt. On a noisy sensor (a consumer stereo camera
at 1.5-2 m: 1-2 cm of depth noise, correlated over a few pixels) the depth of a 6 cm lid
scatters so much that its points, and the per-pixel normals of the box-filtered point map,
tilt it by tens of degrees. Its tilt is then no evidence of a slope.

The measures here are robust spreads of a region's own points, every region at once (numpy
over the concatenated pixels): of their heights along the scene's up direction, and of their
distances from their own least-squares (PCA) plane. The second, over the capture's large
faces, is the sensor's noise; a small region whose heights spread no more than a few times
that noise has no measurable slope, whatever its tilt.

Frames: camera; metres.
"""

from __future__ import annotations

import numpy as np

from framework.robust import MAD_TO_SIGMA, segment_medians


def pca_planes(pts: np.ndarray, seg: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and unit normal (towards the camera) of the least-squares plane of each segment.

    Parameters
    ----------
    pts : (M, 3) float64 points, metres.
    seg : (M,) int segment of each point, in ``0..k-1``.
    k : number of segments.

    Returns
    -------
    centroid, normal : (k, 3) float64; NaN rows for segments of fewer than 3 points.
    """
    n = np.bincount(seg, minlength=k).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cen = np.stack([np.bincount(seg, weights=pts[:, j], minlength=k) for j in range(3)], 1) / n[:, None]
    d = pts - cen[seg]
    cov = np.empty((k, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(seg, weights=d[:, a] * d[:, b], minlength=k)
    ok = n >= 3
    normal = np.full((k, 3), np.nan)
    if ok.any():
        nrm = np.linalg.eigh(cov[ok])[1][:, :, 0]  # the eigenvector of the smallest eigenvalue
        nrm[np.einsum("ij,ij->i", nrm, cen[ok]) > 0] *= -1.0  # towards the camera (n . p < 0)
        normal[ok] = nrm
    cen[~ok] = np.nan
    return cen, normal


def _gathered(points: np.ndarray, idx: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) float64 points of the regions and the (M,) region of each."""
    seg = np.repeat(np.arange(counts.size), counts)
    return np.take(points, idx, axis=0).astype(np.float64), seg


def _spread(values: np.ndarray, seg: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """1.4826 x the median absolute deviation of ``values`` per segment; NaN below 3 values."""
    spread = MAD_TO_SIGMA * segment_medians(np.abs(values - segment_medians(values, seg, counts)[seg]), seg, counts)
    spread[counts < 3] = np.nan
    return spread


def height_spreads(points: np.ndarray, idx: np.ndarray, counts: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Per region, the robust spread of its points' heights along ``up`` (arguments as
    :func:`plane_spreads`): (K,) float64 metres, NaN for regions of fewer than 3 pixels."""
    counts = counts.astype(np.int64)
    if counts.size == 0 or idx.size == 0:
        return np.full(counts.size, np.nan)
    pts, seg = _gathered(points, idx, counts)
    return _spread(pts @ np.asarray(up, dtype=np.float64), seg, counts)


def plane_scatters(points: np.ndarray, idx: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per region, the robust spread of its points' distances from its own least-squares plane
    (arguments as :func:`plane_spreads`): (K,) float64 metres, NaN for regions of fewer than 3
    pixels. On a planar face, the sensor's noise."""
    counts = counts.astype(np.int64)
    k = int(counts.size)
    if k == 0 or idx.size == 0:
        return np.full(k, np.nan)
    pts, seg = _gathered(points, idx, counts)
    cen, normal = pca_planes(pts, seg, k)
    return _spread(np.einsum("ij,ij->i", pts - cen[seg], normal[seg]), seg, counts)


def plane_spreads(points: np.ndarray, idx: np.ndarray, counts: np.ndarray, up: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per region, the robust spread (1.4826 x the median absolute deviation) of its points'
    heights along ``up`` (:func:`height_spreads`), and of their distances from the region's own
    least-squares plane (:func:`plane_scatters`).

    On a level surface the two are alike whatever the noise; on a surface sloping by more than
    its noise the heights spread further. The second is the sensor's noise on a planar face.

    Parameters
    ----------
    points : (P, 3) float32 flat point cloud, metres (finite at the indexed pixels).
    idx : (M,) flat pixel indices of the regions, grouped by region.
    counts : (K,) number of pixels of each region in ``idx``.
    up : (3,) unit up direction of the scene.

    Returns
    -------
    height_spread, plane_spread : (K,) float64 metres; NaN for regions of fewer than 3 pixels.
    """
    return height_spreads(points, idx, counts, up), plane_scatters(points, idx, counts)
