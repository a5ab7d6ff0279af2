"""The work area: the part of the view that holds the load, so the stages skip the bare floor.

A pallet fills about half of a depalletizing camera's view; the rest is floor, which the
classifier only recognises as ground and drops. Every per-pixel pass of the segmenter and the
classifier costs in proportion to the pixels it sees, so the engine crops each capture to the
bounding box of what stands above the ground, plus a metric margin of floor (the classifier
still sees the ground beside the load, which is how it tells the floor and the pallet deck
from item tops).

The ground is the lowest large plane in view: a seeded RANSAC plane on an evenly strided
sample of the measured points, fitted again among the points beyond it while more than
``beyond_max_frac`` of the sample lies beyond it (the first plane found may be a layer of the
load); when something lies beyond but too little to fit a plane, there is no ground and no crop
(:func:`ground_plane`). The classifier's own ground rule is the same (the
ground has almost nothing below it), so what the crop leaves out is what the classifier would
call ground: floor at its level with nothing raised on it.

Raised samples are those more than ``min_height_m`` above that plane; an opening on the sample
grid drops isolated ones (noise, stray returns), with unmeasured samples counting as raised for
it (a dark or shiny load seen by a consumer RGB-D camera loses depth in specks all over, which
left no 3x3 block wholly raised and cut such a load out of the crop), and the crop is their
bounding box grown by ``margin_m`` (in pixels at the raised samples' median depth, so more at a
nearer load). No crop
is made when no ground is found, nothing stands on it, or the crop would keep more than
``max_keep_fraction`` of the image.

The floor the crop leaves out still counts where the stages take a statistic of the whole view:
the cropped capture carries its area and normal (``Capture.outside_ground``), which the scene's
"up" direction (``framework.geometry.scene_up``) weighs as the whole view's floor region would.

Frames: camera (metres); the crop is ``(row0, row1, col0, col1)``, half-open, in image pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from framework.geometry import tilt_factor
from framework.plane_fit import fit_plane
from framework.robust import MAD_TO_SIGMA

if TYPE_CHECKING:
    from framework.config import WorkAreaSpec
    from framework.types import Capture

SAMPLE_POINTS = 20_000
"""About this many strided samples of the image decide the ground and the raised area."""
GRID_ALIGN_PX = 8
"""The crop starts on a multiple of this many pixels, so a stage's strided sample of the crop
(every 2nd, 4th or 8th pixel) falls on the same pixels as the same sample of the whole view."""
_RANSAC_ITERATIONS = 100
_RANSAC_POINTS = 3000
"""The RANSAC runs on at most this many of the samples (its least-squares refits on all)."""
_MIN_SAMPLES = 100
"""Fewer measured samples than this (or beyond the plane, to fit it again): no ground."""


def sample_stride(shape: tuple[int, int]) -> int:
    """Stride along both image axes that leaves about :data:`SAMPLE_POINTS` samples."""
    return max(1, int(round(np.sqrt(shape[0] * shape[1] / SAMPLE_POINTS))))


def ground_plane(samples: np.ndarray, tol_m: float, beyond_max_frac: float, seed: int,
                 max_descents: int = 4, grid: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
    """The lowest large plane among ``samples`` ((N, 3) float32 finite camera-frame points).

    A plane is the ground when at most ``beyond_max_frac`` of the samples lie beyond it, farther
    from the camera by ``3 x tol_m`` or 5 robust sigmas of its own inliers' scatter, whichever is
    more (a noisy sensor's floor scatters past 3 x tol_m). With ``grid`` (the (h, w) bool sample
    grid that ``samples`` were taken from, row by row) only samples beyond it with a neighbour on
    the grid that is beyond it too count: a gap shows a patch, a noisy floor's tail single
    samples. With more beyond it, the plane of the points beyond is fitted next; with more beyond
    it than stray returns but too few to fit a plane (a gap or two between the cartons of a layer
    that fills the view), there is no ground: the layer must not pass for the floor, or the
    items level with it would be cropped away.

    Returns ``(normal, offset)`` with ``normal . p + offset`` the height above the plane
    (the normal points towards the camera), or None.
    """
    if len(samples) < _MIN_SAMPLES:
        return None
    candidates = samples
    for _ in range(max_descents + 1):
        fit = fit_plane(candidates, tol_m, _RANSAC_ITERATIONS, _RANSAC_POINTS, len(candidates), seed)
        if fit is None:
            return None
        normal, offset, inliers = fit[0], float(fit[1]), fit[2]
        n32 = normal.astype(np.float32)
        own = candidates[inliers] @ n32 + np.float32(offset)
        sigma = MAD_TO_SIGMA * float(np.median(np.abs(own - np.median(own)))) if own.size else 0.0
        beyond = samples @ n32 + np.float32(offset) < -max(3.0 * tol_m, 5.0 * sigma)
        n_beyond = int(beyond.sum())
        if _patched(beyond, grid) <= beyond_max_frac * len(samples):
            return normal, offset
        if n_beyond < _MIN_SAMPLES:
            return None
        candidates = samples[beyond]
    return None


def _patched(beyond: np.ndarray, grid: np.ndarray | None) -> int:
    """How many of the ``beyond`` samples have a beyond 8-neighbour on the sample ``grid`` (all
    of them without a grid)."""
    if grid is None:
        return int(beyond.sum())
    img = np.zeros(grid.shape, np.uint8)
    img[grid] = beyond
    neighbours = cv2.boxFilter(img, cv2.CV_16U, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    return int(np.count_nonzero(img.astype(bool) & (neighbours >= 2)))


@dataclass(frozen=True)
class WorkArea:
    """Where the stages run, and the ground the crop leaves out."""

    crop: tuple[int, int, int, int]
    """``(row0, row1, col0, col1)``, half-open, in image pixels."""
    ground_normal: np.ndarray
    """(3,) unit normal of the ground plane, towards the camera."""
    outside_ground_m2: float
    """Metric area of the measured floor outside the crop (strided sample, tilt-corrected):
    what the whole view's segmentation would have added to its floor region."""


