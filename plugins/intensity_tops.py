"""Beyond the paper: product tops the depth sensor barely saw (black caps, specular lids, dark
film), found as circles in the intensity image where no surface was classified.

A cap the projector cannot light still shows in the intensity image as a disc with a crisp rim.
Circles are searched (OpenCV's ``HOUGH_GRADIENT_ALT``, which scores how perfect a circle is)
over the pixels left to noise or to no region, with the radius range converted from metres at
the depth of those pixels; a circle is kept when

* it holds enough valid depth pixels of its own (left to noise or no region), at a depth where
  its radius in metres is within the product-top range;
* its disc differs in mean intensity from the ring around it (a rim, not texture);
* it does not lie mostly on support (floor, pallet) or on a product top already found, nor
  centred inside a product top's circle (a paper roll's dark core).

Its valid pixels become a new product-top region; since they are a scattered part of the disc,
its node for the surface graph is the circle's centre (see ``centred_on_circles``).
Frames: pixel coordinates of the capture; depths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from framework.types import Capture

_RING = (1.15, 1.5)  # the ring compared with a disc spans these multiples of its radius
_MAX_TAKEN = 0.3  # a circle on more than this fraction of found product tops or support is skipped
_CANNY_HIGH = 300  # Canny threshold of the circle search (8-bit intensity gradient); 450 halves its time and
# gains 0.5 point on table1 but loses 6 points on the noisier, lower-contrast RGB-D profile


@dataclass(frozen=True)
class IntensityCircleRule:
    """When a circle in the intensity image is a product top."""

    min_radius_m: float
    max_radius_m: float
    min_perfectness: float = 0.8
    """``HOUGH_GRADIENT_ALT`` circle score in (0, 1]."""
    min_contrast: float = 0.05
    """Mean intensity step between the disc and its ring (intensity in [0, 1])."""
    min_valid_frac: float = 0.05
    """Fraction of the disc's pixels that must have depth (and be free)."""


def intensity_circles(capture: Capture, free: np.ndarray, taken: np.ndarray, known: np.ndarray, f: float,
                      rule: IntensityCircleRule, roi: tuple[int, int, int, int] | None = None
                      ) -> list[tuple[float, float, float, np.ndarray]]:
    """Circles of product tops the depth sensor barely saw.

    Parameters
    ----------
    capture : the capture (intensity in [0, 1], points in metres).
    free : (H, W) bool, pixels left to noise or to no region (candidates for a new top).
    taken : (H, W) bool, pixels of support or of product tops already found.
    known : (K, 3) u, v, r_px of product-top circles already found: a circle centred inside one
        (a paper roll's core, a cap's print) is not another top.
    f : focal length in pixels.
    rule : acceptance thresholds.
    roi : optional (u0, v0, u1, v1) image window to search (e.g. the pallet's load).

    Returns
    -------
    [(u, v, r_px, pixels)] with ``pixels`` the flat indices of the circle's free valid pixels.
    """
    valid = capture.valid
    z = capture.points[..., 2]
    zs = z[free & valid]
    if zs.size < 50:
        return []
    z_lo, z_hi = (float(x) for x in np.percentile(zs, [2, 98]))
    h, w = free.shape
    if not (np.isfinite(z_lo) and np.isfinite(z_hi) and z_lo > 0):
        return []
    r_lo = max(3.0, np.floor(rule.min_radius_m * f / z_hi))
    r_hi = min(np.ceil(rule.max_radius_m * f / z_lo), max(h, w) / 2.0)  # radii beyond the image: none
    if not r_hi > r_lo:
        return []
    r_lo, r_hi = int(r_lo), int(r_hi)
    u0, v0, u1, v1 = roi if roi is not None else (0, 0, w, h)
    u0, v0, u1, v1 = max(0, u0 - r_hi), max(0, v0 - r_hi), min(w, u1 + r_hi), min(h, v1 + r_hi)
    window = (slice(v0, v1), slice(u0, u1))
    near_free = cv2.dilate(free[window].astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    image = np.where(near_free, capture.intensity[window], 0.0)
    image8 = np.clip(image * 255.0, 0, 255).astype(np.uint8)
    found = cv2.HoughCircles(cv2.GaussianBlur(image8, (5, 5), 1.0), cv2.HOUGH_GRADIENT_ALT, dp=1.5,
                             minDist=2.0 * r_lo, param1=_CANNY_HIGH, param2=rule.min_perfectness,
                             minRadius=r_lo, maxRadius=r_hi)
    if found is None:
        return []
    found = np.asarray(found).reshape(-1, 3) + np.array([u0, v0, 0.0])
    out = []
    for u, v, r in found:
        box = (max(0, int(u - _RING[1] * r) - 1), max(0, int(v - _RING[1] * r) - 1),
               min(w, int(u + _RING[1] * r) + 2), min(h, int(v + _RING[1] * r) + 2))
        uu, vv = np.meshgrid(np.arange(box[0], box[2]), np.arange(box[1], box[3]))
        d = np.hypot(uu - u, vv - v)
        disc = d <= r
        ring = (d >= _RING[0] * r) & (d <= _RING[1] * r)
        if not disc.any() or not ring.any():
            continue
        if len(known) and (np.hypot(known[:, 0] - u, known[:, 1] - v) < known[:, 2]).any():
            continue
        sl = (slice(box[1], box[3]), slice(box[0], box[2]))
        if taken[sl][disc].mean() > _MAX_TAKEN:
            continue
        own = disc & free[sl] & valid[sl]
        if own.sum() < max(5, rule.min_valid_frac * disc.sum()):
            continue
        depth = float(np.median(z[sl][own]))
        if not rule.min_radius_m <= r * depth / f <= rule.max_radius_m:
            continue
        inten = capture.intensity[sl]
        if abs(float(inten[disc].mean()) - float(inten[ring].mean())) < rule.min_contrast:
            continue
        out.append((float(u), float(v), float(r), (vv[own] * w + uu[own]).astype(np.int64)))
    return out
