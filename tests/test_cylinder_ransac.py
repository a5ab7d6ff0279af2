"""cylinder_ransac: fits on points sampled from known cylinders (upper half, noise, outliers),
the top-face pose convention, determinism, expected failures, and the whole path on a small
rendered capture (organised cloud with a lying cylinder, so the capture's normals are used),
through the engine, and against plane_ransac on the same region."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import scene_builder as sb
from pydantic import ValidationError

from framework.config import load_config
from framework.engine import Engine
from framework.evaluation.rectangles import iou_matrix, project_rectangles
from framework.types import Camera, Capture, Group, Item, PoseFailure, Regions
from plugins.cylinder_ransac import CylinderRansac, fit_cylinder

UP = np.array([0.0, 0.0, -1.0])  # towards a camera looking straight down


# -- test data -------------------------------------------------------------------------------
def axis_of(yaw_deg: float) -> np.ndarray:
    return np.array([np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg)), 0.0])


def sample_upper_half(n: int, radius: float, length: float, yaw_deg: float, centre: np.ndarray,
                      noise_m: float, normal_noise: float, outlier_ratio: float,
                      seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) and unit normals (N, 3) on the camera-facing half of a lying cylinder whose
    axis midpoint is ``centre``; the first ``outlier_ratio * n`` are uniform clutter."""
    rng = np.random.default_rng(seed)
    a = axis_of(yaw_deg)
    side = np.cross(UP, a)
    theta = rng.uniform(-0.45 * np.pi, 0.45 * np.pi, n)
    radial = np.outer(np.cos(theta), UP) + np.outer(np.sin(theta), side)
    pts = centre + np.outer(rng.uniform(-length / 2, length / 2, n), a) + radius * radial
    pts += rng.normal(0.0, noise_m, pts.shape)
    nrm = radial + rng.normal(0.0, normal_noise, radial.shape)
    k = int(outlier_ratio * n)
    pts[:k] = centre + rng.uniform(-0.5, 0.5, (k, 3)) * [length + 0.2, 0.6, 0.4]
    nrm[:k] = rng.normal(size=(k, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm *= -np.sign(nrm[:, 2:3] + 1e-12)  # towards the camera, like capture.normals
    return pts, nrm


def expected_pose(centre: np.ndarray, radius: float, length: float, yaw_deg: float) -> tuple[np.ndarray, tuple]:
    """Ground truth top face of a lying cylinder (axis midpoint ``centre``) seen from above."""
    x = axis_of(yaw_deg)
    size = (length, 2 * radius, 2 * radius)
    if length < 2 * radius:
        x = np.cross(UP, x)
        size = (2 * radius, length, 2 * radius)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, np.cross(UP, x), UP
    pose[:3, 3] = centre + radius * UP
    return pose, size


def axis_angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two lines (sign-free), degrees."""
    return float(np.degrees(np.arccos(min(1.0, abs(float(u @ v)) / np.linalg.norm(u) / np.linalg.norm(v)))))


@dataclass
class LyingCylinder:
    """A cylinder lying on the floor (or ``base_m`` above it), axis horizontal at ``yaw_deg``,
    centred at camera (x, y); mantle and flat end caps are ray-cast exactly."""

    x: float
    y: float
    radius_m: float
    length_m: float
    yaw_deg: float = 0.0
    base_m: float = 0.0
    albedo: float = 0.55

    def axis_midpoint(self, camera_height_m: float) -> np.ndarray:
        return np.array([self.x, self.y, camera_height_m - self.base_m - self.radius_m])


def render_with_cylinder(cyl: LyingCylinder, scene: sb.Scene | None = None, cam: Camera | None = None,
                         depth_noise_m: float = 0.001, seed: int = 0) -> tuple[Capture, np.ndarray]:
    """The scene (floor, boxes, discs) rendered by ``scene_builder`` with a lying cylinder
    z-buffered in; returns the capture and the (H, W) bool mask of the cylinder's pixels."""
    scene = scene or sb.Scene()
    cam = cam or sb.camera()
    base = sb.render(scene, cam, depth_noise_m=0.0, intensity_noise=0.0)
    du, dv = np.meshgrid((np.arange(cam.width) - cam.cx) / cam.fx, (np.arange(cam.height) - cam.cy) / cam.fy)
    d = np.stack([du, dv, np.ones_like(du)], axis=2)
    a = axis_of(cyl.yaw_deg)
    q = cyl.axis_midpoint(scene.camera_height_m)
    r, half = cyl.radius_m, cyl.length_m / 2
    da, qa = d @ a, float(q @ a)
    dp, qp = d - da[..., None] * a, q - qa * a
    qa2 = 2.0 * np.einsum("hwc,c->hw", dp, qp)
    aa = np.einsum("hwc,hwc->hw", dp, dp)
    disc = qa2 ** 2 - 4.0 * aa * (qp @ qp - r * r)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (qa2 - np.sqrt(disc)) / (2.0 * aa)
        z = np.where((disc >= 0) & (np.abs(t * da - qa) <= half), t, np.inf)
        for sign in (-1.0, 1.0):  # end caps: the planes (p - q) . a = +-L/2
            tc = (sign * half + qa) / da
            off = tc[..., None] * d - q - sign * half * a
            cap = (tc > 0) & (np.einsum("hwc,hwc->hw", off, off) <= r * r)
            z = np.where(cap & (tc < z), tc, z)
    hit = z < base.points[..., 2]
    rng = np.random.default_rng(seed)
    depth = np.where(hit, z, base.points[..., 2]) + rng.normal(0.0, depth_noise_m, hit.shape)
    points = (d * depth[..., None]).astype(np.float32)
    intensity = np.where(hit, cyl.albedo, base.intensity) + rng.normal(0.0, 0.01, hit.shape)
    capture = Capture(intensity=np.clip(intensity, 0, 1).astype(np.float32), points=points, camera=cam,
                      name="cylinder-scene")
    return capture, hit


ROLL = LyingCylinder(x=0.08, y=-0.05, radius_m=0.15, length_m=0.6, yaw_deg=20.0)
CAM = sb.camera(320, 256, fx=500.0)  # 5.6 mm pixels at 2.8 m


@pytest.fixture(scope="module")
def roll_capture() -> tuple[Capture, Regions, np.ndarray, tuple]:
    capture, hit = render_with_cylinder(ROLL, cam=CAM, seed=1)
    regions = Regions.from_labels(hit.astype(np.int32), capture)
    pose, size = expected_pose(ROLL.axis_midpoint(2.8), ROLL.radius_m, ROLL.length_m, ROLL.yaw_deg)
    return capture, regions, pose, size


def estimator(seed: int = 0, **params) -> CylinderRansac:
    return CylinderRansac(CylinderRansac.Params(**params), seed=seed)


def fit(points: np.ndarray, normals: np.ndarray, seed: int = 0, **params):
    return fit_cylinder(points, normals, CylinderRansac.Params(**params), np.random.default_rng(seed))


# -- fits on sampled cylinders ----------------------------------------------------------------
CASES = [  # radius, length, yaw, axis midpoint
    (0.20, 0.80, 25.0, (0.10, -0.05, 2.50)),
    (0.12, 0.50, -70.0, (-0.40, 0.30, 2.90)),
    (0.30, 1.20, 90.0, (0.00, 0.20, 2.30)),
]


@pytest.mark.parametrize(("radius", "length", "yaw", "centre"), CASES)
def test_fit_recovers_a_known_cylinder_despite_outliers(radius, length, yaw, centre):
    centre = np.array(centre)
    pts, nrm = sample_upper_half(6000, radius, length, yaw, centre, noise_m=0.001, normal_noise=0.03,
                                 outlier_ratio=0.25, seed=7)
    out = fit(pts, nrm)
    assert not isinstance(out, str), out
    pose, size, score = out
    gt_pose, gt_size = expected_pose(centre, radius, length, yaw)
    assert axis_angle_deg(pose[:3, 0], axis_of(yaw)) < 1.0
    assert abs(size[1] / 2 - radius) < 0.003
    assert abs(size[2] - 2 * radius) < 0.006
    assert np.linalg.norm(pose[:3, 3] - gt_pose[:3, 3]) < 0.004
    assert abs(size[0] - length) < 0.008
    assert 0.6 < score <= 1.0  # 75 % inliers, residual well below the threshold


def test_pose_convention_x_along_axis_z_up_proper_rotation():
    centre = np.array([0.3, 0.2, 2.6])
    pts, nrm = sample_upper_half(3000, 0.18, 0.7, 140.0, centre, 0.001, 0.03, 0.1, seed=3)
    pose, size, _ = fit(pts, nrm)
    rot = pose[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    assert axis_angle_deg(rot[:, 0], axis_of(140.0)) < 1.0  # +x along the axis
    assert rot[0, 0] >= 0  # sign convention shared with plane_ransac: +x has camera x >= 0
    assert abs(rot[:, 2] @ rot[:, 0]) < 1e-9 and rot[:, 2] @ UP > 0.9999  # +z up, towards the camera
    assert size[0] >= size[1] and size[1] == size[2]
    # the origin is on the top line: radius above the axis
    assert pose[2, 3] == pytest.approx(centre[2] - 0.18, abs=0.003)


def test_short_fat_cylinder_swaps_axes_so_x_is_the_longer_side():
    centre = np.array([-0.1, 0.1, 2.7])
    pts, nrm = sample_upper_half(4000, 0.25, 0.3, 10.0, centre, 0.001, 0.03, 0.1, seed=4)
    pose, size, _ = fit(pts, nrm)
    gt_pose, gt_size = expected_pose(centre, 0.25, 0.3, 10.0)
    assert size[0] == pytest.approx(0.5, abs=0.006) and size[1] == pytest.approx(0.3, abs=0.008)
    assert size[2] == pytest.approx(size[0])
    assert axis_angle_deg(pose[:3, 1], axis_of(10.0)) < 1.0  # the cylinder axis is now +-y
    assert axis_angle_deg(pose[:3, 0], gt_pose[:3, 0]) < 1.0
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    assert pose[:3, 2] @ UP > 0.9999
    np.testing.assert_allclose(pose[:3, 3], gt_pose[:3, 3], atol=0.004)


def test_same_seed_gives_the_identical_pose():
    pts, nrm = sample_upper_half(5000, 0.2, 0.8, 30.0, np.array([0, 0, 2.6]), 0.001, 0.03, 0.3, seed=9)
    a, b = fit(pts, nrm, seed=11), fit(pts, nrm, seed=11)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and a[2] == b[2]
    c = fit(pts, nrm, seed=12)  # another seed: another sample, the same answer within noise
    np.testing.assert_allclose(c[0], a[0], atol=1e-3)


# -- expected failures -------------------------------------------------------------------------
def test_flat_plane_is_a_failure_with_a_reason():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.3, 0.3, 4000), rng.uniform(-0.2, 0.2, 4000),
                           2.5 + rng.normal(0, 0.001, 4000)])
    nrm = UP + rng.normal(0, 0.01, (4000, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    out = fit(pts, nrm)
    assert isinstance(out, str) and "flat" in out


def test_too_few_points_is_a_failure():
    pts, nrm = sample_upper_half(30, 0.2, 0.8, 0.0, np.array([0, 0, 2.6]), 0.001, 0.03, 0.0, seed=1)
    assert fit(pts, nrm) == "too few points: 30 with a normal < min_points 50"


def test_radius_outside_the_range_is_a_failure():
    pts, nrm = sample_upper_half(3000, 0.2, 0.8, 0.0, np.array([0, 0, 2.6]), 0.001, 0.03, 0.0, seed=1)
    out = fit(pts, nrm, max_radius_m=0.1)
    assert isinstance(out, str) and "radius" in out


def test_standing_cylinder_is_a_failure_advising_plane_ransac():
    rng = np.random.default_rng(2)
    theta, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(2.3, 2.6, 3000)
    radial = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)])
    pts = np.array([0.5, 0.0, 0.0]) + 0.15 * radial + np.outer(z, [0, 0, 1.0])
    out = fit(pts, radial)
    assert isinstance(out, str) and "standing" in out and "plane_ransac" in out


