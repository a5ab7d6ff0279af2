"""The work area: the ground plane, the crop around what stands on it, cropped captures, and the
engine giving the same items on the crop as on the whole view."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb

from framework.config import WorkAreaSpec, load_config_text
from framework.engine import Engine
from framework.geometry import scene_up
from framework.hookspecs import hookimpl
from framework.work_area import GRID_ALIGN_PX, ground_plane, sample_stride, work_area

CAM = sb.camera(480, 384, fx=600.0)  # 4.7 mm pixels at 2.8 m: 2.2 x 1.8 m of floor in view


def load_scene() -> sb.Scene:
    return sb.Scene(boxes=[sb.BoxTop(-0.25, 0.05, 0.30, 0.20, 0.30), sb.BoxTop(0.20, -0.10, 0.25, 0.25, 0.45)],
                    discs=sb.pack(0.10, 0.25, 2, 3, 0.09, 0.035, 0.25))


def raised_bbox(scene: sb.Scene, cam) -> tuple[int, int, int, int]:
    rows, cols = np.nonzero(sb.label_image(scene, cam))
    return int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1


def test_crop_bounds_the_load_plus_the_margin():
    scene = load_scene()
    cap = sb.render(scene, CAM, seed=2)
    spec = WorkAreaSpec(margin_m=0.1)
    area = work_area(cap, spec, seed=0)
    r0, r1, c0, c1 = area.crop
    b0, b1, a0, a1 = raised_bbox(scene, CAM)
    z_top = 2.8 - 0.45
    margin_px = 0.1 * 600.0 / z_top  # the margin at the nearest top, the most pixels
    slack = sample_stride(cap.shape) + GRID_ALIGN_PX + 2
    assert r0 % GRID_ALIGN_PX == 0 and c0 % GRID_ALIGN_PX == 0
    for lo, load_lo in ((r0, b0), (c0, a0)):
        assert load_lo - margin_px - slack <= lo <= load_lo - 0.1 * 600.0 / 2.8 + 1
    for hi, load_hi in ((r1, b1), (c1, a1)):
        assert load_hi + 0.1 * 600.0 / 2.8 - 1 <= hi <= load_hi + margin_px + slack
    assert (r1 - r0) * (c1 - c0) < 0.6 * cap.shape[0] * cap.shape[1]
    # the floor left out: every pixel outside the crop sees floor 2.8 m away, facing the camera
    outside_px = cap.shape[0] * cap.shape[1] - (r1 - r0) * (c1 - c0)
    assert area.outside_ground_m2 == pytest.approx(outside_px * (2.8 / 600.0) ** 2, rel=0.03)
    assert area.ground_normal == pytest.approx([0.0, 0.0, -1.0], abs=0.01)


def test_ground_is_the_lowest_plane_not_the_largest():
    # a 0.2 m high layer fills most of the view; the floor shows only along two sides
    scene = sb.Scene(boxes=[sb.BoxTop(0.15, 0.1, 2.0, 1.5, 0.2)])
    cap = sb.render(scene, CAM, seed=3)
    s = sample_stride(cap.shape)
    samples = cap.points[::s, ::s][cap.valid[::s, ::s]]
    floor_share = float(np.mean(samples[:, 2] > 2.7))
    assert 0.02 < floor_share < 0.3
    normal, offset = ground_plane(samples, 0.02, 0.005, seed=0)
    height = samples @ normal + offset
    assert np.median(height[samples[:, 2] > 2.7]) == pytest.approx(0.0, abs=0.003)
    assert np.median(height[samples[:, 2] < 2.7]) == pytest.approx(0.2, abs=0.003)


def test_tilted_camera_still_finds_the_floor():
    scene = load_scene()
    cap = sb.render(scene, CAM, seed=4)
    t = np.radians(7.0)
    rot = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]], np.float32)
    tilted = type(cap)(cap.intensity, (cap.points.reshape(-1, 3) @ rot.T).reshape(cap.points.shape), cap.camera)
    r0, r1, c0, c1 = work_area(tilted, WorkAreaSpec(), seed=0).crop
    b0, b1, a0, a1 = raised_bbox(scene, CAM)
    assert r0 <= b0 and r1 >= b1 and c0 <= a0 and c1 >= a1


@pytest.mark.parametrize("scene", [
    sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 3.0, 3.0, 0.3)]),  # no floor in view: no ground to crop to
    sb.Scene(),  # nothing stands on the floor
    sb.Scene(boxes=[sb.BoxTop(-0.9, -0.7, 0.2, 0.2, 0.3), sb.BoxTop(0.9, 0.7, 0.2, 0.2, 0.3)]),  # corners: saves little
])
def test_no_crop_when_it_would_be_wrong_or_useless(scene):
    assert work_area(sb.render(scene, CAM, seed=5), WorkAreaSpec(), seed=0) is None


def test_floor_outside_the_crop_still_votes_for_up():
    # a load of tilted faces (lying drums' mantles seen from one side) would tilt "up" if only
    # the floor inside the crop voted against them
    tilted = np.array([[0.0, np.sin(np.radians(8.0)), -np.cos(np.radians(8.0))]])
    floor = np.array([[0.0, 0.0, -1.0]])
    normals, areas = np.concatenate([tilted, floor]), np.array([0.5, 0.5])
    inside_only = scene_up(normals, areas, 15.0)
    whole = scene_up(normals, np.array([0.5, 0.5 + 2.0]), 15.0)
    with_outside = scene_up(normals, areas, 15.0, outside=(floor[0], 2.0))
    assert np.degrees(np.arccos(-inside_only[2])) > 3.5
    assert with_outside == pytest.approx(whole, abs=1e-12)
    assert scene_up(normals, areas, 15.0, outside=(np.array([0.0, 0.7, -0.7]), 9.0)) == pytest.approx(inside_only)


def test_cropped_capture_keeps_every_pixel_ray():
    cap = sb.render(load_scene(), CAM, seed=6)
    crop = cap.cropped(40, 200, 64, 300)
    assert crop.shape == (160, 236) and crop.origin == (40, 64) and crop.parent is cap and crop.view is cap
    v, u = np.nonzero(crop.valid)
    uv = crop.camera.project(crop.points[v, u].astype(np.float64))
    assert np.abs(uv - np.stack([u, v], 1)).max() < 1e-3
    again = crop.cropped(8, 16, 8, 24)
    assert again.origin == (48, 72) and again.parent is cap
    assert np.array_equal(again.points, cap.points[48:56, 72:88], equal_nan=True)
    with pytest.raises(ValueError, match="outside the 236x160 image"):
        crop.cropped(0, 200, 0, 10)


CONFIG = """
seed: 0
segmenter: {plugin: watershed_edges}
classifier: {plugin: area_circle}
routes:
  box: {kind: box, grouper: {plugin: single}, pose: {plugin: plane_ransac}}
  product_top: {kind: shrink_wrap, grouper: {plugin: surface_graph}, pose: {plugin: plane_ransac}}
  noise: drop
  support: drop
