"""A cropped capture's noise statistics are the whole view's (plugins/view_noise.py)."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb

from plugins import view_noise
from plugins.watershed_edges import robust_sigma, surface_deviation

CAM = sb.camera(480, 384, fx=600.0)


def capture(cam=CAM):
    scene = sb.Scene(boxes=[sb.BoxTop(-0.25, 0.05, 0.30, 0.20, 0.30), sb.BoxTop(0.20, -0.10, 0.25, 0.25, 0.45)],
                     discs=sb.pack(0.10, 0.25, 2, 3, 0.09, 0.035, 0.25))
    cap = sb.render(scene, cam, depth_noise_m=0.002, seed=11)
    # some dropouts, so validity matters to every statistic
    pts = cap.points.copy()
    pts[np.random.default_rng(1).random(cap.shape) < 0.03] = np.nan
    return type(cap)(cap.intensity, pts, cap.camera)


def deviation(cap):
    return surface_deviation(cap.points, cap.valid, cap.normal_planes, 3, 9, cap.filled_planes)


@pytest.mark.parametrize("k,axis", [(1, 1), (2, 1), (3, 0)])
def test_step_sigma_of_a_crop_is_the_whole_views(k, axis):
    cap = capture()
    crop = cap.cropped(96, 288, 120, 360)
    zf = cap.filled_planes[2]
    if axis == 1:
        dz, pair = np.abs(zf[:, k:] - zf[:, :-k]), cap.valid[:, k:] & cap.valid[:, :-k]
    else:
        dz, pair = np.abs(zf[k:] - zf[:-k]), cap.valid[k:] & cap.valid[:-k]
    whole = robust_sigma(dz, pair)
    assert whole > 0.001
    assert view_noise.step_sigma(crop, k, axis) == whole
    assert view_noise.step_sigma(cap, k, axis) == whole  # no crop: its own view


def test_curvature_sigma_with_every_tile_is_exactly_the_whole_views(monkeypatch):
    cap = capture()
    whole = robust_sigma(deviation(cap), cap.valid)
    crop = cap.cropped(96, 288, 120, 360)
    dev = deviation(crop)
    naive = robust_sigma(dev, crop.valid)
    assert abs(naive / whole - 1) > 0.02  # the crop alone is another number
    monkeypatch.setattr(view_noise, "OUTSIDE_SAMPLES", 10**9)
    outside = view_noise.outside_samples(crop, deviation, 4)
    assert view_noise.curvature_sigma(crop, dev, outside, 4) == pytest.approx(whole, rel=2e-3)


def test_curvature_sigma_from_a_sample_of_tiles_is_close(monkeypatch):
    cap = capture(sb.camera(1280, 1024, fx=1600.0))
    whole = robust_sigma(deviation(cap), cap.valid)
    crop = cap.cropped(256, 768, 320, 960)
    tiles = []
    monkeypatch.setattr(view_noise, "_outside_tiles", lambda *a, _f=view_noise._outside_tiles: tiles.append(_f(*a))
                        or tiles[-1])
    estimate = view_noise.curvature_sigma(crop, deviation(crop), view_noise.outside_samples(crop, deviation, 4), 4)
    every_tile = view_noise._outside_tiles(cap.shape, (256 + 8, 768 - 8, 320 + 8, 960 - 8), 1)
    assert 0 < len(tiles[0]) < len(every_tile) / 4  # a sample of the outside was computed
    assert estimate == pytest.approx(whole, rel=0.03)
    assert view_noise.outside_samples(cap, deviation, 4) is None
    assert view_noise.curvature_sigma(cap, deviation(cap), None, 4) == whole
