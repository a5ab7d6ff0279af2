"""Beyond the paper: product tops the depth sensor barely saw (black caps, specular lids, dark
film), found as circles in the intensity image where no surface was classified.

A cap the projector cannot light still shows in the intensity image as a disc with a crisp rim.
Circles are searched (OpenCV's ``HOUGH_GRADIENT_ALT``, which scores how perfect a circle is)
over the pixels left to noise or to no region, with the radius range converted from metres at
the depth of those pixels; a circle is kept when

* it holds enough valid depth pixels of its own (left to noise or no region), at a depth where
  its radius in metres is within the product-top range;
* its disc differs in mean intensity from the ring around it (a rim, not texture), or, with
  ``edge_band``, its inner disc is brighter than the thin band just outside it (a lid inside its
  darker rim recess among neighbours as bright as itself);
* it does not lie mostly on support (floor, pallet) or on a product top already found, nor
  centred inside a product top's circle (a paper roll's dark core).

With ``fragments`` (product tops found in depth) the circle is searched over them too and takes
in those lying mostly inside it whose own circle is not concentric with it: the pieces of a lid
that depth noise broke up (a consumer RGB-D camera at 1-2 m) become one top. A circle whose disc
is then at least 20% such pieces needs no rim contrast: depth saw a top there.

Its valid pixels become a new product-top region; since they are a scattered part of the disc,
its node for the surface graph is the circle's centre (see ``centred_on_circles``), refined to
the rim's centre in the image (:func:`refined_centre`), so that it does not move with the Hough
accumulator's grid.
Frames: pixel coordinates of the capture; depths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from framework.parallel import shared_map
from framework.types import Capture
from plugins.circle_evidence import unit_circle

_RING = (1.15, 1.5)  # the ring compared with a disc spans these multiples of its radius
_MAX_TAKEN = 0.3  # a circle on more than this fraction of found product tops or support is skipped
_FRAGMENT_INSIDE = 0.7  # a product-top region this much inside a circle (within 1.15 r) is a fragment of it
_EDGE_BAND = (0.85, 1.2)  # inner disc and outer band edge of the rim test, in radii
_CONFIRMED = 0.2  # a circle whose disc is this much absorbed product-top pixels needs no rim contrast
_FRAGMENT_MAX = 0.6  # ... and covering at most this share of the circle's disc (a piece, not a whole top)
_CONCENTRIC = 0.35  # a known circle centred within this many radii of a new one is the same product's top
_ALT_MIN_RADIUS_PX = 7  # HOUGH_GRADIENT_ALT finds few circles of a smaller radius (a lone 4-6 px disc of
# contrast 30-100 on a blurred 8-bit image: none; 7 px: found): there, classic Hough proposes and the rim decides
_SMALL_MIN_AGREEMENT = 0.95  # the small band's rim_agreement default (``IntensityCircleRule.small_min_agreement``):
# a cap's rim gives 0.98-1.0 (640x480 at 1.5 m), texture, carton seams and roll cores up to 0.97 (640x512 at 2.8 m)
_SMALL_MIN_VOTES = 0.5  # share of the smallest circle's circumference whose edge pixels must vote for a centre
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
    edge_band: bool = False
    """Also accept a disc brighter than the thin band just outside it (see :func:`_is_rim`)."""
    min_valid_frac: float = 0.05
    """Fraction of the disc's pixels that must have depth (and be free)."""
    refine_centres: bool = False
    """Move each accepted circle's centre to its rim's centre in the image (:func:`refined_centre`)."""
    small_min_agreement: float = _SMALL_MIN_AGREEMENT
    """:func:`rim_agreement` a circle under :data:`_ALT_MIN_RADIUS_PX` needs (:func:`small_circles`;
    above 1: no such circles)."""


