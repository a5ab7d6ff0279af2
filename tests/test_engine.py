"""The engine on a tiny in-test capture with the toy plugins: items, pick order, timing,
observers, and malformed stage output reported with plugin, stage and scene."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TOY_CONFIG

from framework.config import load_config
from framework.engine import TIMING_KEYS, Engine
from framework.errors import StageError
from framework.hookspecs import hookimpl
from framework.stages import Stage
from framework.types import Group, Grouping


def make_engine(write_yaml, pm, cfg=TOY_CONFIG):
    return Engine(load_config(write_yaml("cfg.yaml", cfg)), pm=pm)


def test_engine_finds_both_boxes_in_pick_order(write_yaml, toy_pm, two_box_scene):
    capture, gt = two_box_scene
    result = make_engine(write_yaml, toy_pm).run(capture)
    assert len(result.items) == 2
    # the taller box (0.45 m) is nearer the camera: picked first
    zs = [float(it.center[2]) for it in result.items]
    assert zs == sorted(zs)
    np.testing.assert_allclose(result.items[0].center[:2], gt[1].pose[:2, 3], atol=0.01)
    np.testing.assert_allclose(result.items[0].center[2], gt[1].pose[2, 3], atol=0.005)
    assert set(result.timing_ms) == set(TIMING_KEYS)
    assert result.timing_ms["total"] >= result.timing_ms["segment"]
    assert all(it.kind == "box" and it.label == "big" for it in result.items)
    assert result.items[0].stages == {"grouper": "toy_single", "pose": "toy_centroid"}


def test_observers_see_every_stage_in_order(write_yaml, toy_pm, two_box_scene):
    capture, _ = two_box_scene
    events = []

    class Watcher:
        @hookimpl
        def depal_run_start(self, capture, context):
            events.append(("start", context.scene))

        @hookimpl
        def depal_before_stage(self, stage, plugin, capture, context, route):
            events.append(("before", stage))

        @hookimpl
        def depal_after_stage(self, stage, plugin, capture, context, route, output, elapsed_ms):
            assert elapsed_ms >= 0
            events.append((stage, plugin, route))

        @hookimpl
        def depal_run_finish(self, capture, context, result):
            events.append(("finish", len(result.items)))

    engine = make_engine(write_yaml, toy_pm)
    engine.run(capture, observers=[Watcher()])
    assert events == [("start", "test-scene"),
                      ("before", "segment"), ("segment", "toy_depth", None),
                      ("before", "classify"), ("classify", "toy_area", None),
                      ("before", "group"), ("group", "toy_single", "big"),
                      ("before", "pose"), ("pose", "toy_centroid", "big"), ("finish", 2)]
    events.clear()
    engine.run(capture)  # observers are per run
    assert events == []


def test_empty_scene_gives_empty_result(write_yaml, toy_pm):
    import scene_builder as sb

    capture = sb.render(sb.Scene(), sb.camera(64, 48, fx=60.0))
    result = make_engine(write_yaml, toy_pm).run(capture)
    assert result.items == () and result.failures == ()


def test_pose_failure_is_recorded_not_raised(write_yaml, toy_pm, two_box_scene):
    capture, _ = two_box_scene
    cfg = {**TOY_CONFIG, "routes": {**TOY_CONFIG["routes"]}}
    cfg["routes"]["big"] = {"kind": "box", "grouper": {"plugin": "toy_single"},
                            "pose": {"plugin": "toy_centroid", "params": {"min_points": 10**7}}}
    result = make_engine(write_yaml, toy_pm, cfg).run(capture)
    assert result.items == ()
    assert len(result.failures) == 2 and "min_points" in result.failures[0].reason


class BrokenGrouper(Stage):
    kind = "grouper"
    name = "broken"

    def group(self, capture, regions, region_ids):
        raise ValueError("kaboom")


class LyingGrouper(Stage):
    kind = "grouper"
    name = "lying"

    def group(self, capture, regions, region_ids):
        return Grouping(groups=()) if False else ["not a grouping"]


class TwiceGrouper(Stage):
    """Every region as two groups: each surface comes back as two identical items."""

    kind = "grouper"
    name = "twice"

    def group(self, capture, regions, region_ids):
        return Grouping(groups=tuple(Group(region_ids=(r,)) for r in region_ids for _ in range(2)))


class BrokenPlugins:
    @hookimpl
    def depal_register_stages(self, registry):
        registry.add(BrokenGrouper)
        registry.add(LyingGrouper)
        registry.add(TwiceGrouper)


@pytest.mark.parametrize("enabled", [True, False])
def test_an_item_found_twice_is_offered_once(write_yaml, toy_pm, two_box_scene, enabled):
    capture, gt = two_box_scene
    toy_pm.register(BrokenPlugins())
    cfg = {**TOY_CONFIG, "routes": {**TOY_CONFIG["routes"]}, "duplicates": {"enabled": enabled}}
    cfg["routes"]["big"] = {"kind": "box", "grouper": {"plugin": "twice"}, "pose": {"plugin": "toy_centroid"}}
    result = make_engine(write_yaml, toy_pm, cfg).run(capture)
    if not enabled:
        assert len(result.items) == 4 and result.failures == ()
        return
    assert len(result.items) == 2
    np.testing.assert_allclose(result.items[0].center[:2], gt[1].pose[:2, 3], atol=0.01)
    assert len(result.failures) == 2
    assert all(f.reason.startswith("duplicate: 100% of its top face") for f in result.failures)
    assert {f.region_ids for f in result.failures} == {it.region_ids for it in result.items}


@pytest.mark.parametrize("plugin,frag", [("broken", "ValueError: kaboom"), ("lying", "expected Grouping")])
def test_stage_errors_name_stage_plugin_and_scene(write_yaml, toy_pm, two_box_scene, plugin, frag):
    capture, _ = two_box_scene
    toy_pm.register(BrokenPlugins())
    errors = []

    class Watcher:
        @hookimpl
        def depal_on_stage_error(self, stage, plugin, capture, context, route, error):
            errors.append((stage, plugin))

    cfg = {**TOY_CONFIG, "routes": {**TOY_CONFIG["routes"]}}
    cfg["routes"]["big"] = {"kind": "box", "grouper": {"plugin": plugin}, "pose": {"plugin": "toy_centroid"}}
    engine = make_engine(write_yaml, toy_pm, cfg)
    with pytest.raises(StageError) as info:
        engine.run(capture, observers=[Watcher()])
    msg = str(info.value)
    assert "scene test-scene" in msg and "stage group" in msg and repr(plugin) in msg and frag in msg
    assert errors == [("group", plugin)]


def test_runs_are_deterministic(write_yaml, toy_pm, two_box_scene):
    capture, _ = two_box_scene
    engine = make_engine(write_yaml, toy_pm)
    a, b = engine.run(capture), engine.run(capture)
    for x, y in zip(a.items, b.items, strict=True):
        np.testing.assert_array_equal(x.pose, y.pose)


def test_relabelled_regions_equal_a_fresh_build(two_box_scene):
    """Regions.relabelled reuses unchanged regions' stats and recomputes the changed ones; the
    result equals building from the new label image."""
    from framework.types import Regions

    capture, _ = two_box_scene
    labels = np.zeros(capture.shape, np.int32)
    labels[20:80, 20:100] = 1
    labels[100:170, 120:220] = 2
    labels[10:40, 150:230] = 5
    before = Regions.from_labels(labels, capture)
    new = labels.copy()
    new[100:130, 120:220] = 0      # region 2 cut
    new[10:40, 150:190] = 0        # region 5 cut
    after = before.relabelled(new, capture, changed=np.array([2, 5]))
    fresh = Regions.from_labels(new, capture)
    np.testing.assert_array_equal(after.ids, fresh.ids)
    for name in ("pixel_count", "bbox"):
        np.testing.assert_array_equal(getattr(after, name), getattr(fresh, name))
    for name in ("area_m2", "centroid", "normal"):
        np.testing.assert_allclose(getattr(after, name), getattr(fresh, name), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(np.sort(after.pixels(2)), np.sort(fresh.pixels(2)))
    gone = before.relabelled(np.where(labels == 5, 0, labels), capture, changed=np.array([5]))
    assert list(gone.ids) == [1, 2]


def test_errors_survive_pickling_for_worker_processes():
    """A worker process hands its error back by pickling; an error class that cannot be rebuilt
    from its pickle kills multiprocessing's result thread and hangs the pool."""
    import pickle

    from framework.errors import CaptureError, ConfigError, OutputExistsError, StageError

    for err in (StageError("group", "surface_graph", "scene-0000", "IndexError: boom"),
                CaptureError("/x/capture.json", "bad", field="camera.fx"),
                ConfigError("bad value", path="site.yaml", location="routes.box"),
                OutputExistsError("/x/result.json")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
        assert vars(back) == vars(err)
