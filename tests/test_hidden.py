"""Items the camera could not have seen: a face lying, in the image, mostly inside the face of an
item above it is dropped (with a reason); a small box standing on a large one, items side by
side, and faces only partly under another are kept."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scene_builder as sb
from test_duplicates import _item
from test_engine import TOY_CONFIG, make_engine
from toy_plugins import ToyCentroidPose

from framework.hidden import find_hidden
from framework.hookspecs import hookimpl
from framework.stages import Stage
from framework.types import Group, Grouping

CAM = sb.camera(640, 480, 1000.0)


def test_a_face_below_and_inside_a_higher_face_is_hidden():
    top = _item(0.1, 0.0, 2.60, 0.40, 0.30)
    under = _item(0.1, 0.0, 2.64, 0.30, 0.20)  # 4 cm lower, inside in the image
    other = _item(-0.4, 0.0, 2.64, 0.30, 0.20)  # beside it: seen
    hidden = find_hidden([under, top, other], CAM, min_shared=0.8, above_m=0.02)
    assert list(hidden) == [0]
    assert hidden[0][0] == 1 and hidden[0][1] == pytest.approx(1.0)


def test_stacked_same_level_and_partly_covered_faces_are_kept():
    on_top = [_item(0.0, 0.0, 2.40, 0.20, 0.15), _item(0.0, 0.0, 2.70, 0.60, 0.40)]  # a box on a larger box
    same_level = [_item(0.0, 0.0, 2.60, 0.40, 0.30), _item(0.0, 0.0, 2.61, 0.30, 0.20)]  # the duplicates' case
    half_under = [_item(0.0, 0.0, 2.60, 0.40, 0.30), _item(0.3, 0.0, 2.70, 0.40, 0.30)]
    for items in (on_top, same_level, half_under):
        assert find_hidden(items, CAM, min_shared=0.8, above_m=0.02) == {}


def test_perspective_decides_what_a_face_hides():
    # off the optical axis, what lies straight below a face (same x, y) is not what it hides
    top = _item(0.50, 0.0, 2.00, 0.30, 0.30)
    on_its_ray = _item(0.50 * 2.6 / 2.0, 0.0, 2.60, 0.20, 0.20)  # on the ray through top's centre
    assert list(find_hidden([on_its_ray, top], CAM, 0.8, 0.02)) == [0]
    straight_below = _item(0.50, 0.0, 2.60, 0.20, 0.20)  # 73% of it inside top's image
    assert find_hidden([straight_below, top], CAM, 0.8, 0.02) == {}


class SunkPose(ToyCentroidPose):
    """The toy centroid pose; a group marked ``sunk`` comes back 5 cm deeper and smaller (the
    lower part of the same item)."""

    name = "toy_sunk"

    def estimate(self, capture, regions, group):
        item = ToyCentroidPose.estimate(self, capture, regions, group)
        if not group.info.get("sunk"):
            return item
        pose = np.array(item.pose, dtype=float)
        pose[:3, 3] += 0.05 * np.array([0.0, 0.0, 1.0])
        return replace(item, pose=pose, size=(item.size[0] * 0.6, item.size[1] * 0.6, *item.size[2:]))


class SunkGrouper(Stage):
    """Every region as its own group and as a ``sunk`` copy."""

    kind = "grouper"
    name = "with_sunk"

    def group(self, capture, regions, region_ids):
        return Grouping(groups=tuple(g for r in region_ids
                                     for g in (Group(region_ids=(r,)), Group(region_ids=(r,), info={"sunk": True}))))


class SunkPlugins:
    @hookimpl
    def depal_register_stages(self, registry):
        registry.add(SunkPose)
        registry.add(SunkGrouper)


@pytest.mark.parametrize("drop_hidden", [True, False])
def test_the_engine_drops_hidden_items_with_a_reason(write_yaml, toy_pm, two_box_scene, drop_hidden):
    capture, _ = two_box_scene
    toy_pm.register(SunkPlugins())
    cfg = {**TOY_CONFIG, "routes": {**TOY_CONFIG["routes"]}, "duplicates": {"drop_hidden": drop_hidden}}
    cfg["routes"]["big"] = {"kind": "box", "grouper": {"plugin": "with_sunk"}, "pose": {"plugin": "toy_sunk"}}
    result = make_engine(write_yaml, toy_pm, cfg).run(capture)
    if not drop_hidden:
        assert len(result.items) == 4 and result.failures == ()
        return
    assert len(result.items) == 2 and len(result.failures) == 2
    assert all(f.reason.startswith("hidden: 100% of its top face, as the camera sees it") for f in result.failures)
    assert {f.region_ids for f in result.failures} == {it.region_ids for it in result.items}
