"""Beyond the paper: nothing of a product is above its top, so a product-top circle that encloses
a higher product top (a bottle's shoulder ring around its cap, which a precise sensor sees as a
flat ring) is a lower part of that product, not a top."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scene_builder as sb

from framework.config import load_config
from framework.engine import Engine
from framework.types import Regions
from plugins.area_circle import PRODUCT_TOP, AreaCircle, tops_below_tops

DEFAULT = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"
CAM = sb.camera(480, 360, fx=1000.0)


def _bottles():
    """A 2 x 3 pack: 15 mm caps 0.30 m above the floor on 34 mm shoulders 4 cm lower."""
    caps = sb.pack(0.0, 0.0, 2, 3, 0.08, 0.015, 0.30)
    shoulders = [sb.Disc(d.x, d.y, 0.034, 0.26, albedo=0.35) for d in caps]
    scene = sb.Scene(discs=shoulders + caps)
    return sb.render(scene, CAM), sb.label_image(scene, CAM)


def test_only_a_ring_enclosing_a_higher_top_is_dropped():
    circles = np.array([[100, 100, 30], [104, 100, 10], [300, 100, 30], [304, 100, 10], [500, 100, 10]], float)
    heights = np.array([0.26, 0.30, 0.30, 0.26, 0.30])  # pair 1: ring below its cap; pair 2: lid below its rim
    labels = [PRODUCT_TOP] * 5
    assert tops_below_tops(circles, heights, labels, 0.02).tolist() == [True, False, False, False, False]
    heights[1] = 0.275  # 1.5 cm above the ring: within the step, the same surface
    assert not tops_below_tops(circles, heights, labels, 0.02).any()
    circles[1, 2] = np.nan  # a rectangular product top (no circle) takes no part
    assert not tops_below_tops(circles, np.array([0.26, 0.4, 0.3, 0.26, 0.3]), labels, 0.02).any()


def test_shoulder_rings_become_noise_and_the_caps_stay_tops():
    cap, truth = _bottles()
    regions = Regions.from_labels(truth, cap)
    plain = AreaCircle().classify(cap, regions)
    assert list(plain.labels) == [PRODUCT_TOP] * 6  # each cap merged into its shoulder ring
    cls = AreaCircle(AreaCircle.Params(drop_tops_below_tops=True)).classify(cap, regions)
    tops = [i for i, lab in enumerate(cls.labels) if lab == PRODUCT_TOP]
    assert len(tops) == 6 and list(cls.labels).count("noise") == 6
    np.testing.assert_allclose(cls.regions.centroid[tops, 2], 2.8 - 0.30, atol=0.002)  # the caps


@pytest.mark.parametrize("enabled,height", [(True, 0.30), (False, 0.26)])
def test_the_pack_top_is_at_its_caps(write_yaml, enabled, height):
    cap, _ = _bottles()
    overlay = {"extends": str(DEFAULT), "classifier": {"params": {"drop_tops_below_tops": enabled}}}
    cfg = write_yaml("site.yaml", overlay)
    result = Engine(load_config(cfg)).run(cap)
    assert [(it.kind, len(it.region_ids)) for it in result.items] == [("shrink_wrap", 6)]
    item = result.items[0]
    np.testing.assert_allclose(item.size[:2], (0.24, 0.16), atol=0.004)
    # without the rule the pack's top face is fitted 4 cm low, on the shoulders
    assert item.center[2] == pytest.approx(2.8 - height, abs=0.005)