def work_area(capture: Capture, spec: WorkAreaSpec, seed: int) -> WorkArea | None:
    """The part of ``capture`` to run the stages on, or None for the whole image (see the
    module docstring)."""
    h, w = capture.shape
    s = sample_stride((h, w))
    grid = capture.points[::s, ::s]
    ok = capture.valid_at(np.s_[::s], np.s_[::s])
    samples = np.ascontiguousarray(grid[ok], dtype=np.float32)
    plane = ground_plane(samples, spec.ground_tol_m, spec.beyond_max_frac, seed, grid=ok)
    if plane is None:
        return None
    normal, offset = plane
    with np.errstate(invalid="ignore"):
        height = grid @ normal.astype(np.float32) + np.float32(offset)
    raised = ok & (height > spec.min_height_m)
    # isolated raised samples are noise: a raised sample counts when its 3x3 block of samples is
    # all raised or unmeasured (a dark or shiny load loses depth in specks, which must not erase it)
    block = cv2.morphologyEx((raised | ~ok).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    raised = (block.astype(bool) & raised).astype(np.uint8)
    rows = np.flatnonzero(raised.any(axis=1))
    if not rows.size:
        return None
    cols = np.flatnonzero(raised.any(axis=0))
    z = float(np.median(grid[..., 2][raised.astype(bool)]))
    cam = capture.camera
    f = float(np.sqrt(cam.fx * cam.fy))
    m = int(np.ceil(spec.margin_m * f / z)) + s if z > 0 else max(h, w)
    r0, r1 = max(0, int(rows[0]) * s - m), min(h, int(rows[-1]) * s + 1 + m)
    c0, c1 = max(0, int(cols[0]) * s - m), min(w, int(cols[-1]) * s + 1 + m)
    r0, c0 = r0 - r0 % GRID_ALIGN_PX, c0 - c0 % GRID_ALIGN_PX
    if (r1 - r0) * (c1 - c0) > spec.max_keep_fraction * h * w:
        return None
    # the floor outside: the sampled measured pixels beyond the crop, each standing for s x s pixels
    rr, cc = np.arange(0, h, s)[:, None], np.arange(0, w, s)[None, :]
    out = ok & ~((rr >= r0) & (rr < r1) & (cc >= c0) & (cc < c1))
    outside_m2 = 0.0
    if out.any():
        pts = grid[out].astype(np.float64)
        projected = float(np.sum(pts[:, 2] ** 2)) * s * s / (cam.fx * cam.fy)
        outside_m2 = projected * float(tilt_factor(normal[None, :], pts.mean(axis=0)[None, :])[0])
    return WorkArea((r0, r1, c0, c1), np.asarray(normal, dtype=np.float64), outside_m2)