def intensity_circles(capture: Capture, free: np.ndarray, taken: np.ndarray, known: np.ndarray, f: float,
                      rule: IntensityCircleRule, roi: tuple[int, int, int, int] | None = None,
                      fragments: np.ndarray | None = None) -> list[tuple[float, float, float, np.ndarray]]:
    """Circles of product tops the depth sensor barely saw: :func:`search_circles` over the free
    pixels (and the fragments), then :func:`accept_circles`.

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
    fragments : optional (H, W) int region ids (0 elsewhere) of product tops found in depth that a
        circle may absorb: the circle is searched over them too, and a region lying mostly inside
        a circle (:data:`_FRAGMENT_INSIDE`) whose own circle, if any, is not concentric with it is
        a fragment of that top (a lid the depth noise broke up); its pixels join the circle's.

    Returns
    -------
    [(u, v, r_px, pixels)] with ``pixels`` the flat indices of the circle's free valid pixels.
    """
    searched = free if fragments is None else free | (fragments > 0)
    found = search_circles(capture, searched, f, rule, roi)
    return accept_circles(capture, found, free, taken, known, f, rule, fragments)


@dataclass(frozen=True)
class CircleSearch:
    """One Hough search's input: the blurred 8-bit window of the intensity image (blank away from
    the searched pixels), its top-left pixel and the radius range in pixels. Two searches with
    equal inputs find the same circles (:meth:`same_input`), so one started early can be reused."""

    image8: np.ndarray
    origin: tuple[int, int]
    radius_px: tuple[int, int]
    min_perfectness: float
    small_min_agreement: float = _SMALL_MIN_AGREEMENT

    def same_input(self, other: CircleSearch | None) -> bool:
        return (other is not None and self.origin == other.origin and self.radius_px == other.radius_px
                and self.min_perfectness == other.min_perfectness
                and self.small_min_agreement == other.small_min_agreement and np.array_equal(self.image8, other.image8))

    def run(self) -> np.ndarray:
        """(K, 3) u, v, r_px of the circles found, image pixels: OpenCV's ``HOUGH_GRADIENT_ALT``
        over the whole radius range, then, below :data:`_ALT_MIN_RADIUS_PX` (where that detector
        finds few circles or none), :func:`small_circles` that overlap none of them (tops do not
        overlap: a small circle on a lid is its tab, print or recessed panel)."""
        r_lo, r_hi = self.radius_px
        found = cv2.HoughCircles(self.image8, cv2.HOUGH_GRADIENT_ALT, dp=1.5, minDist=2.0 * r_lo,
                                 param1=_CANNY_HIGH, param2=self.min_perfectness, minRadius=r_lo, maxRadius=r_hi)
        large = np.zeros((0, 3)) if found is None else np.asarray(found, np.float64).reshape(-1, 3)
        small = small_circles(self.image8, (r_lo, min(r_hi, _ALT_MIN_RADIUS_PX - 1)), self.small_min_agreement) \
            if r_lo < _ALT_MIN_RADIUS_PX and self.small_min_agreement <= 1.0 else np.zeros((0, 3))
        if len(small) and len(large):
            d = np.hypot(small[:, None, 0] - large[None, :, 0], small[:, None, 1] - large[None, :, 1])
            small = small[~(d < large[None, :, 2] + small[:, None, 2]).any(axis=1)]
        return np.vstack([large, small]) + np.array([*self.origin, 0.0])


def small_circles(image8: np.ndarray, radius_px: tuple[int, int], min_agreement: float) -> np.ndarray:
    """(K, 3) u, v, r_px of circles of ``radius_px`` (inclusive) in a blurred 8-bit image, for
    the radii ``HOUGH_GRADIENT_ALT`` is blind to.

    OpenCV's classic ``HOUGH_GRADIENT`` proposes centres whose edge pixels cover at least
    :data:`_SMALL_MIN_VOTES` of the smallest circle's circumference (its Canny thresholds match
    the ALT search's: Sobel gradients are a quarter of Scharr's); it has no score of how perfect
    a circle is, so a proposal is kept when the intensity gradient across its circle points the
    same way (disc brighter, or darker, than around it) at ``min_agreement`` of
    :func:`plugins.circle_evidence.unit_circle`'s points, as a rim's does and texture's does not."""
    r_lo, r_hi = radius_px
    if r_hi < r_lo:
        return np.zeros((0, 3))
    votes = max(6, int(round(_SMALL_MIN_VOTES * 2.0 * np.pi * r_lo)))
    found = cv2.HoughCircles(image8, cv2.HOUGH_GRADIENT, dp=1, minDist=2.0 * r_lo, param1=_CANNY_HIGH / 4.0,
                             param2=votes, minRadius=r_lo, maxRadius=r_hi)
    if found is None:
        return np.zeros((0, 3))
    found = np.asarray(found, np.float64).reshape(-1, 3)
    return found[rim_agreement(image8, found) >= min_agreement]


