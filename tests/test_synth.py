"""Synthetic scenes: determinism, ground truth consistent with the rendering, occlusion, tight
packs, sensor effects. Small images (scale 0.25 -> 320x256) keep it fast."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from framework.types import SyntheticScene
from plugins.synth.layouts import CATEGORY_KIND, TABLE1_ITEMS, CameraSpec, ItemSpec, Layout, load_layout
from plugins.synth.meshes import PART_TOP
from plugins.synth.source import SyntheticSource
from plugins.synth.truth import projected_polygon_mask

LAYOUTS = Path(__file__).resolve().parents[1] / "configs" / "layouts"


def source(scale: float = 0.25, seed: int = 0, **kw: object) -> SyntheticSource:
    return SyntheticSource(SyntheticSource.Params(scale=scale, **kw), seed=seed)


def render(layout: Layout, scale: float = 0.25, seed: int = 0, **kw: object) -> SyntheticScene:
    from plugins.synth.source import render_layout
    return render_layout(layout, np.random.SeedSequence([seed, 0, 1]), SyntheticSource.Params(scale=scale, **kw))


@pytest.fixture(scope="module")
def categories() -> SyntheticScene:
    return source(layout_file=str(LAYOUTS / "categories.yaml")).generate(0)


def test_same_seed_same_scene_and_independent_of_other_indices() -> None:
    a = source(seed=5).generate(2)
    src = source(seed=5)
    src.generate(0)
    b = src.generate(2)
    assert np.array_equal(a.capture.points, b.capture.points, equal_nan=True)
    assert np.array_equal(a.capture.intensity, b.capture.intensity)
    assert a.layout_text == b.layout_text
    assert [g.category for g in a.ground_truth] == [g.category for g in b.ground_truth]
    c = source(seed=6).generate(2)
    assert c.layout_text != a.layout_text


def test_every_category_present_with_its_kind(categories: SyntheticScene) -> None:
    cats = [g.category for g in categories.ground_truth]
    assert sorted(set(cats)) == sorted(TABLE1_ITEMS)  # the paper's categories (lying_cylinders: own layout)
    assert cats.count("boxes") == 2  # a boxes grid expands to one item per carton
    for g in categories.ground_truth:
        assert g.kind == CATEGORY_KIND[g.category]
        assert g.size[0] >= g.size[1] > 0
        R = g.pose[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
        assert R[2, 2] < -0.99  # item +z (up) points towards the camera (camera z forward)
        assert not g.occluded


def _outline_from_above(scene: SyntheticScene, i: int, top: np.ndarray) -> np.ndarray:
    """Mask of the item's rendered top surface seen from above: its clean 3D points dropped
    along the item's z onto the top-face plane, projected, and their convex hull filled (each
    point widened by half a pixel, as the pixels it stands for)."""
    g = scene.ground_truth[i]
    cam = scene.capture.camera
    depth = scene.debug["depth_clean"]
    p = cam.unproject_depth(np.where(top, depth, 0))[top].astype(np.float64)
    inv = np.linalg.inv(g.pose)
    local = p @ inv[:3, :3].T + inv[:3, 3]
    local[:, 2] = 0.0
    uv = cam.project(local @ g.pose[:3, :3].T + g.pose[:3, 3])
    corners = (uv[:, None, :] + np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])).reshape(-1, 2)
    hull = cv2.convexHull(np.round(corners * 16).astype(np.int32))
    mask = np.zeros(top.shape, np.uint8)
    cv2.fillPoly(mask, [hull], 1, shift=4)
    return mask.astype(bool)


def test_projected_gt_top_face_covers_rendered_top_face(categories: SyntheticScene) -> None:
    """Flat tops: the projected GT rectangle and the pixels the top face was rendered into agree
    (IoU > 0.9). Packs and sacks: the GT rectangle bounds the rendered product tops / sack top
    seen from above (orthographically onto the top-face plane), IoU > 0.9."""
    cam = categories.capture.camera
    item, part = categories.debug["item"], categories.debug["part"]
    for i, g in enumerate(categories.ground_truth):
        rect = projected_polygon_mask(cam, g.top_corners())
        top = (item == i + 1) & (part == PART_TOP)
        assert top.sum() > 200, g.category
        if g.kind == "shrink_wrap" or g.category == "grains":
            top = _outline_from_above(categories, i, top)
        iou = (rect & top).sum() / (rect | top).sum()
        assert iou > 0.9, (g.category, iou)


def test_gt_pose_matches_rendered_surface(categories: SyntheticScene) -> None:
    """Clean rendered top-face points lie in the GT top plane (z = 0 in the item frame) within
    the GT rectangle; for packs the product tops (caps, rims) reach the plane."""
    cam = categories.capture.camera
    depth = categories.debug["depth_clean"]
    item, part = categories.debug["item"], categories.debug["part"]
    pts = cam.unproject_depth(np.where(np.isfinite(depth), depth, 0))
    for i, g in enumerate(categories.ground_truth):
        sel = (item == i + 1) & (part == PART_TOP)
        p = pts[sel].astype(np.float64)
        inv = np.linalg.inv(g.pose)
        local = p @ inv[:3, :3].T + inv[:3, 3]
        assert np.abs(local[:, 0]).max() <= g.size[0] / 2 + 0.004, g.category
        assert np.abs(local[:, 1]).max() <= g.size[1] / 2 + 0.004, g.category
        assert local[:, 2].max() == pytest.approx(0.0, abs=1.5e-3), g.category
        if g.category in ("case", "box", "boxes", "packs"):
            assert np.abs(local[:, 2]).max() < 1e-3, g.category  # flat tops lie in the plane
        np.testing.assert_allclose(local[:, :2].mean(0), 0.0, atol=0.012 if g.kind == "box" else 0.02)


def test_occlusion_flag_on_two_layers() -> None:
    scene = source(layout_file=str(LAYOUTS / "two_layers.yaml")).generate(0)
    assert [g.occluded for g in scene.ground_truth] == [True, True, False, False]
    lower = scene.ground_truth[0]
    upper = scene.ground_truth[3]
    assert upper.pose[2, 3] < lower.pose[2, 3] - 0.15  # 20 cm closer to the camera


def test_tight_packs_marked_and_gapped_packs_not() -> None:
    tight = source(layout_file=str(LAYOUTS / "tight_bottles.yaml")).generate(0)
    assert [g.category for g in tight.ground_truth] == ["bottles_tight", "bottles_tight", "box"]
    demo = source(layout_file=str(LAYOUTS / "demo.yaml")).generate(0)
    bottles = [g for g in demo.ground_truth if g.category.startswith("bottles")]
    assert [g.category for g in bottles] == ["bottles", "bottles"]
    gap = abs(bottles[0].pose[1, 3] - bottles[1].pose[1, 3]) - bottles[0].size[1] / 2 - bottles[1].size[1] / 2
    assert gap == pytest.approx(0.02, abs=0.004)


def _tall_box(height: float) -> Layout:
    return Layout(seed=1, pallet="none", camera=CameraSpec(distance_m=2.5),
                  items=[ItemSpec(category="box", position_m=(0.0, 0.0), size_m=(0.3, 0.3, height), albedo=0.6)])


def test_projector_shadow_beside_tall_box() -> None:
    scene = render(_tall_box(0.6), scale=0.5)
    item = scene.debug["item"]
    valid = np.isfinite(scene.capture.points[..., 2])
    rows = np.flatnonzero(item.any(axis=1))
    rows = rows[len(rows) // 4: 3 * len(rows) // 4]
    cols = np.flatnonzero(item.any(axis=0))
    u0, u1 = cols.min(), cols.max()
    left = valid[rows][:, u0 - 12:u0 - 2]    # floor on the side away from the projector (+x)
    right = valid[rows][:, u1 + 3:u1 + 13]
    assert left.mean() < 0.1
    assert right.mean() > 0.8
    assert valid[item == 1].mean() > 0.9   # the lit top itself is measured


def test_depth_noise_grows_like_z_squared() -> None:
    scene = render(_tall_box(0.3), scale=0.5)
    z = scene.capture.points[..., 2]
    clean = scene.debug["depth_clean"]
    top = (scene.debug["item"] == 1) & (scene.debug["part"] == PART_TOP)
    top = cv2.erode(top.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & np.isfinite(z)
    err = (z - clean)[top]
    expected = 1.2e-4 * float(np.median(clean[top])) ** 2
    assert abs(float(np.mean(err))) < 3e-4
    assert 0.6 * expected < float(np.std(err)) < 1.6 * expected


def test_film_returns_on_pack_below_the_caps() -> None:
    layout = Layout(seed=2, camera=CameraSpec(distance_m=2.5), items=[
        ItemSpec(category="bottles", position_m=(0.0, 0.0), grid=(4, 3), diameter_m=0.08, height_m=0.27,
                 film_density=0.5)])
    scene = render(layout, scale=0.5)
    film = np.isfinite(scene.debug["film_depth"])
    z = scene.capture.points[..., 2]
    measured = film & np.isfinite(z)
    assert measured.sum() > 30
    close = np.abs(z[measured] - scene.debug["film_depth"][measured]) < 0.01
    assert close.mean() > 0.8  # those pixels measure the film, not what is behind it
    cap_plane = scene.ground_truth[0].pose[2, 3]
    assert (scene.debug["film_depth"][film] > cap_plane + 0.01).all()  # well below the caps


def test_transparent_bodies_mostly_missing_caps_measured() -> None:
    layout = Layout(seed=2, camera=CameraSpec(distance_m=2.5), items=[
        ItemSpec(category="bottles", position_m=(0.3, 0.0), grid=(3, 2), diameter_m=0.09, height_m=0.3,
                 albedo=0.85)])
    scene = render(layout, scale=0.5)
    valid = np.isfinite(scene.capture.points[..., 2])
    clean = scene.debug["depth_clean"]
    cap_plane = scene.ground_truth[0].pose[2, 3]
    on_item = scene.debug["item"] == 1
    caps = on_item & (clean < cap_plane + 0.004)
    assert caps.sum() > 30 and valid[caps].mean() > 0.7


def test_rgbd_profile_size_noise_and_misregistration() -> None:
    scene = render(_tall_box(0.3).model_copy(update={"camera": CameraSpec(sensor="rgbd_consumer", distance_m=1.2)}),
                   scale=0.5)
    cam = scene.capture.camera
    assert (cam.width, cam.height) == (320, 240)
    assert scene.sensor == "rgbd_consumer"
    z = scene.capture.points[..., 2]
    clean = scene.debug["depth_clean"]
    top = (scene.debug["item"] == 1) & (scene.debug["part"] == PART_TOP)
    top = cv2.erode(top.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & np.isfinite(z)
    rel = ((z - clean) / clean)[top]
    assert 0.004 < float(np.std(rel)) < 0.02


def test_random_scenes_from_mixes_render() -> None:
    for mix in ("table1", "mixed", "tight"):
        scene = source(mix=mix, seed=3).generate(1)
        assert scene.ground_truth, mix
        assert np.isfinite(scene.capture.points[..., 2]).mean() > 0.5
        assert 0.02 < float(scene.capture.intensity.mean()) < 0.9
    tight = [g.category for i in range(3) for g in source(mix="tight", seed=3).generate(i).ground_truth]
    assert any(c.endswith("_tight") for c in tight)


def test_loaded_layout_round_trips() -> None:
    import yaml

    from plugins.synth.layouts import layout_from_data, layout_to_yaml

    lay = load_layout(LAYOUTS / "demo.yaml")
    again = layout_from_data(yaml.safe_load(layout_to_yaml(lay)), "<text>")
    assert again == lay
