"""Segmenter ``watershed_edges``: object surfaces from a luminance x curvature edge map and the
watershed transform (seed paper, section 3.2.1, eq. 1).

Units and frames: the point map is metres in the camera frame (x right, y down, z forward);
every threshold is metric (``_m``, ``_m2``, ``_deg``) and converted to pixels with the capture's
pixel footprint ``z / f`` (median depth of the valid points), so the defaults carry over between
sensors, resolutions and distances. Only the luminance blur is in pixels (it targets image noise).

The edge value per pixel is ``v = l^(2a) * c^(2(1-a))`` (eq. 1) with

* ``l`` the luminance-gradient magnitude (Scharr on a lightly blurred intensity image), divided by
  the response of the same filters to an ideal step of ``luminance_contrast``, clipped to [0, 1]
  and lifted to ``[luminance_floor, 1]``;
* ``c`` the depth curvature: the distance of the lightly smoothed surface from the mean of its
  points in a metric window, measured along the normal (0 on any plane, large in creases, grooves
  and folds), divided by ``crease_depth_m`` (or by ``crease_noise_k`` robust standard deviations
  of that distance in the capture, when the sensor is noisier), clipped to [0, 1]. Both
  windows are metric, so ``c`` does not change with distance or
  resolution.

Why the default ``alpha`` (0.25) and the floor (0.3): with a plain product a pixel is an edge only
when *both* cues fire. Printed texture (``l`` = 1, ``c`` ~ noise) must stay inside one face, which
the product gives for free; but two same-coloured touching boxes (``l`` ~ 0, ``c`` = 1 in the
seam) would vanish. Lifting ``l`` to a floor keeps the product's texture rejection while letting a
clear geometric edge through on its own: a seam gets ``v = floor^(2a)`` = 0.55, printed texture
on a flat face ``c^1.5`` ~ 0.05; a boundary where both cues agree reaches 1, and luminance doubles
the strength of a weak geometric edge. Geometry is the primary cue, luminance the amplifier.

Depth discontinuities (neighbour steps above ``depth_step_m`` and above ``step_noise_k`` times the
measured neighbour-difference noise) are certain boundaries: ``v`` = 1 there, no marker may sit on
them, and after the watershed every basin is split along them, so no region crosses a step.
Invalid pixels belong to no region and never create edges: smoothing is normalised over valid
pixels only, and a step needs two valid neighbours.

Beyond the paper (each a param, see ``depal plugins``): on a noisy capture (neighbour threshold
above twice ``depth_step_m``) steps are also sought between pixels up to ``step_span_px`` apart,
so an edge smoothed into a ramp still bounds its face, and on a very noisy one (above four times)
also on the depth averaged ``ramp_average_m`` along the edge (:func:`ramp_steps`: the noise of a
consumer RGB-D camera is correlated over several pixels); small dropout holes and dense speckle are
bridged (``hole_max_diameter_m``, ``bridge_window_m``), except holes between depths farther apart
than a face's slope across them plus the noise's range (``hole_span_m`` + ``hole_max_span_steps``
steps), and over dark pixels dropouts are also bridged in the wider
``dark_bridge_window_m`` (a black carton loses its depth in blobs).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import cv2
import numpy as np
from pydantic import Field

from framework import geometry
from framework.hookspecs import hookimpl
from framework.parallel import background, shared_map
from framework.robust import robust_sigma
from framework.stages import SEGMENTER, Stage, StageParams
from framework.types import Capture, Regions
from plugins.view_noise import curvature_sigma, outside_samples, step_sigma

_SCHARR_NORM = 32.0  # Scharr 3x3 response to a unit-slope ramp (per pixel)


class WatershedEdges(Stage):
    """Watershed over the combined luminance/curvature edge map, seeded from low-edge interiors."""

    kind = SEGMENTER
    name = "watershed_edges"

    class Params(StageParams):
        alpha: float = Field(default=0.25, ge=0.0, le=1.0)
        """Weight of luminance vs curvature in eq. 1 (0 = geometry only, 1 = luminance only)."""
        luminance_floor: float = Field(default=0.3, ge=0.0, lt=1.0)
        """Lower bound of the normalised luminance cue, so a clear geometric edge without contrast
        (same-coloured touching boxes) still counts; 0 gives the paper's plain product."""
        luminance_contrast: float = Field(default=0.15, gt=0.0, le=1.0)
        """Intensity step (intensity in [0, 1]) at which a luminance edge is certain (l = 1)."""
        luminance_blur_px: float = Field(default=1.0, ge=0.0, le=5.0)
        """Gaussian sigma applied to the intensity image before the gradient (image noise)."""
        smooth_m: float = Field(default=0.003, ge=0.0, le=0.05)
        """Width of the light NaN-safe box filter applied to the XYZ map (depth noise)."""
        curvature_window_m: float = Field(default=0.02, gt=0.0, le=0.2)
        """Width of the local-mean window; the curvature is the surface's distance from that mean."""
        crease_depth_m: float = Field(default=0.001, gt=0.0, le=0.05)
        """Deviation from the local mean surface at which a crease or groove is certain (c = 1)."""
        crease_noise_k: float = Field(default=4.0, ge=0.0, le=100.0)
        """The certainty scale is at least this many robust standard deviations of the deviation
        measured in the capture, so sensor noise alone does not reach c = 1. The noise of a
        consumer RGB-D sensor is spatially correlated (its tails are heavier than a normal's):
        3 left box tops in pieces there; 4 measured best on both sensor profiles."""
        depth_step_m: float = Field(default=0.01, gt=0.0, le=1.0)
        """Minimum depth difference between neighbouring valid pixels that is a discontinuity."""
        step_noise_k: float = Field(default=8.0, ge=0.0, le=100.0)
        """A step must also exceed this many robust standard deviations of the neighbour depth
        differences measured in the capture (adapts to the sensor's noise)."""
        step_span_px: int = Field(default=4, ge=1, le=5)
        """Beyond the paper: depth steps are also sought between pixels up to this many apart
        (each span at ``span x depth_step_m`` and its own noise), so an edge the sensor smoothed
        into a ramp (consumer RGB-D flying pixels) still bounds its surface; 1 = neighbours only.
        Only on a noisy capture (neighbour threshold above twice ``depth_step_m``); the marked
        band then reaches up to ``span - 1`` pixels into the faces beside the ramp."""
        ramp_average_m: float = Field(default=0.0, ge=0.0, le=0.2)
        """Beyond the paper, 0 = off: on a very noisy capture (neighbour step above four times
        ``depth_step_m``: consumer RGB-D) whose depth noise is correlated over several pixels, a
        ramped edge is also sought on the depth averaged over this length along it (rows for
        vertical differences, columns for horizontal ones): the noise averages out along an edge,
        its rise does not (:func:`ramp_steps`)."""
        ramp_plateau_m: float = Field(default=0.01, ge=0.0, le=0.1)
        """... and such a step must lead from one level to another: the averaged depths this far
        beyond both of its ends differ as much, the same way (a valley between two rolls of a
        pack goes down and up again)."""
        marker_edge_max: float = Field(default=0.2, gt=0.0, lt=1.0)
        """Edge value below which a pixel may be a surface interior (a watershed seed)."""
        bridge_window_m: float = Field(default=0.01, gt=0.0, le=0.1)
        """Window of the dropout-density test: an invalid pixel is also bridged when this window
        around it is mostly measured on one smooth surface (shiny lids lose half their pixels)."""
        dark_bridge_window_m: float = Field(default=0.0, ge=0.0, le=0.2)
        """Beyond the paper, 0 = off: over dark pixels (intensity at most ``dark_max_intensity``)
        the dropout-density test also runs in this wider window: a black carton loses its depth in
        blobs wider than speckle."""
        dark_max_intensity: float = Field(default=0.15, ge=0.0, le=1.0)
        """Intensity (in [0, 1]) up to which a pixel counts as dark for ``dark_bridge_window_m``."""
        bridge_min_valid_frac: float = Field(default=0.4, ge=0.0, le=1.0)
        """... at least this fraction of the window is valid, and the valid depths in it span less
        than ``depth_step_m``; 1 disables the test."""
        work_pixel_m: float = Field(default=0.0, ge=0.0, le=0.02)
        """Segment at a working resolution whose pixels span about this many metres: a capture
        with finer pixels is subsampled by a whole stride first (e.g. 1.4 mm pixels at 2.5 mm ->
        stride 2, a quarter of the work) and the labels carried back to every pixel. 0 = always
        full resolution."""
        marker_smooth_m: float = Field(default=0.006, ge=0.0, le=0.05)
        """Seeds are found on the edge map averaged over a window this wide, so sensor-noise
        speckle inside a face does not split its interior into many seeds."""
        marker_min_radius_m: float = Field(default=0.003, ge=0.0, le=0.2)
        """Seeds are interior pixels at least this far from any edge or invalid pixel; also
        separates surfaces joined by a neck narrower than twice this."""
        min_region_area_m2: float = Field(default=1.5e-4, ge=0.0, le=10.0)
        """Regions with a smaller metric area are dropped (a 28 mm cap is 6.2e-4 m2)."""
        hole_max_span_steps: float = Field(default=0.0, ge=0.0, le=100.0)
        """Beyond the paper, 0 = off (with ``hole_span_m`` 0): a dropout hole whose valid
        neighbours span more than ``hole_span_m`` plus this many depth steps (``depth_step_m`` or
        the noise-scaled neighbour step) is not bridged: it lies on a step between two surfaces
        (a box edge over the floor seen through a few missing pixels). The steps are the noise's
        share: the neighbour step is 8 sigmas of the neighbour differences, ~11 of a pixel's
        depth noise, so half a step is the range of a ring of noisy depths."""
        hole_span_m: float = Field(default=0.0, ge=0.0, le=1.0)
        """The metric share of that limit: how much one surface's depth may change across a
        bridgeable hole (its slope; 2 cm is a 45-degree face over a 15 mm hole, plus margin)."""
        hole_max_diameter_m: float = Field(default=0.015, ge=0.0, le=0.1)
        """Dropout holes (connected invalid pixels) no wider and no larger than a disc of this
        diameter are bridged: seeds and basins grow across them, so a speckled dark or shiny
        surface stays one region. Wider gaps (between items, shadows) stay boundaries. The
        bridged pixels still carry no measurement."""

    def segment(self, capture: Capture) -> Regions:
        p = self.params
        view = capture.view  # a crop's pixel footprint is the whole view's (plugins/view_noise.py)
        fp = pixel_footprint_m(view.points, None if view is not capture else capture.valid, capture.camera.fx,
                               capture.camera.fy)
        factor = working_stride(fp, p.work_pixel_m)
        if factor == 1:
            pieces, debug = self._segment(capture, fp)
            return Regions.from_components(pieces, capture, p.min_region_area_m2, debug=debug)
        small = subsample_capture(capture, factor)
        pieces, debug = self._segment(small, fp * factor)
        labels = drop_small_pieces(pieces, small.pixel_area_m2, p.min_region_area_m2)
        labels = upsample_labels(labels, factor, capture, small, p.depth_step_m)
        h, w = capture.shape
        debug = {k: np.repeat(np.repeat(a, factor, 0), factor, 1)[:h, :w] for k, a in debug.items()}
        return Regions.from_labels(labels, capture, debug=debug)

    def _segment(self, capture: Capture, fp: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Watershed basins cut at depth steps (:func:`basin_pieces`, before the area filter) and
        debug maps of ``capture`` whose pixels span ``fp`` metres."""
        p = self.params
        valid = capture.valid
        limit_px = 2 * max(capture.shape) + 1  # a wider box window sees no more pixels
        smooth_px = odd_at_least_1(metres_to_px(p.smooth_m, fp, limit_px))
        window_px = max(3, odd_at_least_1(metres_to_px(p.curvature_window_m, fp, limit_px)))

        def image_maps() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            # luminance, depth steps and bridgeable dropouts need no normals: they run on the
            # second core while the normals and the curvature are computed (same results); the
            # luminance first, while the main thread fills the coordinate planes
            l_raw = luminance_gradient(capture.intensity, p.luminance_blur_px, p.luminance_contrast)
            l = (p.luminance_floor + (1.0 - p.luminance_floor) * l_raw).astype(np.float32)
            z = capture.points[..., 2]
            step, thr = depth_steps_and_threshold(z, valid, p.depth_step_m, p.step_noise_k, capture.filled_planes[2],
                                                  p.step_span_px, view_sigma)
            if p.ramp_average_m > 0 and thr > _RAMP_NOISE_RATIO * p.depth_step_m:
                step |= ramp_steps(capture.filled_planes[2], valid, p.depth_step_m, p.step_noise_k, p.step_span_px,
                                   odd_at_least_1(metres_to_px(p.ramp_average_m, fp, limit_px)),
                                   metres_to_px(p.ramp_plateau_m, fp, limit_px))
            span = hole_span_limit(p.hole_span_m, p.hole_max_span_steps, thr)
            holes = small_holes(valid, metres_to_px(p.hole_max_diameter_m, fp, limit_px), z, span)
            if p.bridge_min_valid_frac < 1.0:
                holes |= dense_dropouts(capture.points[..., 2], valid,
                                        odd_at_least_1(metres_to_px(p.bridge_window_m, fp, limit_px)),
                                        p.bridge_min_valid_frac, p.depth_step_m)
            if p.dark_bridge_window_m > 0 and p.bridge_min_valid_frac < 1.0:
                # a black face loses its depth in blobs wider than the speckle window: over dark
                # pixels only, the same test in a wider window
                dark_gaps = (capture.intensity <= p.dark_max_intensity) & ~valid
                holes |= dense_dropouts_at(capture.points[..., 2], valid,
                                           odd_at_least_1(metres_to_px(p.dark_bridge_window_m, fp, limit_px)),
                                           p.bridge_min_valid_frac, p.depth_step_m, dark_gaps)
            return l, step, holes

        def deviation(cap: Capture) -> np.ndarray:
            return surface_deviation(cap.points, cap.valid, cap.normal_planes, smooth_px, window_px, cap.filled_planes)

        # a crop's noise statistics are the whole view's (plugins/view_noise.py); the outside's
        # share of the curvature noise is computed here while the helper still has image maps to do
        view_sigma = (lambda k, axis: step_sigma(capture, k, axis)) if capture.parent is not None else None
        reach = max(window_px, smooth_px) // 2
        side = background(image_maps)
        dev = deviation(capture)
        sigma = curvature_sigma(capture, dev, outside_samples(capture, deviation, reach), reach)
        scale = max(p.crease_depth_m, p.crease_noise_k * sigma)
        c = np.minimum(dev * np.float32(1.0 / scale), np.float32(1.0))
        l, step, holes = side.result()
        v = edge_value(l, c, p.alpha)
        v[step] = 1.0
        c[step] = 1.0
        if holes.any():
            # a bridged hole takes the strongest edge value next to it: holes inside a face become
            # interior, a hole on a boundary stays on it
            grown = cv2.dilate(v, np.ones((3, 3), np.uint8))
            v[holes] = grown[holes]
        seg_valid = valid | holes
        # seeds come from the edge map averaged over a small metric window, so speckle of sensor
        # noise inside a face does not break its interior into many seeds
        seed_px = odd_at_least_1(metres_to_px(p.marker_smooth_m, fp, limit_px))
        v_seed = cv2.blur(v, (seed_px, seed_px)) if seed_px > 1 else v
        markers = interior_markers(v_seed, seg_valid & ~step, p.marker_edge_max,
                                   metres_to_px(p.marker_min_radius_m, fp, limit_px))
        labels = watershed_labels(v, markers, seg_valid, step)
        return basin_pieces(labels, seg_valid & ~step), {"edge": v, "l": l, "c": c}


def working_stride(footprint_m: float, work_pixel_m: float) -> int:
    """Whole subsampling stride that brings ``footprint_m`` pixels closest to ``work_pixel_m``
    without exceeding it by more than a third (1 = full resolution)."""
    if work_pixel_m <= 0 or not np.isfinite(footprint_m) or footprint_m <= 0:
        return 1
    return max(1, int(np.floor(work_pixel_m / footprint_m * 4.0 / 3.0)))


def subsample_capture(capture: Capture, stride: int) -> Capture:
    """Every ``stride``-th pixel along both axes (no averaging across depth edges); intensity
    area-averaged; intrinsics scaled so the kept pixels project exactly as before."""
    cam = capture.camera
    pts = np.ascontiguousarray(capture.points[::stride, ::stride])
    h, w = pts.shape[:2]
    inten = cv2.resize(capture.intensity, (w, h), interpolation=cv2.INTER_AREA) \
        if capture.intensity.shape[0] >= h * stride else capture.intensity[::stride, ::stride]
    small_cam = type(cam)(width=w, height=h, fx=cam.fx / stride, fy=cam.fy / stride,
                          cx=cam.cx / stride, cy=cam.cy / stride)
    return Capture(intensity=np.ascontiguousarray(inten, dtype=np.float32), points=pts, camera=small_cam,
                   name=capture.name, source=capture.source)


def upsample_labels(labels: np.ndarray, stride: int, capture: Capture, small: Capture,
                    step_m: float) -> np.ndarray:
    """Carry working-resolution labels back to every pixel: each pixel takes the label of the
    sample it was represented by, unless its depth differs from that sample's by ``step_m`` or
    more (it lies across an edge), in which case it stays unlabelled."""
    h, w = capture.shape
    up = np.repeat(np.repeat(labels, stride, 0), stride, 1)[:h, :w]
    z_up = np.repeat(np.repeat(small.points[..., 2], stride, 0), stride, 1)[:h, :w]
    with np.errstate(invalid="ignore"):
        far = ~(np.abs(capture.points[..., 2] - z_up) < step_m)
    return np.where(far & capture.valid, 0, up).astype(np.int32)


def odd_at_least_1(size_px: float) -> int:
    """``size_px`` rounded, then up to the next odd integer (at least 1)."""
    k = max(1, int(round(size_px)))
    return k if k % 2 == 1 else k + 1


def metres_to_px(size_m: float, footprint_m: float, limit_px: float) -> float:
    """``size_m`` in pixels of ``footprint_m`` metres, at most ``limit_px`` (also for a zero
    footprint from absurd intrinsics), so kernels never outgrow the image."""
    if footprint_m <= 0:
        return float(limit_px) if size_m > 0 else 0.0
    return min(size_m / footprint_m, float(limit_px))


def pixel_footprint_m(points: np.ndarray, valid: np.ndarray | None, fx: float, fy: float) -> float:
    """Metric size of one pixel at the capture's median valid depth.

    Parameters
    ----------
    points : (H, W, 3) float32 metres.
    valid : (H, W) bool, or None to test only the sampled pixels.
    fx, fy : focal lengths in pixels.

    Returns
    -------
    metres per pixel, ``median(z) / sqrt(fx fy)``; 1 mm per metre of focal length when nothing
    is valid.
    """
    step = max(1, int(np.sqrt(points.shape[0] * points.shape[1] / 40000)))
    grid = points[::step, ::step]
    ok = valid[::step, ::step] if valid is not None else geometry.valid_mask(np.ascontiguousarray(grid))
    z = grid[..., 2][ok]
    zm = float(np.median(z)) if z.size else 1.0
    f = float(np.sqrt(fx * fy))
    return zm / f if f > 0 else float("inf")


@lru_cache(maxsize=16)
def _step_response(sigma_px: float) -> float:
    """Peak gradient magnitude (per pixel) of the blur + Scharr chain for a unit step."""
    img = np.zeros((9, 33), np.float32)
    img[:, 16:] = 1.0
    return float(luminance_gradient(img, sigma_px, None).max())


def luminance_gradient(intensity: np.ndarray, sigma_px: float, contrast: float | None) -> np.ndarray:
    """Luminance-gradient magnitude, optionally normalised to [0, 1].

    Parameters
    ----------
    intensity : (H, W) float32 in [0, 1].
    sigma_px : Gaussian blur sigma in pixels (0 = none).
    contrast : intensity step at which the output reaches 1; None returns the raw magnitude
        (intensity units per pixel).

    Returns
    -------
    (H, W) float32.
    """
    img = np.ascontiguousarray(intensity, dtype=np.float32)
    if sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)
    gx = cv2.Scharr(img, cv2.CV_32F, 1, 0, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Scharr(img, cv2.CV_32F, 0, 1, borderType=cv2.BORDER_REPLICATE)
    mag = cv2.magnitude(gx, gy)
    if contrast is None:
        return mag * np.float32(1.0 / _SCHARR_NORM)
    scale = 1.0 / (_SCHARR_NORM * _step_response(float(sigma_px)) * contrast)
    return np.minimum(mag * np.float32(scale), np.float32(1.0))


def surface_deviation(points: np.ndarray, valid: np.ndarray,
                      normals: np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray], smooth_px: int,
                      window_px: int, planes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                      ) -> np.ndarray:
    """Metric depth curvature: distance of the (lightly smoothed) surface from its local mean.

    ``|(P_smooth - P_window) . n|``: the lightly smoothed point minus the mean of the valid
    points in a ``window_px`` square, along the surface normal. On any plane (whatever its tilt,
    even where holes make the window one-sided) the 3D mean of its points lies on the plane, so
    the deviation is 0; in a crease, groove or fold it grows with the curvature times the window
    area. Both windows are metric, so the value does not depend on distance or resolution.
    Both means are normalised box filters over the valid pixels, one coordinate plane at a time.

    Parameters
    ----------
    points : (H, W, 3) float32 metres, NaN where invalid.
    valid : (H, W) bool.
    normals : (H, W, 3) float32 unit normals (NaN where unknown), or their three (H, W) planes
        (``Capture.normal_planes``).
    smooth_px : odd width of the light smoothing (1 = none).
    window_px : odd width of the local-mean window.
    planes : ``geometry.filled_planes(points, valid)`` if already computed.

    Returns
    -------
    (H, W) float32 metres; 0 wherever a needed value is invalid.
    """
    if planes is None:
        planes = geometry.filled_planes(points, valid)

    def inv_count(k: int) -> np.ndarray:
        return np.float32(1.0) / np.maximum(geometry.valid_count(valid, k), np.float32(0.5))

    inv_window = inv_count(window_px)
    inv_smooth = inv_count(smooth_px) if smooth_px > 1 else None
    normal_planes = normals if isinstance(normals, tuple) else cv2.split(normals)

    def along_normal(k: int) -> np.ndarray:
        # coordinate k's share of (P_smooth - P_window) . n
        plane = planes[k]
        if inv_smooth is None:
            d = plane.copy()
        else:
            d = geometry.box_sum(plane, smooth_px)
            d *= inv_smooth
        mean = geometry.box_sum(plane, window_px)
        mean *= inv_window
        d -= mean
        d *= normal_planes[k]  # NaN where the normal is unknown
        return d

    # the three coordinates on both threads (the helper joins once free), summed in order
    dev, dy, dz = shared_map(along_normal, (0, 1, 2))
    dev += dy
    dev += dz
    np.abs(dev, out=dev)
    dev[~(valid & np.isfinite(dev))] = 0.0
    return dev


def depth_steps(z: np.ndarray, valid: np.ndarray, step_m: float, noise_k: float,
                filled: np.ndarray | None = None) -> np.ndarray:
    """Pixels on either side of a depth discontinuity between two valid 4-neighbours.

    The threshold is ``max(step_m, noise_k * sigma)`` where ``sigma`` is the robust (MAD)
    standard deviation of horizontal neighbour differences in the capture.

    Parameters
    ----------
    z : (H, W) float32 depth in metres (NaN where invalid).
    valid : (H, W) bool.
    filled : (H, W) float32 ``z`` with 0 at invalid pixels (``Capture.filled_planes[2]``) if
        already computed.

    Returns
    -------
    (H, W) bool.
    """
    return depth_steps_and_threshold(z, valid, step_m, noise_k, filled)[0]


_SPAN_NOISE_RATIO = 2.0
"""Long-span depth steps apply when the neighbour threshold exceeds this times ``depth_step_m``."""


def depth_steps_and_threshold(z: np.ndarray, valid: np.ndarray, step_m: float, noise_k: float,
                              filled: np.ndarray | None = None, span_px: int = 1,
                              sigma_of: Callable[[int, int], float] | None = None) -> tuple[np.ndarray, float]:
    """:func:`depth_steps` and the step it used between neighbours, ``max(step_m, noise_k * sigma)``
    metres.

    With ``span_px`` > 1 and a noise-raised neighbour threshold (above twice ``step_m``: measured
    1.0-1.7 cm on the structured-light benchmark, 5.7-12.4 cm on consumer RGB-D), pixels ``k``
    apart (``k`` = 2..``span_px``, both valid) whose depths differ by more than
    ``max(k * step_m, noise_k * sigma_k)`` (``sigma_k`` of the differences ``k`` apart) are a step
    too, with every pixel between them: a noisy sensor that smooths an item's edge into a ramp of
    intermediate depths (consumer RGB-D) has no single neighbour step above its noise there.

    ``sigma_of(k, axis)``, if given, is ``sigma_k`` along ``axis`` (1 = along rows) measured
    elsewhere (the whole view of a crop, :func:`plugins.view_noise.step_sigma`).
    """
    zf = np.where(valid, z, 0).astype(np.float32) if filled is None else filled
    dzu = np.subtract(zf[:, 1:], zf[:, :-1])
    np.abs(dzu, out=dzu)
    dzv = np.subtract(zf[1:, :], zf[:-1, :])
    np.abs(dzv, out=dzv)
    pair_u = valid[:, 1:] & valid[:, :-1]
    pair_v = valid[1:, :] & valid[:-1, :]
    thr = max(step_m, noise_k * (robust_sigma(dzu, pair_u) if sigma_of is None else sigma_of(1, 1)))
    su = pair_u & (dzu > thr)
    sv = pair_v & (dzv > thr)
    out = np.zeros(z.shape, bool)
    out[:, 1:] |= su
    out[:, :-1] |= su
    out[1:, :] |= sv
    out[:-1, :] |= sv
    # a ramp is missed where the noise raised the neighbour threshold far above ``step_m``: with a
    # quiet sensor a ramp steeper than ``step_m`` per pixel is a neighbour step already, and the
    # long spans would only mark steep faces (bottle shoulders) as steps
    for k in range(2, span_px + 1 if thr > _SPAN_NOISE_RATIO * step_m else 2):
        for axis in (1, 0):
            n = zf.shape[axis]
            if n <= k:
                continue
            a, b = (np.s_[:, k:], np.s_[:, :-k]) if axis == 1 else (np.s_[k:, :], np.s_[:-k, :])
            dz = np.abs(np.subtract(zf[a], zf[b]))
            pair = valid[a] & valid[b]
            thr_k = max(k * step_m, noise_k * (robust_sigma(dz, pair) if sigma_of is None else sigma_of(k, axis)))
            mark_spans(out, pair & (dz > thr_k), k, axis)
    return out, thr


def mark_spans(out: np.ndarray, far: np.ndarray, k: int, axis: int) -> None:
    """Set in ``out`` ((H, W) bool, in place) both ends of every pair of pixels ``k`` apart along
    ``axis`` that ``far`` flags, and the pixels between them (a ramp between two depths).

    ``far`` is indexed by each pair's first pixel: (H, W - k) along rows (``axis`` 1), (H - k, W)
    along columns."""
    start = np.zeros(out.shape, np.uint8)
    if axis == 1:
        start[:, :far.shape[1]] = far
    else:
        start[:far.shape[0], :] = far
    kernel = np.ones((1, k + 1) if axis == 1 else (k + 1, 1), np.uint8)
    anchor = (k, 0) if axis == 1 else (0, k)  # the kernel's far end: a first pixel i marks i .. i + k
    grown = cv2.dilate(start, kernel, anchor=anchor, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    out |= grown.view(bool)


_RAMP_NOISE_RATIO = 4.0
"""Ramp steps (:func:`ramp_steps`) apply when the neighbour threshold exceeds this times
``depth_step_m`` (consumer RGB-D: 6-12 cm; structured light, even at 3.8 m: 1.0-2.4 cm)."""


def ramp_steps(zf: np.ndarray, valid: np.ndarray, step_m: float, noise_k: float, span_px: int,
               average_px: int, plateau_px: float) -> np.ndarray:
    """Depth steps of a ramped edge under depth noise correlated over several pixels.

    A consumer RGB-D camera's noise at 4 pixels apart is as large as a 13-15 cm edge smoothed
    over 4-5 pixels, so no pixel pair shows that edge above the noise (:func:`depth_steps`). Along
    the edge, though, the noise varies and the rise does not. For each axis the depth is
    averaged over ``average_px`` valid pixels across it (a horizontal edge is averaged along the
    row), and pixels ``k`` = 1..``span_px`` apart whose averaged depths differ by more than
    ``max(k * step_m, noise_k * sigma_k)`` are a step, with the pixels between. ``sigma_k`` is
    measured on those averaged differences in this capture. The step must also lead from one level
    to another: the averaged depths ``plateau_px`` beyond both ends differ by as much, the same way.

    Parameters
    ----------
    zf : (H, W) float32 depth, 0 where invalid (``Capture.filled_planes[2]``).
    valid : (H, W) bool.

    Returns
    -------
    (H, W) bool, valid pixels only.
    """
    m = max(0, int(round(plateau_px)))
    validf = valid.astype(np.float32)
    out = np.zeros(valid.shape, bool)
    for axis in (1, 0):  # differences along axis, the depth averaged across it
        ks = (1, average_px) if axis == 1 else (average_px, 1)  # OpenCV's (width, height)
        num = cv2.boxFilter(zf, -1, ks, normalize=False, borderType=cv2.BORDER_CONSTANT)
        cnt = cv2.boxFilter(validf, -1, ks, normalize=False, borderType=cv2.BORDER_CONSTANT)
        mean = num / np.maximum(cnt, np.float32(1))
        ok = cnt >= average_px / 2.0
        n = mean.shape[axis]

        def cut(x: np.ndarray, lo: int, hi: int, axis: int = axis) -> np.ndarray:  # x[lo:hi] along axis
            return x[:, lo:hi] if axis == 1 else x[lo:hi, :]

        for k in range(1, span_px + 1):
            if n <= k + 2 * m:
                continue
            rise = cut(mean, k, n) - cut(mean, 0, n - k)  # from i to i + k
            pair = cut(ok, k, n) & cut(ok, 0, n - k)
            thr_k = max(k * step_m, noise_k * robust_sigma(rise, pair))  # (the sigma takes |rise| itself)
            far = pair & (np.abs(rise) > np.float32(thr_k))
            if m > 0:  # from i - m to i + k + m as well, the same way: one level to another
                rows, cols = np.nonzero(far)  # (few: the candidate edges)
                at = cols if axis == 1 else rows
                inside = (at >= m) & (at + k + m < n)
                lo, hi = at - m, at + k + m
                if axis == 1:
                    a_lo, a_hi = (rows, np.clip(lo, 0, n - 1)), (rows, np.clip(hi, 0, n - 1))
                else:
                    a_lo, a_hi = (np.clip(lo, 0, n - 1), cols), (np.clip(hi, 0, n - 1), cols)
                beyond = mean[a_hi] - mean[a_lo]
                level = ok[a_lo] & ok[a_hi] & (np.abs(beyond) > np.float32(thr_k))
                keep = inside & level & (beyond * rise[rows, cols] > 0)
                far[rows[~keep], cols[~keep]] = False
            mark_spans(out, far, k, axis)
    return out & valid


def dense_dropouts(z: np.ndarray, valid: np.ndarray, window_px: int, min_valid_frac: float,
                   max_range_m: float) -> np.ndarray:
    """Invalid pixels inside a mostly measured, smooth neighbourhood: dropout speckle on a shiny or
    dark surface (not a gap between items, whose sides differ in depth or which is mostly empty).

    The valid fraction of the window is at least ``min_valid_frac``, and so is twice the valid
    fraction of each of the four lines through the pixel (horizontal, vertical, diagonals);
    both are compared as whole pixel counts.

    Parameters
    ----------
    z : (H, W) float32 depth, metres (NaN where invalid).
    valid : (H, W) bool.
    window_px : odd window size.
    min_valid_frac : smallest valid fraction of the window.
    max_range_m : largest depth range of the valid pixels in the window.

    Returns
    -------
    (H, W) bool.
    """
    if window_px < 3:
        return np.zeros_like(valid)
    n = window_px
    k = (n, n)
    v8 = np.ascontiguousarray(valid).view(np.uint8)
    # a gap between items is a line of dropouts: along it (one of four directions) the window is
    # empty, while speckle leaves measured pixels in every direction
    count_type = cv2.CV_16U if n * n <= np.iinfo(np.uint16).max else cv2.CV_32F
    box = cv2.boxFilter(v8, count_type, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    dense = ~valid & (box >= np.float32(min_valid_frac * n * n))
    line_min = np.float32(min_valid_frac * n / 2.0)
    for size in ((n, 1), (1, n)):
        dense &= cv2.boxFilter(v8, count_type, size, normalize=False, borderType=cv2.BORDER_CONSTANT) >= line_min
    if n >= _RUNNING_DIAGONAL_MIN_PX:  # the same sums, in time independent of n
        lines = diagonal_line_sums(v8, n)
    else:
        lines = tuple(cv2.filter2D(v8, cv2.CV_16S, d, borderType=cv2.BORDER_CONSTANT) for d in _diagonal_kernels(n))
    for line_sum in lines:
        dense &= line_sum >= line_min
    kernel = np.ones(k, np.uint8)
    zc = np.ascontiguousarray(z, dtype=np.float32)
    zmax = cv2.dilate(cv2.copyTo(zc, v8), kernel)  # valid depths are > 0, the copy's rest is 0
    zlow = np.full_like(zc, np.inf)
    cv2.copyTo(zc, v8, zlow)
    zmin = cv2.erode(zlow, kernel)
    with np.errstate(invalid="ignore", over="ignore"):  # ranges of +-FLT_MAX borders
        dense &= (zmax - zmin) <= max_range_m
    return dense


def dense_dropouts_at(z: np.ndarray, valid: np.ndarray, window_px: int, min_valid_frac: float,
                      max_range_m: float, where: np.ndarray) -> np.ndarray:
    """:func:`dense_dropouts` at the pixels of ``where`` only (False elsewhere), computed on the
    window around their bounding box: every test is a sum or extreme over the ``window_px``
    square or lines within it, so a margin of half a window gives the same answer there."""
    out = np.zeros_like(valid)
    rows, cols = np.nonzero(where.any(axis=1))[0], np.nonzero(where.any(axis=0))[0]
    if not rows.size:
        return out
    m = window_px // 2 + 1
    h, w = valid.shape
    crop = (slice(max(0, int(rows[0]) - m), min(h, int(rows[-1]) + m + 1)),
            slice(max(0, int(cols[0]) - m), min(w, int(cols[-1]) + m + 1)))
    out[crop] = where[crop] & dense_dropouts(np.ascontiguousarray(z[crop]), np.ascontiguousarray(valid[crop]),
                                             window_px, min_valid_frac, max_range_m)
    return out


_RUNNING_DIAGONAL_MIN_PX = 11
"""Diagonal line sums at least this long come from running sums (:func:`diagonal_line_sums`):
5.8 against 18.9 ms at 19 pixels, 1.6 ms for OpenCV's direct filter at 5."""


@lru_cache(maxsize=8)
def _diagonal_kernels(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The two n-pixel diagonal line kernels of ones."""
    d = np.eye(n, dtype=np.float32)
    return d, np.fliplr(d).copy()


def diagonal_line_sums(mask: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums of ``mask`` (H, W uint8 0/1) over the ``n``-pixel (odd) diagonal and anti-diagonal
    lines centred on every pixel, zero outside the image: ``cv2.filter2D`` with
    :func:`_diagonal_kernels` (BORDER_CONSTANT), exactly, from running sums along the diagonals
    in time independent of ``n`` (the direct filter costs ~19 ms per capture at n = 19).

    Returns
    -------
    (main, anti) : (H, W) int32.
    """
    h = n // 2
    rows, cols = mask.shape
    pad = np.zeros((rows + 2 * h + 2, cols + 2 * h + 2), np.int32)
    pad[h + 1:h + 1 + rows, h + 1:h + 1 + cols] = mask
    main, anti = pad.copy(), pad
    for i in range(1, pad.shape[0]):  # running sums down-right and down-left, one row at a time
        main[i, 1:] += main[i - 1, :-1]
        anti[i, :-1] += anti[i - 1, 1:]
    r0, c0 = 2 * h + 1, 2 * h + 1
    main_sum = main[r0:r0 + rows, c0:c0 + cols] - main[:rows, :cols]
    anti_sum = anti[r0:r0 + rows, 1:1 + cols] - anti[:rows, c0 + 1:c0 + 1 + cols]
    return main_sum, anti_sum


def hole_span_limit(span_m: float, span_steps: float, step_m: float) -> float:
    """The depth range of a hole's valid neighbours beyond which it lies on a step (is not
    bridged): ``span_m + span_steps * step_m`` metres, with ``step_m`` the neighbour step
    threshold; infinite (every small hole bridged) when both shares are 0."""
    if span_m <= 0 and span_steps <= 0:
        return float("inf")
    return float(span_m + span_steps * step_m)


def small_holes(valid: np.ndarray, max_diameter_px: float, z: np.ndarray | None = None,
                max_span_m: float = np.inf) -> np.ndarray:
    """Invalid pixels in 8-connected holes no wider and no larger than a disc of
    ``max_diameter_px``: sensor dropouts inside a surface, not gaps between items.

    Parameters
    ----------
    valid : (H, W) bool.
    max_diameter_px : the largest hole's bounding-box side, in pixels.
    z, max_span_m : with a depth map, a hole whose valid 8-neighbours span more than
        ``max_span_m`` in depth is no dropout inside one surface: it lies on a step between two
        (a box's edge over the floor, seen through a few missing pixels).

    Returns
    -------
    (H, W) bool.
    """
    if max_diameter_px < 1.0 or valid.all():
        return np.zeros_like(valid)
    invalid = np.ascontiguousarray(~valid).view(np.uint8)
    n, lab = cv2.connectedComponents(invalid, connectivity=8, ltype=cv2.CV_32S)
    # the holes' boxes and areas from their pixels (cv2's own statistics cost 4x the labelling):
    # pixels grouped by hole in raster order, so a hole's first and last pixels give its rows
    pix = np.flatnonzero(invalid)
    hole = lab.ravel()[pix]
    by_hole = np.argsort(hole.astype(np.uint16) if n <= 65536 else hole, kind="stable")
    area = np.bincount(hole, minlength=n)[1:]
    ends = np.cumsum(area)
    starts = ends - area
    v, u = np.divmod(pix[by_hole], valid.shape[1])
    bw = np.maximum.reduceat(u, starts) - np.minimum.reduceat(u, starts) + 1
    bh = v[ends - 1] - v[starts] + 1
    side = np.maximum(bw, bh)
    # compact only: a short piece of a gap line between two items (1 x 4 px) is no dropout
    compact = (side <= 2) | (np.minimum(bw, bh) * 2 >= side)
    small = compact & (side <= max_diameter_px) & (area <= np.pi / 4.0 * max_diameter_px**2 + 1)
    if z is not None and np.isfinite(max_span_m) and small.any():
        small &= ~_ring_spans_exceed(pix[by_hole], starts, valid, z, max_span_m)
    out = np.zeros(valid.shape, bool)
    out.ravel()[pix] = small[hole - 1]
    return out


def _ring_spans_exceed(hole_pix: np.ndarray, starts: np.ndarray, valid: np.ndarray, z: np.ndarray,
                       max_span_m: float) -> np.ndarray:
    """(n_holes,) bool: holes whose valid 8-neighbours span more than ``max_span_m`` in depth.

    ``hole_pix`` holds the flat indices of every hole's pixels, grouped by hole (hole ``k`` from
    ``starts[k]``). The 3 x 3 minimum and maximum of the valid depths (OpenCV erosion and
    dilation with invalid pixels neutral) at a hole's pixels cover exactly its neighbours."""
    zf = np.where(valid, z, np.inf).astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    lo = cv2.erode(zf, k, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf).ravel()[hole_pix]
    np.copyto(zf, -np.inf, where=~valid)
    hi = cv2.dilate(zf, k, borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf).ravel()[hole_pix]
    span = np.maximum.reduceat(hi, starts) - np.minimum.reduceat(lo, starts)
    return span > max_span_m  # no valid neighbour: -inf - inf, never exceeds


def edge_value(l: np.ndarray, c: np.ndarray, alpha: float) -> np.ndarray:
    """Eq. 1 of the paper: ``v = l^(2 alpha) * c^(2 (1 - alpha))``.

    Parameters
    ----------
    l, c : (H, W) float32 in [0, 1].

    Returns
    -------
    (H, W) float32 in [0, 1].
    """
    el, ec = 2.0 * alpha, 2.0 * (1.0 - alpha)
    lp, cp = (_power(x, e) for x, e in ((l, el), (c, ec)))
    if lp is None or cp is None:
        out = np.ones_like(l) if lp is None and cp is None else (lp if cp is None else cp).copy()
    else:
        out = np.multiply(lp, cp, dtype=np.float32)
    return out.astype(np.float32, copy=False)


def _power(x: np.ndarray, e: float) -> np.ndarray | None:
    """``x ** e`` in float32; None for e = 0. A whole or half-whole ``e`` (the default alpha's
    0.5 and 1.5) is products of ``x`` and its square root: within one float32 ulp of
    ``np.power`` and ten times faster."""
    if e == 0:
        return None
    if e == 1:
        return x
    twice = 2.0 * e
    if twice != round(twice) or twice > 8:
        return np.power(x, np.float32(e))
    whole, half = divmod(int(round(twice)), 2)
    out = np.sqrt(x) if half else x.copy()
    for _ in range(whole if half else whole - 1):
        np.multiply(out, x, out=out)
    return out


def interior_markers(v: np.ndarray, allowed: np.ndarray, edge_max: float, min_radius_px: float) -> np.ndarray:
    """Watershed seeds: connected low-edge interiors at least ``min_radius_px`` from an edge.

    Parameters
    ----------
    v : (H, W) float32 edge value in [0, 1].
    allowed : (H, W) bool, pixels that may be interior (valid, not on a depth step).
    edge_max : edge value below which a pixel is interior.
    min_radius_px : distance (pixels) a seed keeps from any non-interior pixel.

    Returns
    -------
    (H, W) int32 markers, 0 = unknown, 1..K seeds.
    """
    interior = (allowed & (v < edge_max)).view(np.uint8)
    if min_radius_px > 1.0:
        kernel = _chamfer_disc(float(min_radius_px))
        if kernel is None:
            dist = cv2.distanceTransform(interior, cv2.DIST_L2, 3)
            interior = (dist >= min_radius_px).view(np.uint8)
        else:  # the same pixels: those with no non-interior pixel nearer than the radius
            interior = cv2.erode(interior, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=1)
    _, markers = cv2.connectedComponents(interior, connectivity=8, ltype=cv2.CV_32S)
    return markers


_CHAMFER_HV, _CHAMFER_DIAG = np.float32(0.955), np.float32(1.3693)  # cv2 DIST_L2 3x3 mask costs


@lru_cache(maxsize=8)
def _chamfer_disc(radius_px: float, max_size: int = 9) -> np.ndarray | None:
    """Offsets whose ``cv2.distanceTransform(DIST_L2, 3)`` distance is below ``radius_px``, as a
    uint8 structuring element: eroding a mask with it keeps exactly the pixels whose distance
    to the nearest zero is at least ``radius_px``. None when it would be wider than
    ``max_size`` (the distance transform is then cheaper) or when the radius ties a distance.
    """
    r = int(np.ceil(radius_px / float(_CHAMFER_HV))) + 1
    if 2 * r + 1 > max_size + 2:
        return None
    i, j = np.abs(np.mgrid[-r:r + 1, -r:r + 1])
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    cost = np.zeros(lo.shape, np.float32)  # float32 sums as the transform accumulates them
    for step in range(2 * r):
        cost += np.where(step < lo, _CHAMFER_DIAG, np.where(step < hi, _CHAMFER_HV, np.float32(0)))
    if np.any(np.abs(cost - np.float32(radius_px)) <= 1e-5 * radius_px):
        return None  # a tie: the transform's own summation order decides it
    inside = cost < np.float32(radius_px)
    rows, cols = np.flatnonzero(inside.any(1)), np.flatnonzero(inside.any(0))
    kernel = inside[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1].astype(np.uint8)
    return kernel if max(kernel.shape) <= max_size else None


@lru_cache(maxsize=8)
def _checkerboard_cached(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    black = (np.add.outer(np.arange(h), np.arange(w)) % 2 == 0).astype(np.uint8) * np.uint8(255)
    white = np.bitwise_not(black)
    black.setflags(write=False)
    white.setflags(write=False)
    return black, white


def _checkerboard(shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) uint8 checkerboard masks, 255 where u + v is even (black) and where it is odd
    (white), cached per shape."""
    return _checkerboard_cached(int(shape[0]), int(shape[1]))


_FLOOD_OVERLAP_PX = 64
"""Rows each half of a split flood (:func:`watershed_labels`) sees beyond the cut."""


def watershed_labels(v: np.ndarray, markers: np.ndarray, valid: np.ndarray,
                     barrier: np.ndarray) -> np.ndarray:
    """Flood the edge map from the markers with ``cv2.watershed``; boundaries, invalid -> 0.

    The image is flooded as two halves, one on the helper thread, each seeing
    :data:`_FLOOD_OVERLAP_PX` rows beyond the middle row. A basin is flooded from its own seed
    and bounded by its neighbours', so away from the cut each half floods as the whole image
    does. The halves must agree on the middle of their overlap; where they do not (a flood that
    reached across from beyond the overlap, 15 of 175 table1 captures), the whole image is flooded
    once more. On every capture of the benchmarks the result equals one flood of the whole image.

    Parameters
    ----------
    v : (H, W) float32 edge value in [0, 1].
    markers : (H, W) int32 seeds (0 = unknown).
    valid : (H, W) bool.
    barrier : (H, W) bool, pixels flooded last (depth steps).

    Returns
    -------
    (H, W) int32 labels (0 = no region).
    """
    h, m = v.shape[0], _FLOOD_OVERLAP_PX
    if h < 8 * m:
        return _flood(v, markers, valid, barrier)
    mid = h // 2
    top_rows, bottom_rows = slice(0, mid + m), slice(mid - m, h)
    top = background(lambda: _flood(v[top_rows], markers[top_rows], valid[top_rows], barrier[top_rows]))
    bottom = _flood(v[bottom_rows], markers[bottom_rows], valid[bottom_rows], barrier[bottom_rows])
    upper = top.result()
    check = slice(m // 2, m + m // 2)  # the middle of the overlap, in the bottom half's rows
    if not np.array_equal(upper[mid - m + check.start:mid - m + check.stop], bottom[check]):
        return _flood(v, markers, valid, barrier)
    return np.concatenate([upper[:mid], bottom[m:]])


def _flood(v: np.ndarray, markers: np.ndarray, valid: np.ndarray, barrier: np.ndarray) -> np.ndarray:
    """:func:`watershed_labels` of one image (or block of rows), with ``cv2.watershed``."""
    # cv2.watershed floods by the largest per-channel difference between 4-neighbours (a gradient
    # of its input), not by the input itself. To flood the edge map, channels 0 and 1 carry ``v``
    # on the two colours of a checkerboard (0 elsewhere), so stepping between neighbours a, b
    # costs max(v_a, v_b): plateaus of high ``v`` are claimed last and from all sides at once.
    # Channel 2 jumps 0 -> 255 at barrier pixels (depth steps, invalid): entering one costs the
    # maximum, so a basin crosses a step only after everything reachable without one is claimed.
    block = ~valid | barrier
    q = v * np.float32(254.0)
    q += np.float32(0.5)
    np.clip(q, 0, 254, out=q)
    v8 = q.astype(np.uint8)  # rounds half up
    v8[block] = 255
    black, white = _checkerboard(v.shape)
    img = cv2.merge([cv2.bitwise_and(v8, black), cv2.bitwise_and(v8, white),
                     np.negative(block.view(np.uint8))])  # True -> 255
    labels = np.array(markers, dtype=np.int32, order="C", copy=True)
    cv2.watershed(img, labels)
    np.maximum(labels, 0, out=labels)
    np.multiply(labels, valid, out=labels)
    return labels


def split_and_filter(labels: np.ndarray, allowed: np.ndarray, pixel_area_m2: np.ndarray,
                     min_area_m2: float) -> np.ndarray:
    """Split basins into 4-connected pieces of allowed pixels; drop pieces below a metric area
    (:func:`basin_pieces`, then :func:`drop_small_pieces`).

    Parameters
    ----------
    labels : (H, W) int32 watershed labels (0 = none).
    allowed : (H, W) bool (valid and not on a depth step).
    pixel_area_m2 : (H, W) float32 metric area of each pixel.
    min_area_m2 : smallest region kept.

    Returns
    -------
    (H, W) int32 labels numbered 1..N (0 = no region).
    """
    return drop_small_pieces(basin_pieces(labels, allowed), pixel_area_m2, min_area_m2)


def basin_pieces(labels: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """(H, W) int32 4-connected pieces (1..K, 0 = none) of the labelled, allowed pixels.

    Watershed basins are separated by boundary pixels, so these pieces are the basins cut along
    every depth step (``allowed``: valid and not on a step).
    """
    keep = np.logical_and(labels > 0, allowed).view(np.uint8)
    return cv2.connectedComponents(keep, connectivity=4, ltype=cv2.CV_32S)[1]


def drop_small_pieces(pieces: np.ndarray, pixel_area_m2: np.ndarray, min_area_m2: float) -> np.ndarray:
    """``pieces`` without those whose pixels' summed ``pixel_area_m2`` is below ``min_area_m2``,
    the others numbered 1..N in order (what :meth:`Regions.from_components` keeps)."""
    n = int(pieces.max(initial=0)) + 1
    area = np.bincount(pieces.ravel(), weights=pixel_area_m2.ravel(), minlength=n)
    ok = area >= min_area_m2
    ok[0] = False
    lut = np.zeros(n, np.int32)
    lut[ok] = np.arange(1, int(ok.sum()) + 1, dtype=np.int32)
    return np.take(lut, pieces)


@hookimpl
def depal_register_stages(registry) -> None:
    registry.add(WatershedEdges)