def rim_agreement(image: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """(K,) for each circle (u, v, r_px) how radially the intensity gradient (Scharr, bilinear)
    crosses it at :func:`plugins.circle_evidence.unit_circle`'s points, all one way: the absolute
    sum of the gradients' radial components over the sum of their magnitudes (1 for a disc's rim,
    near 0 for texture or for a circle that crosses no edge)."""
    if not len(circles):
        return np.zeros(0)
    img = np.asarray(image, np.float32)
    gx = cv2.Scharr(img, cv2.CV_32F, 1, 0)
    gy = cv2.Scharr(img, cv2.CV_32F, 0, 1)
    cos_t, sin_t = unit_circle()
    mx = (circles[:, 0:1] + circles[:, 2:3] * cos_t).astype(np.float32)
    my = (circles[:, 1:2] + circles[:, 2:3] * sin_t).astype(np.float32)
    sx = cv2.remap(gx, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    sy = cv2.remap(gy, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    magnitude = np.hypot(sx, sy).sum(axis=1)
    radial = np.abs((sx * cos_t + sy * sin_t).sum(axis=1))
    return np.divide(radial, magnitude, out=np.zeros(len(circles)), where=magnitude > 0)


def circle_search(capture: Capture, searched: np.ndarray, f: float, rule: IntensityCircleRule,
                  roi: tuple[int, int, int, int] | None = None) -> CircleSearch | None:
    """The search for circles in the intensity image over the pixels ``searched`` (and one pixel
    around them; the rest is blanked), within ``roi`` grown by the largest radius. The radius
    range is ``rule``'s, converted to pixels at the 2nd and 98th percentile depths of the searched
    valid pixels; None when there are fewer than 50 of them or the range is empty."""
    zs = capture.points[..., 2][searched & capture.valid]
    if zs.size < 50:
        return None
    z_lo, z_hi = (float(x) for x in np.percentile(zs, [2, 98]))
    h, w = searched.shape
    if not (np.isfinite(z_lo) and np.isfinite(z_hi) and z_lo > 0):
        return None
    r_lo = max(3.0, np.floor(rule.min_radius_m * f / z_hi))
    r_hi = min(np.ceil(rule.max_radius_m * f / z_lo), max(h, w) / 2.0)  # radii beyond the image: none
    if not r_hi > r_lo:
        return None
    r_lo, r_hi = int(r_lo), int(r_hi)
    u0, v0, u1, v1 = roi if roi is not None else (0, 0, w, h)
    u0, v0, u1, v1 = max(0, u0 - r_hi), max(0, v0 - r_hi), min(w, u1 + r_hi), min(h, v1 + r_hi)
    window = (slice(v0, v1), slice(u0, u1))
    near = cv2.dilate(searched[window].astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    image = np.where(near, capture.intensity[window], 0.0)
    image8 = cv2.GaussianBlur(np.clip(image * 255.0, 0, 255).astype(np.uint8), (5, 5), 1.0)
    return CircleSearch(image8, (u0, v0), (r_lo, r_hi), float(rule.min_perfectness), float(rule.small_min_agreement))


def search_circles(capture: Capture, searched: np.ndarray, f: float, rule: IntensityCircleRule,
                   roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """(K, 3) u, v, r_px of the circles :func:`circle_search` finds."""
    search = circle_search(capture, searched, f, rule, roi)
    return np.zeros((0, 3)) if search is None else search.run()


def accept_circles(capture: Capture, found: np.ndarray, free: np.ndarray, taken: np.ndarray, known: np.ndarray,
                   f: float, rule: IntensityCircleRule, fragments: np.ndarray | None = None
                   ) -> list[tuple[float, float, float, np.ndarray]]:
    """The circles ``found`` ((K, 3) u, v, r_px, from :func:`search_circles`) that are product
    tops; parameters and result as :func:`intensity_circles`."""
    valid = capture.valid
    z = capture.points[..., 2]
    h, w = free.shape
    if fragments is not None:  # pixel count per fragment id (ids > 0; counting only their pixels is 3x faster)
        flat_frag = fragments.ravel()
        frag_sizes = np.bincount(flat_frag[flat_frag > 0])
    else:
        frag_sizes = None
    out = []
    for u, v, r in found:
        if len(known):  # (first: it needs no pixels)
            dist = np.hypot(known[:, 0] - u, known[:, 1] - v)
            inside_known = dist < known[:, 2]
            if fragments is None and inside_known.any():
                continue
            if fragments is not None and ((dist < _CONCENTRIC * r) | (inside_known & (known[:, 2] >= r))).any():
                continue  # the top is known (or this is a print inside a larger known top)
        box = (max(0, int(u - _RING[1] * r) - 1), max(0, int(v - _RING[1] * r) - 1),
               min(w, int(u + _RING[1] * r) + 2), min(h, int(v + _RING[1] * r) + 2))
        uu, vv = np.meshgrid(np.arange(box[0], box[2]), np.arange(box[1], box[3]))
        d = np.hypot(uu - u, vv - v)
        disc = d <= r
        ring = (d >= _RING[0] * r) & (d <= _RING[1] * r)
        if not disc.any() or not ring.any():
            continue
        sl = (slice(box[1], box[3]), slice(box[0], box[2]))
        absorbed = _absorbed(fragments[sl], d, r, frag_sizes) if fragments is not None else None
        taken_here = taken[sl] if absorbed is None else taken[sl] & ~absorbed
        if taken_here[disc].mean() > _MAX_TAKEN:
            continue
        own = disc & free[sl] & valid[sl]
        if absorbed is not None:
            own |= absorbed
        if own.sum() < max(5, rule.min_valid_frac * disc.sum()):
            continue
        depth = float(np.median(z[sl][own]))
        if not rule.min_radius_m <= r * depth / f <= rule.max_radius_m:
            continue
        inten = capture.intensity[sl]
        confirmed = absorbed is not None and absorbed[disc].mean() >= _CONFIRMED  # depth saw a top here
        if not confirmed and not _is_rim(inten, d, r, disc, ring, rule):
            continue
        out.append((float(u), float(v), float(r), (vv[own] * w + uu[own]).astype(np.int64)))
    if not rule.refine_centres:
        return out
    # (pure per circle: both threads refine)
    centres = shared_map(lambda c: refined_centre(capture.intensity, c[0], c[1], c[2]), out)
    return [(cu, cv_, r, pix) for (cu, cv_), (_, _, r, pix) in zip(centres, out, strict=True)]


_REFINE_SPAN_PX = 1.5  # the centre is searched this far around the Hough centre ...
_REFINE_STEP_PX = 0.25  # ... on a grid of this step, fixed in the image (not in the search window)
_REFINE_RADIUS_PX = 2.0  # ... with the radius within this of the Hough radius (the strongest rim)


def refined_centre(intensity: np.ndarray, u: float, v: float, r: float) -> tuple[float, float]:
    """The centre, within :data:`_REFINE_SPAN_PX` of ``(u, v)``, of the circle (radius within
    :data:`_REFINE_RADIUS_PX` of ``r``) along which the intensity changes most strongly across
    the circle (the mean radial component of the Scharr gradient at the 72 points of
    :func:`plugins.circle_evidence.unit_circle`, bilinear), on a
    grid of image coordinates in steps of :data:`_REFINE_STEP_PX`.

    The Hough accumulator's cells are 1.5 px, anchored at the search window's corner, so its
    centres move by up to a pixel with the window; the pack cuts read millimetre gaps from these
    centres. The refined centre depends on the image, not on the window: two Hough centres of
    one lid within the span of each other give the same refined centre when the best one lies
    within both spans."""
    h, w = intensity.shape
    span, step = _REFINE_SPAN_PX, _REFINE_STEP_PX
    pad = int(np.ceil(r + span)) + 3
    u0, v0 = max(0, int(np.floor(u)) - pad), max(0, int(np.floor(v)) - pad)
    u1, v1 = min(w, int(np.floor(u)) + pad + 2), min(h, int(np.floor(v)) + pad + 2)
    crop = np.ascontiguousarray(intensity[v0:v1, u0:u1], dtype=np.float32)
    if crop.shape[0] < 3 or crop.shape[1] < 3:
        return u, v
    gx = cv2.Scharr(crop, cv2.CV_32F, 1, 0)
    gy = cv2.Scharr(crop, cv2.CV_32F, 0, 1)
    cu = np.arange(np.ceil((u - span) / step), np.floor((u + span) / step) + 1) * step
    cvv = np.arange(np.ceil((v - span) / step), np.floor((v + span) / step) + 1) * step
    cos_t, sin_t = unit_circle()
    radii = r + np.arange(-_REFINE_RADIUS_PX, _REFINE_RADIUS_PX + 1e-9, 2 * step)
    radii = radii[radii >= 2.0]
    # (radius, row, column, angle)
    xs = (cu[None, None, :, None] + radii[:, None, None, None] * cos_t - u0) + np.zeros((1, len(cvv), 1, 1))
    ys = (cvv[None, :, None, None] + radii[:, None, None, None] * sin_t - v0) + np.zeros((1, 1, len(cu), 1))
    shape = xs.shape
    mx = xs.reshape(-1, len(cos_t)).astype(np.float32)  # (a remap map is under 32767 wide and high)
    my = ys.reshape(-1, len(cos_t)).astype(np.float32)
    sx = cv2.remap(gx, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0).reshape(shape)
    sy = cv2.remap(gy, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0).reshape(shape)
    score = np.abs(sx * cos_t + sy * sin_t).mean(axis=3)
    _, i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(cu[j]), float(cvv[i])


def _is_rim(inten: np.ndarray, dist: np.ndarray, r: float, disc: np.ndarray, ring: np.ndarray,
            rule: IntensityCircleRule) -> bool:
    """Whether a circle's intensity shows a product's rim, not texture: its disc differs from the
    ring around it by ``rule.min_contrast``, or (``rule.edge_band``) the inner disc is that much
    brighter than the thin band just outside the circle (a lid inside its darker rim recess,
    between neighbours as bright as itself)."""
    if abs(float(inten[disc].mean()) - float(inten[ring].mean())) >= rule.min_contrast:
        return True
    if not rule.edge_band:
        return False
    inner, band = dist <= _EDGE_BAND[0] * r, (dist >= r) & (dist <= _EDGE_BAND[1] * r)
    if not (inner.any() and band.any()):
        return False
    return float(inten[inner].mean()) - float(inten[band].mean()) >= rule.min_contrast


def _absorbed(fragments: np.ndarray, dist: np.ndarray, r: float, sizes: np.ndarray) -> np.ndarray:
    """(h, w) bool over a circle's box: pixels of the fragment regions lying mostly inside it.

    ``fragments`` are the box's region ids (0: none), ``dist`` the pixels' distance from the
    circle's centre, ``sizes`` every region's pixel count over the whole image."""
    ids, inside = np.unique(fragments[(dist <= _RING[0] * r) & (fragments > 0)], return_counts=True)
    keep = ids[(inside >= _FRAGMENT_INSIDE * sizes[ids]) & (sizes[ids] <= _FRAGMENT_MAX * np.pi * r * r)]
    return np.isin(fragments, keep) if keep.size else np.zeros(fragments.shape, dtype=bool)
