"""plane_ransac pose estimator: box tops (flat and tilted, with planted outliers) and packs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scene_builder as sb
from pydantic import ValidationError

from framework.plugin_manager import build_registry, get_plugin_manager
from framework.types import Capture, Group, Item, PoseFailure, Regions
from plugins.plane_ransac import PlaneRansac, covered_fraction, cross3, edge_inset_m, lattice_rect, min_area_rect
from plugins.surface_graph import SurfaceGraphGrouper

CAM = sb.camera(480, 400, fx=1000.0)  # 2.3-2.5 mm pixels at these depths


def angle_deg(a, b, sign_free=False):
    c = float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(1.0, abs(c) if sign_free else c))))


def assert_pose(item, gt_pose, gt_size, pos_m=0.002, ang_deg=0.5, size_m=0.003):
    assert isinstance(item, Item), item
    R = item.pose[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) > 0
    assert np.linalg.norm(item.pose[:3, 3] - gt_pose[:3, 3]) < pos_m
    assert angle_deg(item.pose[:3, 2], gt_pose[:3, 2]) < ang_deg  # +z: same normal, towards camera
    assert angle_deg(item.pose[:3, 0], gt_pose[:3, 0], sign_free=True) < ang_deg  # +x: long side
    assert item.size[0] >= item.size[1]
    np.testing.assert_allclose(item.size[:2], gt_size[:2], atol=size_m)


def tilted_top(pose, sx, sy, cam=CAM, floor_z=2.8, noise_m=0.0005, seed=0):
    """Ray-cast one rectangle (item frame ``pose``) over a floor; returns (capture, labels)."""
    rng = np.random.default_rng(seed)
    du, dv = np.meshgrid((np.arange(cam.width) - cam.cx) / cam.fx, (np.arange(cam.height) - cam.cy) / cam.fy)
    rays = np.stack([du, dv, np.ones_like(du)], axis=2)
    n, c = pose[:3, 2], pose[:3, 3]
    t = (n @ c) / (rays @ n)
    local = (rays * t[..., None] - c) @ pose[:3, :3]
    inside = (np.abs(local[..., 0]) <= sx / 2) & (np.abs(local[..., 1]) <= sy / 2) & (t < floor_z)
    depth = np.where(inside, t, floor_z) + rng.normal(0, noise_m, du.shape)
    points = (rays * depth[..., None]).astype(np.float32)
    cap = Capture(intensity=np.full(du.shape, 0.5, np.float32), points=points, camera=cam)
    return cap, inside.astype(np.int32), t


def tilted_pose(x, y, z, yaw_deg, tilt_deg, tilt_axis_deg=40.0):
    base = sb.pose_of_top(x, y, z, yaw_deg)
    a = np.radians(tilt_axis_deg)
    k = np.array([np.cos(a), np.sin(a), 0.0])
    th = np.radians(tilt_deg)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rot = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    base[:3, :3] = rot @ base[:3, :3]
    return base


def with_points(cap, points):
    return Capture(intensity=cap.intensity, points=points.astype(np.float32), camera=cap.camera)


def test_registered():
    reg = build_registry(get_plugin_manager(load_entry_points=False))
    assert reg.get("pose", "plane_ransac").cls is PlaneRansac


@pytest.mark.parametrize("yaw", [0.0, 25.0, -63.0])
def test_flat_box_pose_and_size(yaw):
    box = sb.BoxTop(0.05, -0.03, 0.40, 0.30, 0.45, yaw_deg=yaw)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM)
    regions = Regions.from_labels(sb.label_image(scene, CAM), cap)
    item = PlaneRansac(seed=1).estimate(cap, regions, Group((1,)))
    gt = sb.box_gt("b", box, scene.camera_height_m)
    assert_pose(item, gt.pose, gt.size, size_m=0.002)
    assert item.kind == "box" and len(item.size) == 2
    assert 0.9 < item.score <= 1.0


def test_x_along_the_longer_side():
    box = sb.BoxTop(0.0, 0.02, 0.20, 0.45, 0.30, yaw_deg=10.0)  # longer along its local y
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM)
    item = PlaneRansac().estimate(cap, Regions.from_labels(sb.label_image(scene, CAM), cap), Group((1,)))
    gt = sb.box_gt("b", box, scene.camera_height_m)
    assert_pose(item, gt.pose, gt.size)
    long_dir = np.array([-np.sin(np.radians(10.0)), np.cos(np.radians(10.0)), 0.0])
    assert angle_deg(item.pose[:3, 0], long_dir, sign_free=True) < 0.5
    assert item.pose[0, 0] >= 0  # the sign convention: +x has a non-negative camera-x part


def test_tilted_plane_with_planted_outliers():
    pose = tilted_pose(-0.04, 0.03, 2.35, yaw_deg=30.0, tilt_deg=15.0)
    cap, labels, t_plane = tilted_top(pose, 0.42, 0.28)
    rng = np.random.default_rng(7)
    pts = cap.points.copy()
    inside = labels == 1
    rays = pts / pts[..., 2:3]
    # 1. flying pixels: 4 % of the face at random depths 2-15 cm off the plane
    idx = np.flatnonzero(inside)
    spikes = rng.choice(idx, size=idx.size // 25, replace=False)
    v, u = np.divmod(spikes, CAM.width)
    off = rng.choice([-1, 1], spikes.size) * rng.uniform(0.02, 0.15, spikes.size)
    pts[v, u] = rays[v, u] * (pts[v, u, 2] + off)[:, None]
    # 2. a 2-pixel ring of mixed pixels around the face, between face and floor, labelled as the face
    ring = (cv2.dilate(inside.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0) & ~inside
    z_mix = 0.5 * (t_plane + 2.8)
    pts[ring] = rays[ring] * z_mix[ring][:, None]
    labels[ring] = 1
    # 3. a coplanar stray blob 12 px off the face and a 1-px coplanar spur 20 px long
    vs, us = np.nonzero(inside)
    blob = (slice(int(vs.min()) - 16, int(vs.min()) - 12), slice(int(us.mean()) - 2, int(us.mean()) + 2))
    spur_v = int(np.median(vs))
    spur = (slice(spur_v, spur_v + 1), slice(int(us.max()) - 1, int(us.max()) + 20))
    for sl in (blob, spur):
        pts[sl] = rays[sl] * t_plane[sl][..., None]
        labels[sl] = 1
    cap2 = with_points(cap, pts)
    regions = Regions.from_labels(labels, cap2)
    item = PlaneRansac(seed=3).estimate(cap2, regions, Group((1,)))
    assert_pose(item, pose, (0.42, 0.28), size_m=0.004)
    assert item.score < 0.95  # the planted outliers cost score
    # without the trimming, the spur drags the rectangle out
    raw = PlaneRansac(PlaneRansac.Params(border_trim_m=0.0), seed=3).estimate(cap2, regions, Group((1,)))
    assert raw.size[0] - 0.42 > 0.01 or raw.size[1] - 0.28 > 0.01


def test_face_split_by_a_dropout_line_stays_whole():
    box = sb.BoxTop(0.02, 0.0, 0.40, 0.30, 0.40, yaw_deg=15.0)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM)
    labels = sb.label_image(scene, CAM)
    pts = cap.points.copy()
    vs, us = np.nonzero(labels == 1)
    cut = int(np.percentile(us, 35))
    pts[:, cut:cut + 2] = np.nan  # a 2-pixel column without measurements splits the face 35/65
    cap = with_points(cap, pts)
    regions = Regions.from_labels(labels, cap)
    gt = sb.box_gt("b", box, scene.camera_height_m)
    assert_pose(PlaneRansac().estimate(cap, regions, Group((1,))), gt.pose, gt.size, size_m=0.002)
    strict = PlaneRansac.Params(keep_part_fraction=1.0)
    only_largest = PlaneRansac(strict).estimate(cap, regions, Group((1,)))
    assert only_largest.size[0] < 0.36
    bridged = PlaneRansac(PlaneRansac.Params(keep_part_fraction=1.0, bridge_dropouts=True)).estimate(
        cap, regions, Group((1,)))
    assert_pose(bridged, gt.pose, gt.size, size_m=0.002)  # the 2-pixel line is bridged


def test_speckled_dark_face_keeps_its_size():
    """A dark carton loses 55 % of its pixels at random: without bridging the dropouts, the
    border trimming eats the face down to a few solid patches."""
    box = sb.BoxTop(0.0, 0.0, 0.36, 0.26, 0.40, yaw_deg=8.0)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM)
    labels = sb.label_image(scene, CAM)
    pts = cap.points.copy()
    pts[np.random.default_rng(4).random(labels.shape) < 0.55] = np.nan
    cap = with_points(cap, pts)
    labels = np.where(np.isfinite(pts[..., 2]), labels, 0)
    regions = Regions.from_labels(labels, cap)
    gt = sb.box_gt("b", box, scene.camera_height_m)
    bridged = PlaneRansac(PlaneRansac.Params(bridge_dropouts=True))
    assert_pose(bridged.estimate(cap, regions, Group((1,))), gt.pose, gt.size, size_m=0.006)
    eaten = PlaneRansac().estimate(cap, regions, Group((1,)))
    assert not isinstance(eaten, Item) or eaten.size[0] < 0.3


def test_pack_rectangle_from_product_centres():
    s, rows, cols = 0.08, 3, 4
    discs = sb.pack(-0.02, 0.03, rows, cols, s, 0.015, 0.30, yaw_deg=20.0)
    scene = sb.Scene(discs=discs)
    cam = sb.camera(320, 256, fx=500.0)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    grouping = SurfaceGraphGrouper().group(cap, regions, tuple(int(r) for r in regions.ids))
    assert len(grouping.groups) == 1
    item = PlaneRansac().estimate(cap, regions, grouping.groups[0])
    gt = sb.pack_gt("p", -0.02, 0.03, rows, cols, s, 0.30, scene.camera_height_m, yaw_deg=20.0)
    assert_pose(item, gt.pose, gt.size, pos_m=0.002, ang_deg=1.0, size_m=0.003)
    assert item.kind == "shrink_wrap"
    assert item.score > 0.9  # a full grid fills its rectangle


def test_pack_seen_in_part_keeps_the_axes_of_its_rows():
    # a 2 x 3 pack turned by 20 deg with two opposite corner tops missing (hidden, or lost to the
    # sensor): the minimum-area rectangle of the four centres left turns off the rows by 45 deg
    s, rows, cols, yaw = 0.08, 2, 3, 20.0
    discs = sb.pack(0.01, -0.02, rows, cols, s, 0.015, 0.30, yaw_deg=yaw)
    scene = sb.Scene(discs=[d for k, d in enumerate(discs) if k not in (0, rows * cols - 1)])
    cam = sb.camera(320, 256, fx=500.0)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    groups = SurfaceGraphGrouper().group(cap, regions, tuple(int(r) for r in regions.ids)).groups
    assert len(groups) == 1 and len(groups[0].region_ids) == 4
    gt = sb.pack_gt("p", 0.01, -0.02, rows, cols, s, 0.30, scene.camera_height_m, yaw_deg=yaw)
    item = PlaneRansac(PlaneRansac.Params(pack_lattice_axes=True)).estimate(cap, regions, groups[0])
    assert_pose(item, gt.pose, gt.size, pos_m=0.002, ang_deg=1.0, size_m=0.003)
    turned = PlaneRansac(PlaneRansac.Params(pack_lattice_axes=False)).estimate(cap, regions, groups[0])
    assert angle_deg(turned.pose[:3, 0], gt.pose[:3, 0], sign_free=True) > 40.0


def test_lattice_rect_axes_from_rows_and_columns():
    rng = np.random.default_rng(4)
    grid = np.array([(i, j) for i in range(4) for j in range(3)], dtype=np.float64) * 0.07
    turn = np.radians(-33.0)
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    xy = grid @ rot.T + rng.normal(0.0, 0.001, grid.shape)
    centre, axis, (long, short) = lattice_rect(xy, 0.07, 0.5)
    assert np.degrees(np.arccos(abs(axis @ rot[:, 0]))) < 0.5  # the 4-product side is the long one
    assert (long, short) == pytest.approx((0.21, 0.14), abs=0.003)
    np.testing.assert_allclose(centre, xy.mean(axis=0), atol=0.002)
    hexagonal = np.array([(i + 0.5 * (j % 2), j * np.sqrt(3) / 2) for i in range(4) for j in range(3)]) * 0.07
    assert lattice_rect(hexagonal, 0.07, 0.5) is None  # no square lattice: the minimum-area rectangle stays
    assert lattice_rect(xy[:1], 0.07, 0.5) is None
    # oblong products (63 x 40 mm) with a corner missing, whichever side's spacing the pack reports:
    # the diagonals (75 mm, within 1.25 x 63 mm) are no neighbours
    oblong = np.array([(i * 0.063, j * 0.040) for i in range(4) for j in range(6)])[1:] @ rot.T
    for spacing in (0.040, 0.063):
        centre, axis, (long, short) = lattice_rect(oblong, spacing, 0.5)
        assert np.degrees(np.arccos(min(1.0, abs(axis @ rot[:, 1])))) < 0.01  # the six-product side
        assert (long, short) == pytest.approx((0.2, 0.189), abs=1e-6)


def test_two_packs_each_get_their_rectangle():
    half = 4 * 0.08 / 2 + 0.01
    discs = sb.pack(-half, 0.0, 3, 4, 0.08, 0.015, 0.30) + sb.pack(half, 0.0, 2, 3, 0.08, 0.015, 0.30)
    scene = sb.Scene(discs=discs)
    cam = sb.camera(320, 256, fx=500.0)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    groups = SurfaceGraphGrouper().group(cap, regions, tuple(int(r) for r in regions.ids)).groups
    items = [PlaneRansac().estimate(cap, regions, g) for g in groups]
    np.testing.assert_allclose(items[0].size, (0.32, 0.24), atol=0.003)
    np.testing.assert_allclose(items[1].size, (0.24, 0.16), atol=0.003)
    np.testing.assert_allclose(items[0].center[:2], (-half, 0.0), atol=0.002)


def test_packs_pressed_together_into_one_oversized_pack_are_a_failure_not_an_item():
    # two 3 x 4 packs touching with no gap: one 3 x 8 lattice of 24 tops, 0.64 x 0.24 m
    discs = sb.pack(-0.16, 0.0, 3, 4, 0.08, 0.015, 0.30) + sb.pack(0.16, 0.0, 3, 4, 0.08, 0.015, 0.30)
    scene = sb.Scene(discs=discs)
    cam = sb.camera(320, 256, fx=400.0)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    groups = SurfaceGraphGrouper().group(cap, regions, tuple(int(r) for r in regions.ids)).groups
    assert len(groups) == 1 and len(groups[0].region_ids) == 24
    merged = PlaneRansac().estimate(cap, regions, groups[0])  # (off by default: offered as one)
    np.testing.assert_allclose(merged.size, (0.64, 0.24), atol=0.003)
    assert PlaneRansac(PlaneRansac.Params(max_pack_side_m=0.7, max_pack_products=24)).estimate(
        cap, regions, groups[0]).size == merged.size  # within both limits
    too_long = PlaneRansac(PlaneRansac.Params(max_pack_side_m=0.5)).estimate(cap, regions, groups[0])
    assert isinstance(too_long, PoseFailure) and too_long.region_ids == groups[0].region_ids
    assert too_long.reason.startswith("merged packs? a 0.63") and "24 products" in too_long.reason
    assert "max_pack_side_m 0.5" in too_long.reason
    too_many = PlaneRansac(PlaneRansac.Params(max_pack_products=12)).estimate(cap, regions, groups[0])
    assert isinstance(too_many, PoseFailure) and "max_pack_products 12" in too_many.reason


def test_degenerate_groups_are_failures_with_reasons():
    box = sb.BoxTop(0.0, 0.0, 0.30, 0.20, 0.40)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM)
    labels = np.zeros(cap.shape, np.int32)
    labels[10:12, 10:12] = 1  # 4 pixels
    labels[100:101, 150:300] = 2  # a 1-pixel line on the box top
    labels[300:340, 20:60] = 3  # floor pixels made into a random scatter
    pts = cap.points.copy()
    rng = np.random.default_rng(0)
    pts[300:340, 20:60] = rng.uniform([-1.0, 0.5, 2.0], [-0.8, 0.7, 2.8], (40, 40, 3))
    cap = with_points(cap, pts)
    regions = Regions.from_labels(labels, cap)
    est = PlaneRansac()
    few = est.estimate(cap, regions, Group((1,)))
    assert isinstance(few, PoseFailure) and not few and "too few points" in few.reason and few.region_ids == (1,)
    line = PlaneRansac(PlaneRansac.Params(border_trim_m=0.0)).estimate(cap, regions, Group((2,)))
    assert isinstance(line, PoseFailure) and "degenerate rectangle" in line.reason
    trimmed = est.estimate(cap, regions, Group((2,)))
    assert isinstance(trimmed, PoseFailure) and "after border trimming" in trimmed.reason
    scatter = PlaneRansac(PlaneRansac.Params(curved_band_m=0.0)).estimate(cap, regions, Group((3,)))
    assert isinstance(scatter, PoseFailure) and "plane explains only" in scatter.reason
    lone = est.estimate(cap, regions, Group((2,), info={"spacing_m": 0.0}))  # no usable spacing: box path
    assert isinstance(lone, PoseFailure)


def test_same_seed_same_pose_bit_for_bit():
    pose = tilted_pose(0.02, -0.01, 2.4, yaw_deg=-12.0, tilt_deg=8.0)
    cap, labels, _ = tilted_top(pose, 0.35, 0.25, noise_m=0.002, seed=4)
    regions = Regions.from_labels(labels, cap)
    a = PlaneRansac(seed=11).estimate(cap, regions, Group((1,)))
    b = PlaneRansac(seed=11).estimate(cap, regions, Group((1,)))
    assert np.array_equal(a.pose, b.pose) and a.size == b.size and a.score == b.score
    c = PlaneRansac(seed=12).estimate(cap, regions, Group((1,)))
    assert_pose(c, pose, (0.35, 0.25), size_m=0.004)


def test_helpers_and_params():
    centre, axis, size = min_area_rect(np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.1], [0.0, 0.1]]))
    np.testing.assert_allclose(centre, (0.15, 0.05), atol=1e-6)
    np.testing.assert_allclose(size, (0.3, 0.1), atol=1e-6)
    assert abs(axis[1]) < 1e-6
    _, axis1, size1 = min_area_rect(np.array([[0.1, 0.2]]))
    assert size1 == (0.0, 0.0) and axis1.tolist() == [1.0, 0.0]
    gx, gy = edge_inset_m(np.array([1.0, 0.0, 0.0]), 0.4, 0.3, 0.002, 0.5)
    assert gx == pytest.approx(0.001) and gy == pytest.approx(0.001)
    assert edge_inset_m(np.array([np.cos(0.3), np.sin(0.3), 0.0]), 0.4, 0.3, 0.002, 0.5) == (0.0, 0.0)
    with pytest.raises(ValidationError, match="distance_threshold_m"):
        PlaneRansac.Params(distance_threshold_m=-0.001)


@pytest.mark.slow
def test_speed_per_box_at_sensor_resolution(request):
    """Median time per box item at 1280x1024 (~73 k points each): opt in with ``-m slow -s``."""
    if "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("benchmark: opt in with -m slow")
    import time

    cam = sb.camera(1280, 1024, fx=2030.0)
    rng = np.random.default_rng(1)
    boxes = [sb.BoxTop(-0.6 + 0.42 * i, -0.45 + 0.33 * j, 0.38, 0.30, 0.3 + 0.05 * rng.random(),
                       yaw_deg=float(rng.uniform(-20, 20))) for i in range(4) for j in range(4)]
    scene = sb.Scene(boxes=boxes)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    regions.pixels(1)  # the per-capture pixel index is shared by all stages: not per item
    est = PlaneRansac()
    times = []
    for _ in range(5):
        for rid in regions.ids:
            t0 = time.perf_counter()
            item = est.estimate(cap, regions, Group((int(rid),)))
            times.append((time.perf_counter() - t0) * 1000.0)
            assert isinstance(item, Item)
    median = float(np.median(times))
    print(f"plane_ransac: median {median:.2f} ms per box over {len(times)} calls")
    assert median < 6.0  # target 3 ms; loose bound for loaded machines


def test_bulged_top_uses_the_mean_plane_of_a_wider_band():
    """A sack-like dome (40 mm high) is no plane at 5 mm, but its mean plane gives the top face."""
    import scene_builder as sb

    cam = sb.camera(320, 256, fx=500.0)
    scene = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.5, 0.3, 0.2)])
    cap = sb.render(scene, cam)
    labels = sb.label_image(scene, cam)
    pts = cap.points.copy()
    inside = labels == 1
    x, y = pts[..., 0] / 0.25, pts[..., 1] / 0.15
    dome = 0.04 * np.clip((1.0 - x * x) * (1.0 - y * y), 0.0, 1.0)
    pts[..., 2] = np.where(inside, pts[..., 2] - dome, pts[..., 2])
    cap = with_points(cap, pts)
    regions = Regions.from_labels(labels, cap)
    strict = PlaneRansac(PlaneRansac.Params(curved_band_m=0.0)).estimate(cap, regions, Group((1,)))
    assert isinstance(strict, PoseFailure) and "plane explains only" in strict.reason
    item = PlaneRansac().estimate(cap, regions, Group((1,)))
    assert isinstance(item, Item)
    assert abs(item.size[0] - 0.5) < 0.02 and abs(item.size[1] - 0.3) < 0.02
    assert np.degrees(np.arccos(abs(item.pose[2, 2]))) < 2.0


def test_cross3_equals_numpy_cross_exactly():
    rng = np.random.default_rng(5)
    for dtype in (np.float64, np.float32):
        for _ in range(200):
            a, b = rng.normal(size=(2, 3)).astype(dtype)
            assert np.array_equal(cross3(a, b), np.cross(a, b))
            assert cross3(a, b).dtype == np.cross(a, b).dtype


def test_a_face_with_an_item_standing_on_it_is_reported_covered():
    # a 0.2 x 0.2 m box stands on a corner of a 0.5 x 0.4 m one: its visible top is an L whose
    # rectangle is the whole lower face, 20% of it under a surface 20 cm higher
    lower = sb.BoxTop(0.0, 0.0, 0.50, 0.40, 0.30)
    upper = sb.BoxTop(0.15, 0.10, 0.20, 0.20, 0.50)
    beside = sb.BoxTop(-0.45, 0.0, 0.30, 0.30, 0.55)  # taller, standing on the floor next to it
    scene = sb.Scene(boxes=[lower, upper, beside])
    cap = sb.render(scene, CAM)
    regions = Regions.from_labels(sb.label_image(scene, CAM), cap)
    plain = PlaneRansac().estimate(cap, regions, Group((1,)))
    assert isinstance(plain, Item)
    assert_pose(plain, sb.box_gt("l", lower, scene.camera_height_m).pose, (0.50, 0.40), pos_m=0.004)
    fraction = covered_fraction(cap, plain.top_corners(), plain.pose[:3, 2], plain.center, 0.05)
    assert fraction == pytest.approx(0.04 / 0.20, abs=0.02)
    checked = PlaneRansac(PlaneRansac.Params(max_covered_fraction=0.1))
    out = checked.estimate(cap, regions, Group((1,)))
    assert isinstance(out, PoseFailure) and out.reason.startswith("covered: ")
    assert "% of its top face lies under surfaces 5 cm" in out.reason
    for label in (2, 3):  # the item on top and the taller neighbour are free
        assert isinstance(checked.estimate(cap, regions, Group((label,))), Item)
    assert covered_fraction(cap, plain.top_corners(), plain.pose[:3, 2], plain.center, 0.25) == 0.0
