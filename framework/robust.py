"""Robust statistics shared by the stages: medians of many groups at once, the factor from a
median absolute deviation to a standard deviation, and the image-wide noise sigma."""

from __future__ import annotations

import numpy as np

MAD_TO_SIGMA = 1.4826
"""Median absolute deviation to standard deviation, for normal noise."""
NOISE_SAMPLE_STRIDE = 4
"""Every this-many-th pixel along both image axes is a sample of an image-wide noise sigma."""


def sigma_about_zero(samples: np.ndarray) -> float:
    """Robust standard deviation of ``samples`` about 0: ``1.4826 x median(|samples|)``, 0 for none."""
    return MAD_TO_SIGMA * float(np.median(np.abs(samples))) if samples.size else 0.0


def robust_sigma(values: np.ndarray, mask: np.ndarray, stride: int = NOISE_SAMPLE_STRIDE) -> float:
    """:func:`sigma_about_zero` of ``values[mask]`` on a strided subsample.

    Parameters
    ----------
    values, mask : (H, W) arrays.
    """
    return sigma_about_zero(values[::stride, ::stride][mask[::stride, ::stride]])


def segment_medians(values: np.ndarray, seg: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Median of ``values`` per segment (``np.median``'s: the mean of the middle two when even).

    One sort of a single float64 key (segment, then value): segments are offset by more than the
    values' range, so values of one segment closer than the key's resolution (about 1e-16 x the
    number of segments x the range) may swap places, which moves a median by no more than that.

    Parameters
    ----------
    values : (M,) float64, finite.
    seg : (M,) int segment of each value, in ``0..K-1`` (in any order).
    counts : (K,) number of values of each segment (``np.bincount(seg, minlength=K)``).

    Returns
    -------
    (K,) float64; NaN for empty segments.
    """
    if values.size == 0:
        return np.full(counts.size, np.nan)
    lo_v = float(values.min())
    span = float(values.max()) - lo_v
    ranked = values[np.argsort(seg * (2.0 * span + 1.0) + (values - lo_v))]
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    top = values.size - 1
    lo = ranked[np.minimum(start + np.maximum(counts - 1, 0) // 2, top)]
    hi = ranked[np.minimum(start + counts // 2, top)]
    return np.where(counts > 0, 0.5 * (lo + hi), np.nan)


def sorted_row_medians(ranked: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``np.median`` of the first ``n[r]`` (>= 1) entries of each row of the row-sorted (R, S)
    ``ranked``, exactly (the middle value, or the mean of the middle two)."""
    rows = np.arange(ranked.shape[0])
    upper = ranked[rows, n // 2]
    return np.where(n % 2 == 1, upper, (ranked[rows, np.maximum(n // 2 - 1, 0)] + upper) / 2)