def test_params_are_validated():
    with pytest.raises(ValidationError, match="min_radius_m"):
        CylinderRansac.Params(min_radius_m=0.5, max_radius_m=0.2)
    with pytest.raises(ValidationError):
        CylinderRansac.Params(distance_threshold_m=-0.001)
    with pytest.raises(ValidationError):
        CylinderRansac.Params(distance_threshold_mm=5)


# -- a rendered capture: the capture's own normals --------------------------------------------
def check_against_truth(item: Item, gt_pose: np.ndarray, gt_size: tuple) -> None:
    assert axis_angle_deg(item.pose[:3, 0], gt_pose[:3, 0]) < 1.0
    assert item.pose[:3, 2] @ UP > 0.9999
    assert abs(item.size[1] - gt_size[1]) < 0.006  # diameter: radius within 3 mm
    assert abs(item.size[0] - gt_size[0]) < 0.015  # length: ends are 5.6 mm pixels
    assert np.linalg.norm(item.center - gt_pose[:3, 3]) < 0.006
    assert len(item.size) == 3 and item.size[2] == pytest.approx(item.size[1])


def test_estimate_on_a_rendered_capture_uses_its_normals(roll_capture):
    capture, regions, gt_pose, gt_size = roll_capture
    assert len(regions) == 1 and regions.pixel_count[0] > 4000
    item = estimator().estimate(capture, regions, Group(region_ids=(int(regions.ids[0]),)))
    assert isinstance(item, Item), item
    check_against_truth(item, gt_pose, gt_size)
    assert item.region_ids == (int(regions.ids[0]),) and 0.5 < item.score <= 1.0
    iou = iou_matrix(project_rectangles(gt_pose[None], np.array([gt_size]), capture.camera),
                     project_rectangles(item.pose[None], np.array([item.size]), capture.camera))
    assert iou[0, 0] > 0.95


