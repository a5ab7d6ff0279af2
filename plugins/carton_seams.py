"""Beyond the paper: split a box surface that is really several identical cartons pressed
together (no gap, so no depth edge and often no luminance edge between them).

Two cues, both in pixels of the capture but with metric part lengths:

* **seams**: a line crossing the surface side to side at an equal fraction of its length, made of
  luminance steps or depth dropouts (the sensor loses a thin gap between cartons);
* **repeated print** (optional): the surface's high-passed intensity repeats with the period of
  an equal split (identical cartons carry identical print; a plain carton's texture is noise and
  does not correlate).

Frames: pixel coordinates ``(u, v)`` of the capture; ``pix`` are flat indices ``v * width + u``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from framework.robust import sorted_row_medians
from framework.types import Capture, Regions

_SCHARR_STEP = 32.0  # Scharr 3x3 response to a unit intensity step per pixel
_TURN_STEP_DEG = 0.25  # angular step of the seam search
_CUT_WINDOW = 0.05  # a cut is searched within this fraction of the length around its position
_SEAM_PROMINENCE = 0.3  # a seam band's evidence exceeds the median of its search window by this
_REPEAT_MARGIN = 0.06  # the print of a part is compared without this fraction at each border
_REPEAT_SHIFT = 0.05  # parts may be offset by this fraction of their length (gaps, misalignment)
_HIGHPASS_M = 0.01  # print is compared after removing shading smoother than this (metres)
_ROUND_MAGIC = np.float64(2.0**52)  # from here on float64 has no fraction bits
_ROUND_MAGIC_BITS = _ROUND_MAGIC.view(np.int64)


@dataclass(frozen=True)
class SeamRule:
    """When a box surface is split (see :class:`plugins.area_circle.AreaCircle.Params`)."""

    min_span: float
    """Fraction of a seam line that must show evidence."""
    contrast: float
    """Intensity step (intensity in [0, 1]) that makes a seam pixel."""
    min_side_m: float
    """Each part is at least this long."""
    max_parts: int = 6
    """Most equal parts of one split."""
    max_turn_deg: float = 1.5
    """Seams are searched turned by up to this angle from the surface's rectangle axes."""
    max_part_difference: float = 1.0
    """Largest difference of the parts' mean intensities, as a fraction of the brightest part's
    (identical cartons look alike); 1 disables the check."""
    repeat_min_ncc: float = 0.0
    """Normalised cross-correlation of every part's print with the first one's that splits a
    surface without a seam; 0 disables the repeated-print cue."""
    flap_seams: bool = False
    """A seam along the middle of the surface's longer side is where a regular slotted carton's
    flaps meet (often taped): a split into two there needs each half's own flap seam too, i.e.
    seams at a quarter and three quarters as well (two cartons side by side)."""


@dataclass(frozen=True)
class _Surface:
    """One surface's pixels in its bounding crop, with the minimum-area rectangle of its
    hole-filled mask (crop pixel coordinates)."""

    uu: np.ndarray
    vv: np.ndarray
    fu: np.ndarray
    fv: np.ndarray
    a0: int
    b0: int
    a1: int
    b1: int
    centre: tuple[float, float]
    extents: tuple[float, float]
    angle_rad: float

    def axis(self, which: int, turn_rad: float = 0.0) -> np.ndarray:
        a = self.angle_rad + which * np.pi / 2 + turn_rad
        return np.array([np.cos(a), np.sin(a)])

    def positions(self, axis: np.ndarray) -> np.ndarray:
        """(P,) position of every surface pixel along ``axis``, pixels from the rectangle centre."""
        return (self.uu - self.a0 - self.centre[0]) * axis[0] + (self.vv - self.b0 - self.centre[1]) * axis[1]


