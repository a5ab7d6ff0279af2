"""single grouper: one region, one item."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb

from framework.plugin_manager import build_registry, get_plugin_manager
from framework.types import Regions
from plugins.single import SingleGrouper


def scene_regions():
    scene = sb.Scene(boxes=[sb.BoxTop(-0.25, 0.0, 0.40, 0.30, 0.30, yaw_deg=10.0),
                            sb.BoxTop(0.30, 0.05, 0.30, 0.20, 0.45)],
                     discs=[sb.Disc(0.0, -0.3, 0.02, 0.2)])
    cam = sb.camera(240, 192, fx=250.0)
    cap = sb.render(scene, cam)
    return cap, Regions.from_labels(sb.label_image(scene, cam), cap)


def test_registered():
    reg = build_registry(get_plugin_manager(load_entry_points=False))
    assert reg.get("grouper", "single").cls is SingleGrouper


def test_one_group_per_region_in_order():
    cap, regions = scene_regions()
    out = SingleGrouper().group(cap, regions, (2, 1, 3))
    assert [g.region_ids for g in out.groups] == [(2,), (1,), (3,)]
    assert out.groups[0].info["area_m2"] == regions.area_m2[regions.index_of[2]]
    np.testing.assert_allclose(out.groups[1].info["centroid_m"], [-0.25, 0.0, 2.5], atol=0.01)


def test_min_area_drops_small_regions():
    cap, regions = scene_regions()
    out = SingleGrouper(SingleGrouper.Params(min_area_m2=0.01)).group(cap, regions, (1, 2, 3))
    assert [g.region_ids for g in out.groups] == [(1,), (2,)]
    with pytest.raises(ValueError, match="min_area_m2"):
        SingleGrouper.Params(min_area_m2=-1.0)