def test_a_flat_box_top_region_is_a_pose_failure():
    capture = sb.render(sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.5, 0.4, 0.3, yaw_deg=15.0)]), CAM)
    regions = Regions.from_labels(sb.label_image(sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.5, 0.4, 0.3,
                                                                            yaw_deg=15.0)]), CAM), capture)
    out = estimator().estimate(capture, regions, Group(region_ids=(1,)))
    assert isinstance(out, PoseFailure) and not out and out.reason and out.region_ids == (1,)


def test_through_the_engine_with_the_toy_segmenter(write_yaml, toy_pm):
    """A roll and a flat carton both routed to cylinder_ransac: the roll is found, the carton is
    a recorded PoseFailure (not an exception, not a bogus cylinder)."""
    scene = sb.Scene(boxes=[sb.BoxTop(-0.55, 0.35, 0.30, 0.20, 0.25)])
    capture, _ = render_with_cylinder(ROLL, scene=scene, cam=CAM, seed=2)
    gt_pose, gt_size = expected_pose(ROLL.axis_midpoint(2.8), ROLL.radius_m, ROLL.length_m, ROLL.yaw_deg)
    cfg = {"seed": 4,
           "segmenter": {"plugin": "toy_depth", "params": {"min_height_m": 0.03}},
           "classifier": {"plugin": "toy_area", "params": {"big_area_m2": 0.02}},
           "routes": {"big": {"kind": "box", "grouper": {"plugin": "toy_single"},
                              "pose": {"plugin": "cylinder_ransac", "params": {"normal_threshold_deg": 20}}},
                      "small": "drop"}}
    result = Engine(load_config(write_yaml("cyl.yaml", cfg)), pm=toy_pm).run(capture)
    assert len(result.items) == 1 and len(result.failures) == 1
    item = result.items[0]
    assert item.stages == {"grouper": "toy_single", "pose": "cylinder_ransac"} and item.kind == "box"
    check_against_truth(item, gt_pose, gt_size)
    assert result.failures[0].stages["pose"] == "cylinder_ransac" and result.failures[0].reason