def split_at_seams(capture: Capture, regions: Regions, rid: int, rule: SeamRule,
                   f: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Split a box region again and again (a 2x2 block of cartons is split along both axes):
    ``(pixels, part)`` with the region's flat pixel indices and part 1..k per pixel (0 on a
    seam), or None when it is one carton. ``f`` is the focal length in pixels."""
    pix = regions.pixels(rid)
    z = float(regions.centroid[regions.index_of[rid], 2])
    if pix.size < 100 or not z > 0:
        return None
    part = split_pixels(capture, regions.labels.shape, pix, f / z, rule)
    return None if part is None else (pix, part)


def split_pixels(capture: Capture, shape: tuple[int, int], pix: np.ndarray, px_per_m: float,
                 rule: SeamRule) -> np.ndarray | None:
    """:func:`split_at_seams` of the surface ``pix`` (flat indices in an image of ``shape``) at
    ``px_per_m`` pixels per metre: part 1..k per pixel (0 on a seam), or None when it is one part."""
    part = np.ones(pix.size, np.int64)
    todo, n_parts = [1], 1
    while todo:
        k = todo.pop()
        sel = np.nonzero(part == k)[0]
        sub = split_once(capture, shape, pix[sel], px_per_m, rule)
        if sub is None:
            continue
        n_new = int(sub.max())
        part[sel] = np.where(sub == 1, k, np.where(sub > 1, sub + n_parts - 1, 0))
        todo.extend([k, *range(n_parts + 1, n_parts + n_new)])
        n_parts += n_new - 1
    return part if n_parts > 1 else None


def split_once(capture: Capture, shape: tuple[int, int], pix: np.ndarray, px_per_m: float,
               rule: SeamRule) -> np.ndarray | None:
    """Split the surface ``pix`` (flat indices) once into ``k`` equal parts, at seams or else at
    repeated print: part 1..k per pixel (0 on a seam), or None."""
    surface = _surface(shape, pix)
    if surface is None:
        return None
    min_side_px = rule.min_side_m * px_per_m
    if max(surface.extents) / 2 < min_side_px:
        return None
    accept = None
    if rule.max_part_difference < 1.0:
        values = capture.intensity.reshape(-1)[pix]

        def accept(axis: np.ndarray, cuts: np.ndarray) -> bool:
            return parts_look_alike(values, _parts(surface, axis, cuts), rule.max_part_difference)

    found = seam_cuts(capture, surface, min_side_px, rule, accept)
    if found is None and rule.repeat_min_ncc > 0:
        found = repeat_cuts(capture, surface, min_side_px, px_per_m, rule)
    if found is None:
        return None
    return _parts(surface, *found)


def _parts(surface: _Surface, axis: np.ndarray, cuts: np.ndarray) -> np.ndarray:
    """Part 1..k per surface pixel for the cuts along ``axis`` (0 on a seam)."""
    t = surface.positions(axis)
    cuts = np.sort(cuts)
    after = np.searchsorted(cuts, t, side="right")  # cuts[after - 1] <= t < cuts[after]
    part = after + 1
    # the seam pixels (within half a pixel of a cut: the cut at or below t, or the next) belong to no part
    below = np.take(cuts, np.maximum(after - 1, 0)) if len(cuts) else np.full(t.shape, np.inf)
    above = np.take(cuts, np.minimum(after, len(cuts) - 1)) if len(cuts) else np.full(t.shape, np.inf)
    part[(np.abs(t - below) < 0.5) | (np.abs(t - above) < 0.5)] = 0
    return part.astype(np.int64, copy=False)


def parts_look_alike(intensity: np.ndarray, part: np.ndarray, max_difference: float) -> bool:
    """Whether the parts of a split have the same mean intensity within ``max_difference`` of
    the brightest part's (identical cartons carry the same print, so the same mean however it is
    laid out; a carton whose print changes at its middle does not split into two of them).

    Parameters
    ----------
    intensity : (P,) intensity of the surface's pixels; part : (P,) part 1..k (0 = seam).
    """
    k = int(part.max())
    count = np.bincount(part, minlength=k + 1)[1:]
    total = np.bincount(part, weights=intensity, minlength=k + 1)[1:]
    means = total[count > 0] / count[count > 0]
    if means.size < 2:
        return True
    top = float(means.max())
    return top <= 0 or (top - float(means.min())) <= max_difference * top


def _surface(shape: tuple[int, int], pix: np.ndarray) -> _Surface | None:
    if pix.size < 100:
        return None
    h, w = shape
    vv, uu = np.divmod(pix, w)
    a0, b0 = max(0, int(uu.min()) - 2), max(0, int(vv.min()) - 2)
    a1, b1 = min(w, int(uu.max()) + 3), min(h, int(vv.max()) + 3)
    mask = np.zeros((b1 - b0, a1 - a0), np.uint8)
    mask[vv - b0, uu - a0] = 1
    filled = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    fv, fu = np.nonzero(filled)
    contours, _ = cv2.findContours(filled, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    (cx, cy), (ra, rb), ang = cv2.minAreaRect(np.concatenate(contours).reshape(-1, 2).astype(np.float32))
    return _Surface(uu, vv, fu, fv, a0, b0, a1, b1, (cx, cy), (ra, rb), float(np.radians(ang)))


def seam_cuts(capture: Capture, s: _Surface, min_side_px: float, rule: SeamRule,
              accept: Callable[[np.ndarray, np.ndarray], bool] | None = None
              ) -> tuple[np.ndarray, np.ndarray] | None:
    """``(axis, cuts)`` of the seams that split ``s`` into the most equal parts, with cuts as
    positions along ``axis`` from the rectangle centre (pixels), or None.

    A seam is a 1-pixel band across the hole-filled surface, perpendicular to one of its
    rectangle's axes turned by up to ``max_turn_deg`` (cartons are not perfectly aligned with
    their union), in which at least ``min_span`` of the pixels show a luminance step of
    ``contrast`` or a depth dropout within one pixel; a band only counts where the surface is at
    least half its widest, and that stands out from the bands around it (dense print shows
    evidence everywhere). ``accept(axis, cuts)``, when given, may veto a candidate (parts that do
    not look alike); that turn then tries fewer parts. With ``rule.flap_seams``, a split in two
    across the shorter side also needs seams at its quarters (each carton's own flap seam)."""
    crop = np.ascontiguousarray(capture.intensity[s.b0:s.b1, s.a0:s.a1], dtype=np.float32)
    gx = cv2.Scharr(crop, cv2.CV_32F, 1, 0)
    gy = cv2.Scharr(crop, cv2.CV_32F, 0, 1)
    evidence = (cv2.magnitude(gx, gy) >= rule.contrast * _SCHARR_STEP) | ~capture.valid[s.b0:s.b1, s.a0:s.a1]
    evidence = cv2.dilate(evidence.astype(np.uint8), np.ones((3, 3), np.uint8))[s.fv, s.fu]
    seam_px = np.flatnonzero(evidence)
    best: tuple[int, float, np.ndarray, np.ndarray] | None = None  # (k, weakest seam, axis, cuts)
    turns = np.radians(np.arange(-rule.max_turn_deg, rule.max_turn_deg + 1e-9, _TURN_STEP_DEG))
    du, dv = s.fu - s.centre[0], s.fv - s.centre[1]
    for which, extent in enumerate(s.extents):
        k_max = int(min(rule.max_parts, extent // max(min_side_px, 1e-9)))  # tiny sides: max_parts
        if k_max < 2 or (best is not None and k_max < best[0]):
            continue  # (no split of this axis could beat the one found)
        # row r holds the band profile of the axis turned by turns[r]
        axes = np.array([s.axis(which, turn) for turn in turns])
        count, seam, t0, size = band_profiles(du, dv, axes, seam_px)
        frac = seam / np.maximum(count, 1)
        frac[count < 0.5 * count.max(axis=1, keepdims=True)] = 0.0
        found = {k: _equal_cuts_all(frac, size, k, extent, -t0, rule.min_span) for k in range(2, k_max + 1)}
        # a lone seam at the middle of the longer side may be one carton's flap seam (see flap_seams)
        flaps = (_equal_cuts_all(frac, size, 4, extent, -t0, rule.min_span)[0]
                 if rule.flap_seams and extent < max(s.extents) else None)
        for r, turn in enumerate(turns):  # the order of the turn-by-turn search: same choice
            for k in range(k_max, 1, -1):
                if best is not None and k < best[0]:
                    break
                cuts, weakest = found[k]
                if k == 2 and flaps is not None and flaps[r] is None:
                    continue  # one carton's flap seam, not two cartons
                if cuts[r] is not None:
                    if best is None or k > best[0] or weakest[r] > best[1]:
                        candidate = (k, float(weakest[r]), s.axis(which, turn), cuts[r].astype(np.float64) + t0[r])
                        if accept is not None and not accept(candidate[2], candidate[3]):
                            continue
                        best = candidate
                    break
    return None if best is None else (best[2], best[3])


_ROWWISE_MIN_PIXELS = 20000
"""From this many surface pixels on, :func:`band_profiles` bins one turn at a time (its arrays
then stay in cache); below, all turns at once (fewer calls)."""


def band_profiles(du: np.ndarray, dv: np.ndarray, axes: np.ndarray, seam_px: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Band profiles of a surface along each of ``axes`` (R, 2): ``(count, seam, t0, size)``.

    Pixel ``p`` at offsets ``(du[p], dv[p])`` from the rectangle centre falls in bin
    ``round(t - t0[r])`` of row ``r``, ``t = du * axes[r, 0] + dv * axes[r, 1]`` and ``t0[r]`` its
    minimum; ``count`` (R, W) counts the surface's pixels per bin, ``seam`` (R, W) those among
    ``seam_px`` (indices into ``du``), ``size`` (R,) the bins each row uses (W their maximum).
    The same float64 operations either way, so one turn at a time gives the same numbers."""
    n_rows = len(axes)
    if du.size < _ROWWISE_MIN_PIXELS:
        t = np.multiply(du[None, :], axes[:, :1])
        t += np.multiply(dv[None, :], axes[:, 1:])
        t0 = t.min(axis=1)
        bins = _round_in_place(np.subtract(t, t0[:, None], out=t))  # round(t - t0)
        size = bins.max(axis=1) + 1
        width = int(size.max())
        bins += (np.arange(n_rows) * width)[:, None]
        count = np.bincount(bins.ravel(), minlength=n_rows * width).reshape(n_rows, width)
        seam = np.bincount(bins[:, seam_px].ravel(), minlength=n_rows * width).reshape(n_rows, width)
        return count, seam, t0, size
    t = np.empty(du.size)
    scratch = np.empty(du.size)
    t0 = np.empty(n_rows)
    rows_count: list[np.ndarray] = []
    rows_seam: list[np.ndarray] = []
    for r in range(n_rows):
        np.multiply(du, axes[r, 0], out=t)
        t += np.multiply(dv, axes[r, 1], out=scratch)
        t0[r] = t.min()
        bins = _round_in_place(np.subtract(t, t0[r], out=t))
        rows_count.append(np.bincount(bins))
        rows_seam.append(np.bincount(bins[seam_px], minlength=len(rows_count[-1])))
    size = np.array([len(c) for c in rows_count], dtype=np.int64)
    width = int(size.max())
    count = np.zeros((n_rows, width), dtype=np.int64)
    seam = np.zeros((n_rows, width), dtype=np.int64)
    for r in range(n_rows):
        count[r, :size[r]] = rows_count[r]
        seam[r, :size[r]] = rows_seam[r]
    return count, seam, t0, size


def _equal_cuts_all(frac: np.ndarray, size: np.ndarray, k: int, extent: float, centre_bin: np.ndarray,
                    min_span: float) -> tuple[list[np.ndarray | None], np.ndarray]:
    """Per row of ``frac`` (band profiles of ``size[r]`` bins, centre bin ``centre_bin[r]``, one
    row per turn), the bins of the strongest band near each of the ``k - 1`` equal-split
    positions, or None when one is weaker than ``min_span`` or does not stand out from its
    window by ``_SEAM_PROMINENCE`` over the window's median (dense print); and the weakest cut's
    evidence per row."""
    rows = np.arange(frac.shape[0])
    j = np.arange(1, k, dtype=np.float64)
    centre = centre_bin[:, None] + (j[None, :] / k - 0.5) * extent  # (R, k - 1): every cut of every row
    lo = np.maximum(0, np.floor(centre - _CUT_WINDOW * extent)).astype(np.int64)
    hi = np.minimum(size[:, None], np.ceil(centre + _CUT_WINDOW * extent) + 1).astype(np.int64)
    n = hi - lo
    span = max(1, int(n.max()))
    idx = lo[:, :, None] + np.arange(span)[None, None, :]
    inside = np.arange(span)[None, None, :] < n[:, :, None]
    window = frac[rows[:, None, None], np.minimum(idx, frac.shape[1] - 1)]
    cut = lo + np.where(inside, window, -np.inf).argmax(axis=2)
    median = _row_medians(window.reshape(-1, span), np.maximum(n, 1).reshape(-1)).reshape(n.shape)
    value = frac[rows[:, None], np.minimum(cut, frac.shape[1] - 1)]
    ok = (n > 0).all(axis=1) & ~((value < min_span) | (value < median + _SEAM_PROMINENCE)).any(axis=1)
    weakest = value.min(axis=1)
    return [cut[r] if ok[r] else None for r in rows.tolist()], weakest


def _row_medians(values: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``np.median`` of the first ``n[r]`` (>= 1) entries of each row of ``values`` (R, S), exactly
    (the middle value, or the mean of the middle two)."""
    first = np.arange(values.shape[1])[None, :] < n[:, None]
    return sorted_row_medians(np.sort(np.where(first, values, np.inf), axis=1), n)


def _round_in_place(x: np.ndarray) -> np.ndarray:
    """``np.rint(x).astype(np.int64)`` of a (P,) float64 array with ``0 <= x < 2**52``, twice as
    fast: adding 2^52 rounds ``x`` half to even (the sum has no fraction bits) and leaves the
    integer in the low bits, so the sum's bits minus 2^52's are it. Overwrites ``x``; returns an
    int64 view of it."""
    np.add(x, _ROUND_MAGIC, out=x)
    bins = x.view(np.int64)
    np.subtract(bins, _ROUND_MAGIC_BITS, out=bins)
    return bins


def repeat_cuts(capture: Capture, s: _Surface, min_side_px: float, px_per_m: float,
                rule: SeamRule) -> tuple[np.ndarray, np.ndarray] | None:
    """``(axis, cuts)`` of the most equal parts whose print all match the first part's, or None.

    The surface is resampled onto its rectangle (so each part is an upright patch), shading
    smoother than ``_HIGHPASS_M`` is removed, and each part's interior is searched for the first
    part's interior within ``_REPEAT_SHIFT`` of its length (normalised cross-correlation)."""
    (cx, cy), (ra, rb) = s.centre, s.extents
    width, height = int(round(ra)), int(round(rb))
    if width < 8 or height < 8:
        return None
    c, sn = np.cos(s.angle_rad), np.sin(s.angle_rad)
    to_crop = np.array([[c, -sn, cx - c * width / 2 + sn * height / 2],
                        [sn, c, cy - sn * width / 2 - c * height / 2]], np.float64)
    crop = np.ascontiguousarray(capture.intensity[s.b0:s.b1, s.a0:s.a1], dtype=np.float32)
    mask = np.zeros(crop.shape, np.float32)
    mask[s.vv - s.b0, s.uu - s.a0] = 1.0
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    patch = cv2.warpAffine(crop, to_crop, (width, height), flags=flags)
    weight = cv2.warpAffine(mask, to_crop, (width, height), flags=flags)
    sigma = max(1.0, _HIGHPASS_M * px_per_m)
    smooth = cv2.GaussianBlur(patch * weight, (0, 0), sigma) / np.maximum(cv2.GaussianBlur(weight, (0, 0), sigma), 1e-6)
    highpass = np.where(weight > 0.5, patch - smooth, 0.0).astype(np.float32)
    best: tuple[int, np.ndarray, np.ndarray] | None = None
    for which, image in enumerate((highpass, np.ascontiguousarray(highpass.T))):
        length = image.shape[1]
        for k in range(int(min(rule.max_parts, length // max(min_side_px, 1e-9))), 1, -1):
            if best is not None and k <= best[0]:
                break
            starts = _repeat_starts(image, k, rule.repeat_min_ncc)
            if starts is not None:
                best = (k, s.axis(which), starts - length / 2)
                break
    return None if best is None else (best[1], best[2])


def _repeat_starts(image: np.ndarray, k: int, min_ncc: float) -> np.ndarray | None:
    """Start columns of parts 2..k of ``image`` split into ``k`` along its columns, each where
    the first part's interior matches best, or None when one matches worse than ``min_ncc`` or
    the print matches itself half a part away more than half as well (uniform along the axis)."""
    height, length = image.shape
    part = length / k
    mx, my = int(round(_REPEAT_MARGIN * part)), int(round(_REPEAT_MARGIN * height))
    shift = int(round(_REPEAT_SHIFT * part))
    template = image[my:height - my, mx:int(part) - mx]
    if template.shape[0] < 4 or template.shape[1] < 4 or float(template.std()) <= 0:
        return None

    def best_match(offset: float) -> tuple[float, int]:
        """Best score and start column of the template in the part that starts at ``offset``."""
        x0 = max(0, int(round(offset)) + mx - shift)
        x1 = min(length, int(round(offset)) + int(part) - mx + shift)
        y0, y1 = max(0, my - shift), min(height, height - my + shift)
        window = image[y0:y1, x0:x1]
        if window.shape[0] < template.shape[0] or window.shape[1] < template.shape[1]:
            return -1.0, 0
        _, peak, _, loc = cv2.minMaxLoc(cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED))
        return float(peak), x0 + loc[0] - mx

    # print that is uniform along the axis (stripes) matches at any shift: it must not match
    # half a part away nearly as well as a whole part away (only looked at once a part matches)
    off_period: float | None = None
    starts = []
    for j in range(1, k):
        peak, start = best_match(j * part)
        if not peak >= min_ncc:
            return None
        if off_period is None:
            off_period = best_match(part / 2)[0]
        if not off_period <= peak / 2:
            return None
        starts.append(start)
    return np.array(starts, np.float64)