"""


class StageCaptures:
    def __init__(self) -> None:
        self.shapes: list[tuple[tuple[int, int], tuple[int, int]]] = []

    @hookimpl
    def depal_before_stage(self, stage, plugin, capture, context, route):
        self.shapes.append((capture.shape, capture.view.shape))
        self.outside = capture.outside_ground


def test_engine_on_the_crop_gives_the_whole_views_items():
    scene = load_scene()
    cap = sb.render(scene, CAM, seed=7)
    seen = StageCaptures()
    cropped = Engine(load_config_text(CONFIG)).run(cap, observers=[seen])
    whole = Engine(load_config_text(CONFIG + "work_area: {enabled: false}\n")).run(cap)
    assert all(shape != view for shape, view in seen.shapes) and all(view == cap.shape for _, view in seen.shapes)
    assert seen.outside[1] > 1.0 and seen.outside[0] == pytest.approx([0.0, 0.0, -1.0], abs=0.01)
    assert len(cropped.items) == len(whole.items) == 3
    def in_order(items):
        return sorted(items, key=lambda i: tuple(i.center))

    for a, b in zip(in_order(cropped.items), in_order(whole.items), strict=True):
        assert a.kind == b.kind
        assert np.abs(a.center - b.center).max() < 0.002
        assert np.abs(np.subtract(a.size, b.size)).max() < 0.003


def test_recording_places_stage_images_in_the_whole_view(tmp_path):
    from rerun.chunk import RrdReader

    from framework.config import load_config
    from framework.recording import RerunRecorder

    cap = sb.render(load_scene(), CAM, seed=8)
    cfg = load_config("configs/default.yaml")
    seen = StageCaptures()
    with RerunRecorder(tmp_path / "wa.rrd", cfg.config.recording) as rec:
        Engine(cfg).run(cap, observers=[rec, seen])
    (h, w), _ = seen.shapes[0]
    assert (h, w) != cap.shape  # the stages ran on a crop
    formats, boxes = {}, None
    for chunk in RrdReader(tmp_path / "wa.rrd").stream():
        batch = chunk.to_record_batch()
        if "SegmentationImage:format" in batch.schema.names:
            formats[chunk.entity_path] = batch.column("SegmentationImage:format").to_pylist()[0][0]
        if chunk.entity_path == "/segment/work_area" and "Boxes2D:half_sizes" in batch.schema.names:
            boxes = batch.column("Boxes2D:half_sizes").to_pylist()[0][0]
    assert {"/segment/regions", "/classify/classes"} <= set(formats)
    for fmt in formats.values():  # every stage image in the view's pixels
        assert (fmt["height"], fmt["width"]) == cap.shape
    assert boxes == pytest.approx([w / 2, h / 2])


def test_a_layer_seen_through_a_gap_is_no_ground():
    # a close camera: a layer fills the view (four cartons in a pinwheel, 0.8 m high), one carton
    # stands on it, and the floor shows only through the 5 cm gap where their corners meet.
    # Taking the layer for the ground would crop the layer's cartons away: there must be no crop.
    layer = [sb.BoxTop(-0.6375, -0.5125, 1.325, 0.975, 0.8), sb.BoxTop(0.6625, -0.4875, 1.275, 1.025, 0.8),
             sb.BoxTop(0.6375, 0.5125, 1.325, 0.975, 0.8), sb.BoxTop(-0.6625, 0.4875, 1.275, 1.025, 0.8)]
    scene = sb.Scene(boxes=layer + [sb.BoxTop(-0.6, -0.5, 0.3, 0.2, 1.1)])
    cap = sb.render(scene, CAM, seed=9)
    s = sample_stride(cap.shape)
    deep = int((cap.points[::s, ::s][cap.valid[::s, ::s]][:, 2] > 2.7).sum())
    assert 10 < deep < 100  # more than stray returns, too few to fit a floor
    assert work_area(cap, WorkAreaSpec(), seed=0) is None
    # with the floor in view around the same layer, the floor is the ground and the layer is kept
    wide = sb.camera(640, 512, fx=400.0)
    area = work_area(sb.render(scene, wide, seed=9), WorkAreaSpec(), seed=0)
    assert area is None or (area.crop[1] - area.crop[0]) * (area.crop[3] - area.crop[2]) > 0.5 * 640 * 512


def test_isolated_returns_beyond_the_floor_do_not_stop_the_crop():
    # a noisy sensor's floor has a tail of single samples far beyond it (here 0.2% of the view,
    # 40 cm beyond); unlike a gap they are not neighbours on the sample grid
    cap = sb.render(load_scene(), CAM, seed=10)
    pts = cap.points.copy()
    s = sample_stride(cap.shape)
    rng = np.random.default_rng(3)
    rows = rng.choice(np.arange(0, cap.shape[0], 3 * s), 40) + s * rng.integers(0, 3, 40)
    cols = rng.choice(np.arange(0, cap.shape[1], 3 * s), 40) + s * rng.integers(0, 3, 40)
    pts[rows, cols] *= np.float32(3.2 / 2.8)
    noisy = type(cap)(cap.intensity, pts, cap.camera)
    assert work_area(noisy, WorkAreaSpec(), seed=0) is not None
    assert work_area(noisy, WorkAreaSpec(), seed=0).crop == work_area(cap, WorkAreaSpec(), seed=0).crop


def test_a_load_that_loses_depth_in_specks_stays_in_the_crop():
    # a dark pack seen by a consumer RGB-D camera keeps depth on only some pixels: about half of
    # its samples are unmeasured, scattered, so hardly any 3x3 block of samples is wholly raised;
    # the crop must still hold it (unmeasured samples neither raise nor lower a block)
    dark = sb.BoxTop(-0.6, 0.0, 0.30, 0.40, 0.30)
    scene = sb.Scene(boxes=[sb.BoxTop(0.20, -0.10, 0.25, 0.25, 0.45), dark])
    cap = sb.render(scene, CAM, seed=11)
    pts = cap.points.copy()
    on_dark = sb.label_image(sb.Scene(boxes=[dark]), CAM) > 0
    rng = np.random.default_rng(4)
    pts[on_dark & (rng.random(on_dark.shape) < 0.5)] = np.nan
    specked = type(cap)(cap.intensity, pts, cap.camera)
    s = sample_stride(cap.shape)
    grid_dark = on_dark[::s, ::s]
    lost = ~specked.valid[::s, ::s]
    assert 0.4 < lost[grid_dark].mean() < 0.6
    r0, r1, c0, c1 = work_area(specked, WorkAreaSpec(), seed=0).crop
    rows, cols = np.nonzero(on_dark)
    margin_px = 0.1 * 600.0 / 2.8
    assert c0 <= cols.min() - margin_px + s and r0 <= rows.min() - margin_px + s
    assert r1 >= rows.max() + margin_px - s
    # and a capture without the dark pack's depth at all crops to the other box alone
    gone = type(cap)(cap.intensity, np.where(on_dark[..., None], np.float32(np.nan), cap.points), cap.camera)
    assert work_area(gone, WorkAreaSpec(), seed=0).crop[2] > cols.max()