def test_much_closer_to_the_truth_than_plane_ransac(roll_capture):
    plane_mod = pytest.importorskip("plugins.plane_ransac")
    capture, regions, gt_pose, gt_size = roll_capture
    group = Group(region_ids=(int(regions.ids[0]),))
    cyl = estimator().estimate(capture, regions, group)
    # a generous threshold so the plane fitter explains most of the curved top and returns an item
    plane_est = plane_mod.PlaneRansac(plane_mod.PlaneRansac.Params(distance_threshold_m=0.05), seed=0)
    plane = plane_est.estimate(capture, regions, group)
    assert isinstance(cyl, Item) and isinstance(plane, Item), plane
    cyl_err = np.linalg.norm(cyl.center - gt_pose[:3, 3])
    plane_err = np.linalg.norm(plane.center - gt_pose[:3, 3])
    assert cyl_err < 0.006 and plane_err > 4 * cyl_err
    # the top line is nearer the camera than any plane through the curved points' bulk
    assert abs(cyl.center[2] - gt_pose[2, 3]) < 0.004 < abs(plane.center[2] - gt_pose[2, 3])
    assert abs(cyl.size[2] - gt_size[2]) < 0.006  # plane_ransac gives no height at all
    assert len(plane.size) == 2 or abs(plane.size[2] - gt_size[2]) > abs(cyl.size[2] - gt_size[2])
