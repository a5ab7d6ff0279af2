"""framework.region_planes: per-segment medians, PCA planes and the robust height / plane spreads."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from framework.region_planes import pca_planes, plane_spreads, segment_medians

UP = np.array([0.0, 0.0, -1.0])


def test_segment_medians_match_numpy_for_odd_even_and_empty_segments():
    rng = np.random.default_rng(0)
    counts = np.array([1, 2, 7, 0, 10, 3])
    seg = np.repeat(np.arange(counts.size), counts)
    values = rng.normal(size=seg.size)
    med = segment_medians(values, seg, counts)
    for k, c in enumerate(counts):
        if c == 0:
            assert np.isnan(med[k])
        else:
            assert med[k] == pytest.approx(np.median(values[seg == k]), abs=1e-12)


def _disc_points(radius_m, n_side, z0, tilt_deg=0.0, noise_m=0.0, corr_px=0.0, seed=0):
    """Points of a disc ``n_side`` samples across at depth ``z0`` (camera looking down +z),
    tilted about the x axis, with optional noise smoothed over ``corr_px`` samples."""
    rng = np.random.default_rng(seed)
    g = np.linspace(-radius_m, radius_m, n_side)
    x, y = np.meshgrid(g, g)
    inside = x ** 2 + y ** 2 <= radius_m ** 2
    noise = rng.normal(0.0, 1.0, x.shape)
    if corr_px > 0:
        noise = cv2.GaussianBlur(noise, (0, 0), corr_px)
        noise /= noise.std()
    z = z0 - np.tan(np.radians(tilt_deg)) * y + noise_m * noise
    return np.stack([x[inside], y[inside], z[inside]], axis=1)


def test_pca_planes_recover_tilted_planes_per_segment():
    a = _disc_points(0.05, 30, 2.0, tilt_deg=0.0)
    b = _disc_points(0.05, 30, 2.3, tilt_deg=30.0)
    pts = np.concatenate([a, b])
    seg = np.repeat([0, 1], [len(a), len(b)])
    cen, nrm = pca_planes(pts, seg, 3)  # segment 2 is empty
    assert np.degrees(np.arccos(nrm[0] @ UP)) < 0.01
    assert np.degrees(np.arccos(nrm[1] @ UP)) == pytest.approx(30.0, abs=0.01)
    assert (nrm[:2] @ cen[:2].T).diagonal().max() < 0  # towards the camera
    assert cen[0] == pytest.approx([0.0, 0.0, 2.0], abs=1e-9) and np.isnan(cen[2]).all()


def _spreads(points_list):
    pts = np.concatenate(points_list).astype(np.float32)
    counts = np.array([len(p) for p in points_list])
    return plane_spreads(pts, np.arange(len(pts)), counts, UP)


def test_a_level_lid_under_noise_spreads_like_the_noise_and_a_shoulder_spreads_further():
    # 33 mm lids under 20 mm of noise correlated over a few samples (consumer stereo at 2 m)
    h_lids, d_lids = _spreads([_disc_points(0.033, 20, 2.0, noise_m=0.02, corr_px=2.0, seed=s) for s in range(20)])
    # ... their heights spread like the noise (the plane absorbs part of it, so less about it)
    assert np.median(h_lids) == pytest.approx(0.02, rel=0.35) and (d_lids <= h_lids * 1.05).all()
    # a bottle shoulder fragment 3 cm wide sloping 40 deg, seen by a precise sensor (1 mm of noise)
    h_sh, d_sh = _spreads([_disc_points(0.015, 14, 2.5, tilt_deg=40.0, noise_m=0.001, seed=s) for s in range(5)])
    # (depth noise along z lies cos 40 deg along the plane's normal)
    assert h_sh.min() > 5 * 0.001 and d_sh == pytest.approx(0.001 * np.cos(np.radians(40.0)), rel=0.2)
    # a level face under 1 mm: both spreads are the noise
    h_flat, d_flat = _spreads([_disc_points(0.05, 30, 2.0, noise_m=0.001, seed=1)])
    assert h_flat[0] == pytest.approx(0.001, rel=0.2) and d_flat[0] == pytest.approx(0.001, rel=0.2)


def test_degenerate_regions_have_no_spread():
    pts = np.array([[0.0, 0.0, 2.0], [0.01, 0.0, 2.0]], np.float32)
    assert np.isnan(plane_spreads(pts, np.arange(2), np.array([2]), UP)).all()
    h, d = plane_spreads(pts, np.zeros(0, np.int64), np.zeros(0, np.int64), UP)
    assert h.shape == d.shape == (0,)
