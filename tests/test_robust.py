"""framework.robust: grouped medians, checked against numpy's median."""

from __future__ import annotations

import numpy as np
import pytest

from framework.robust import segment_medians, sorted_row_medians


def test_segment_medians_take_segments_in_any_order():
    rng = np.random.default_rng(1)
    seg = rng.integers(0, 7, size=200)
    seg[seg == 3] = 4  # segment 3 left empty
    values = rng.normal(size=seg.size)
    med = segment_medians(values, seg, np.bincount(seg, minlength=8))
    for k in range(8):
        if (seg == k).any():
            assert med[k] == pytest.approx(np.median(values[seg == k]), abs=1e-12)
        else:
            assert np.isnan(med[k])


def test_sorted_row_medians_of_the_first_n_entries():
    rng = np.random.default_rng(2)
    n = np.array([1, 2, 5, 6])
    ranked = np.sort(np.where(np.arange(6)[None, :] < n[:, None], rng.normal(size=(4, 6)), np.inf), axis=1)
    med = sorted_row_medians(ranked, n)
    np.testing.assert_array_equal(med, [np.median(ranked[r, :n[r]]) for r in range(4)])
