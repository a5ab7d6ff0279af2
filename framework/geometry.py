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


def filled_planes(points: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The x, y and z planes of a point map with 0 at invalid pixels (the input of normalised
    box filters).

    Parameters
    ----------
    points : (H, W, 3) float32 metres.
    valid : (H, W) bool.

    Returns
    -------
    three (H, W) float32 arrays, metres.
    """
    pts = np.ascontiguousarray(points, dtype=np.float32)
    # a destination allocated by copyTo starts zeroed: the unmasked (invalid) pixels stay 0
    x, y, z = cv2.split(cv2.copyTo(pts, np.ascontiguousarray(valid).view(np.uint8)))
    return x, y, z


def valid_count(valid: np.ndarray, ksize: int) -> np.ndarray:
    """Number of valid pixels in the ``ksize`` square window around each pixel.

    Parameters
    ----------
    valid : (H, W) bool.
    ksize : odd window size in pixels.

    Returns
    -------
    (H, W) float32 (whole numbers; the border counts as invalid).
    """
    return cv2.boxFilter(np.ascontiguousarray(valid).view(np.uint8), cv2.CV_32F, (ksize, ksize),
                         normalize=False, borderType=cv2.BORDER_CONSTANT)


def box_sum(plane: np.ndarray, ksize: int) -> np.ndarray:
    """(H, W) float32 sum of ``plane`` over the ``ksize`` square window (zero border)."""
    return cv2.boxFilter(plane, -1, (ksize, ksize), normalize=False, borderType=cv2.BORDER_CONSTANT)


def normals_from_points(points: np.ndarray, valid: np.ndarray, ksize: int = 5,
                        planes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(H, W, 3) float32 unit surface normals of an organised cloud, oriented towards the camera
    (NaN at invalid pixels): :func:`normal_planes_from_points` merged into one array."""
    return cv2.merge(list(normal_planes_from_points(points, valid, ksize, planes)))


def normal_planes_from_points(points: np.ndarray, valid: np.ndarray, ksize: int = 5,
                              planes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit surface normals of an organised cloud, oriented towards the camera, one plane per
    component.

    The point map is smoothed as :func:`masked_box_filter` does (0 where a window holds no
    valid pixel), differentiated with Sobel along both image axes, and the two tangents crossed.
    Each coordinate is filtered as its own plane, so no channel is split or merged twice.

    Parameters
    ----------
    points : (H, W, 3) float32 metres.
    valid : (H, W) bool.
    ksize : smoothing window in pixels.
    planes : :func:`filled_planes` of ``points`` and ``valid`` if already computed.

    Returns
    -------
    nx, ny, nz : (H, W) float32; NaN at invalid pixels.
    """
    if planes is None:
        planes = filled_planes(points, valid)
    den = np.maximum(valid_count(valid, ksize), np.float32(0.5))  # no valid pixel: num = 0 -> 0
    px, py, pz = (np.divide(s, den, out=s) for s in (box_sum(c, ksize) for c in planes))
    ux, uy, uz = (cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3) for c in (px, py, pz))
    vx, vy, vz = (cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3) for c in (px, py, pz))
    # cross product u x v, in place where a tangent component is no longer needed
    nx = uy * vz
    nx -= np.multiply(uz, vy, out=den)
    ny = uz * vx
    ny -= np.multiply(ux, vz, out=den)
    nz = np.multiply(ux, vy, out=uz)
    nz -= np.multiply(uy, vx, out=vz)
    norm = np.multiply(nx, nx, out=ux)
    norm += np.multiply(ny, ny, out=den)
    norm += np.multiply(nz, nz, out=den)
    np.sqrt(norm, out=norm)
    # orient towards the camera (n . p < 0) and normalise in one scale factor
    facing = np.multiply(nx, px, out=uy)
    facing += np.multiply(ny, py, out=den)
    facing += np.multiply(nz, pz, out=den)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.divide(np.float32(1.0), norm, out=vx)
    np.negative(scale, out=scale, where=facing > 0)
    scale[~valid | (norm == 0)] = np.nan
    nx *= scale
    ny *= scale
    nz *= scale
    return nx, ny, nz


def pixel_area_m2(points: np.ndarray, fx: float, fy: float, z_filled: np.ndarray | None = None) -> np.ndarray:
    """Projected metric area of each pixel: ``z^2 / (fx fy)`` square metres, the area a pixel
    covers on a plane facing the camera at depth z. Tilt is corrected per region (from the
    region's mean normal) rather than per pixel, where normals are unreliable at edges.

    ``z_filled``: the z plane of :func:`filled_planes` (0 at invalid pixels, where a valid z is
    finite and positive), if already computed: the same values in two array passes instead of
    five.

    Returns
    -------
    (H, W) float32 square metres; 0 at invalid pixels.
    """
    scale = np.float32(1.0 / (fx * fy))
    if z_filled is not None:
        area = z_filled * z_filled
        area *= scale
        return area
    z = points[..., 2]
    area = z * z
    area *= scale
    return np.where(np.isfinite(area) & (z > 0), area, np.float32(0.0))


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


def scene_up(normals: np.ndarray, areas_m2: np.ndarray, max_tilt_deg: float,
             outside: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """(3,) unit "up" (towards the camera, normal to the floor): the area-weighted mean normal
    of the surfaces within ``max_tilt_deg`` of the view axis, or -z when there are none.

    Parameters
    ----------
    normals : (N, 3) unit surface normals towards the camera (NaN allowed: not counted).
    areas_m2 : (N,) surface areas, square metres (the weights).
    max_tilt_deg : a surface more tilted than this against -z does not vote.
    outside : (normal, area) of a surface outside the regions that votes too: the floor of the
        whole view beyond a work-area crop (``Capture.outside_ground``).
    """
    if outside is not None:
        normals = np.concatenate([np.asarray(normals, dtype=np.float64).reshape(-1, 3),
                                  np.asarray(outside[0], dtype=np.float64).reshape(1, 3)])
        areas_m2 = np.concatenate([np.asarray(areas_m2, dtype=np.float64).reshape(-1), [float(outside[1])]])
    if not len(normals):
        return np.array([0.0, 0.0, -1.0])
    nrm = np.nan_to_num(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
    area = np.nan_to_num(np.asarray(areas_m2, dtype=np.float64).reshape(-1))
    flat = nrm[:, 2] <= -np.cos(np.radians(max_tilt_deg))
    up = (nrm[flat] * area[flat, None]).sum(axis=0)
    length = float(np.linalg.norm(up))
    if not flat.any() or length == 0.0:
        return np.array([0.0, 0.0, -1.0])
    return up / length


def convex_overlap_area(subject: np.ndarray, clip: np.ndarray) -> float:
    """Area of the intersection of two convex polygons (float64 Sutherland-Hodgman clipping of
    ``subject`` by each edge of ``clip``), in the square of their coordinates' unit.

    Used instead of ``cv2.intersectConvexConvex``, which returns one of its inputs for some
    disjoint or edge-sharing polygons (opencv/opencv#10044, #22812): two adjacent packs whose
    rectangles touch along a nearly common side then each "lie inside" the other.

    Parameters
    ----------
    subject, clip : (N, 2), (M, 2) vertices in order (either orientation); degenerate -> 0.
    """
    poly = np.asarray(subject, dtype=np.float64).reshape(-1, 2)
    edge_from = np.asarray(clip, dtype=np.float64).reshape(-1, 2)
    if len(poly) < 3 or len(edge_from) < 3:
        return 0.0
    if (poly.min(axis=0) >= edge_from.max(axis=0)).any() or (edge_from.min(axis=0) >= poly.max(axis=0)).any():
        return 0.0  # bounding boxes apart (or touching): nothing to clip
    if _signed_area(edge_from) < 0:
        edge_from = edge_from[::-1]
    edge_to = np.roll(edge_from, -1, axis=0)
    for p, q in zip(edge_from, edge_to, strict=True):
        if len(poly) < 3:
            return 0.0
        d = q - p
        side = d[0] * (poly[:, 1] - p[1]) - d[1] * (poly[:, 0] - p[0])  # >= 0: left of p -> q, inside
        nxt = np.roll(poly, -1, axis=0)
        side_nxt = np.roll(side, -1)
        inside = side >= 0
        crosses = inside != (side_nxt >= 0)
        with np.errstate(divide="ignore", invalid="ignore"):  # (only used where the sides differ)
            t = side / (side - side_nxt)
            cut = poly + t[:, None] * (nxt - poly)
        out: list[np.ndarray] = []
        for i in range(len(poly)):
            if inside[i]:
                out.append(poly[i])
            if crosses[i]:
                out.append(cut[i])
        poly = np.array(out).reshape(-1, 2)
    return abs(_signed_area(poly)) if len(poly) >= 3 else 0.0


def _signed_area(poly: np.ndarray) -> float:
    """Shoelace area of a polygon (positive counter-clockwise in x-right, y-up axes)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
