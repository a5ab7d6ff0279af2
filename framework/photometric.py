"""Bringing a dim intensity image up to a usable level before the stages see it.

The stages' luminance thresholds (edge contrast, seam contrast, dark faces, circle rims) are in
units of a well-exposed image in [0, 1]. A sensor that writes 10- or 12-bit intensity into a
16-bit PNG, or a dim exposure, fills only a sliver of that range, and every luminance edge falls
below its threshold (measured in ``docs/results.md``: a 12-bit image in a 16-bit file costs 6
points on table1). Such an image is scaled so that its bright end (a high percentile) reaches a
minimum level; an image already that bright is passed through untouched (the same object).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from framework.types import Capture

_SAMPLES = 40_000
"""The percentile is taken over an evenly strided sample of about this many pixels."""
_GEOMETRY_CACHE = ("valid", "filled_planes", "normal_planes", "normals", "pixel_area_m2")
"""Derived per-capture geometry that does not depend on the intensity (kept when it is scaled)."""


def bright_level(intensity: np.ndarray, percentile: float) -> float:
    """The ``percentile`` of an evenly strided sample of ``intensity`` (NaN-free, in [0, 1])."""
    step = max(1, int(np.sqrt(intensity.size / _SAMPLES)))
    sample = intensity[::step, ::step]
    return float(np.percentile(sample, percentile)) if sample.size else 0.0


def intensity_gain(intensity: np.ndarray, percentile: float, min_level: float) -> float:
    """Gain (>= 1) that lifts the image's ``percentile`` to ``min_level``; 1 when it is there
    already, when ``min_level`` is 0 (off), or when the image is black (nothing to scale)."""
    if min_level <= 0:
        return 1.0
    level = bright_level(intensity, percentile)
    if not level > 0 or level >= min_level:
        return 1.0
    return min_level / level


def normalised_capture(capture: Capture, percentile: float, min_level: float) -> tuple[Capture, float]:
    """``capture`` with its intensity scaled by :func:`intensity_gain` (clipped to 1), and the
    gain; the very same object when the gain is 1. The point cloud and the geometry derived from
    it (validity, normals, pixel areas) are shared, not copied or recomputed."""
    gain = intensity_gain(capture.intensity, percentile, min_level)
    if gain == 1.0:
        return capture, 1.0
    scaled = np.minimum(capture.intensity * np.float32(gain), np.float32(1.0))
    out = replace(capture, intensity=scaled)
    for key in _GEOMETRY_CACHE:
        if key in capture.__dict__:
            out.__dict__[key] = capture.__dict__[key]
    return out, gain
