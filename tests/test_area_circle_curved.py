"""``area_circle``'s ``curved_min_deg`` option: a lying cylinder's region is ``curved``, a flat box
top (even printed, even with rounded edges) and a domed top stay ``box``; off by default (no
``curved`` label emitted at all); the normal-spread measure on known normals."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb
from test_cylinder_ransac import LyingCylinder, render_with_cylinder

from framework.types import Regions
from plugins.area_circle import NORMAL_REACH_PX, AreaCircle, normal_spreads_deg, region_normals

CAM = sb.camera(320, 256, fx=500.0)  # 5.6 mm pixels at 2.8 m
BOX = sb.BoxTop(-0.3, 0.2, 0.4, 0.3, 0.35, yaw_deg=10.0, stripes=True, edge_radius_m=0.01)
DRUM = LyingCylinder(x=0.2, y=-0.1, radius_m=0.29, length_m=0.88, yaw_deg=-15.0)
KEG = LyingCylinder(x=-0.4, y=-0.25, radius_m=0.2, length_m=0.55, yaw_deg=80.0)


def _scene(cyl: LyingCylinder):
    """Capture with the floor, a flat printed box and a lying cylinder; true regions
    (1 = box top, 2 = cylinder, 3 = floor)."""
    scene = sb.Scene(boxes=[BOX])
    capture, hit = render_with_cylinder(cyl, scene=scene, cam=CAM, seed=3)
    truth = sb.label_image(scene, CAM)
    labels = np.where(hit, 2, np.where(truth == 1, 1, 3)).astype(np.int32)
    return capture, Regions.from_labels(labels, capture)


def _by_id(cls) -> dict[int, str]:
    return {int(r): lab for r, lab in zip(cls.regions.ids, cls.labels, strict=True)}


@pytest.mark.parametrize("cyl", [DRUM, KEG], ids=["drum", "keg"])
def test_lying_cylinder_is_curved_and_a_flat_box_is_not(cyl):
    capture, regions = _scene(cyl)
    on = AreaCircle(AreaCircle.Params(curved_min_deg=30.0))
    assert "curved" in on.emitted_labels()
    labels = _by_id(on.classify(capture, regions))
    assert labels[2] == "curved"
    assert labels[1] == "box"
    assert labels[3] == "support"
    off = _by_id(AreaCircle().classify(capture, regions))
    assert off[2] == "box" and off[1] == "box"  # default: the paper's rules only


def test_option_is_off_by_default_and_validated():
    assert AreaCircle.Params().curved_min_deg == 0.0
    assert "curved" not in AreaCircle().emitted_labels()
    with pytest.raises(ValueError):
        AreaCircle.Params(curved_min_deg=-1.0)
    with pytest.raises(ValueError):
        AreaCircle.Params(curved_smooth_m=0.0)


def test_spreads_of_the_rendered_regions():
    capture, regions = _scene(DRUM)
    drum = normal_spreads_deg(region_normals(capture, regions, 2, NORMAL_REACH_PX, 5))
    box = normal_spreads_deg(region_normals(capture, regions, 1, NORMAL_REACH_PX, 5))
    # seen from above, pixels are ~uniform across the drum: 10th..90th percentile of
    # asin(x / r) over x uniform in [-r, r] is 2 asin(0.8) = 106 deg (less: the grazing sides
    # next to the floor are left out); along the axis the normals do not turn
    assert 80.0 < drum[0] < 106.0 and drum[1] < 5.0
    assert box[0] < 5.0 and box[1] < 5.0
    # without leaving out the border band the box's normals mix in the floor 0.35 m below
    everywhere = capture.normals.reshape(-1, 3)[regions.pixels(1)]
    assert normal_spreads_deg(everywhere)[0] > 20.0


def test_a_speckled_region_keeps_its_inside():
    """Dropouts (a dark drum) are not another surface: the region's inside is still used."""
    capture, regions = _scene(DRUM)
    holes = np.random.default_rng(1).random(capture.shape) < 0.3
    pts = np.where(holes[..., None], np.nan, capture.points).astype(np.float32)
    speckled = type(capture)(intensity=capture.intensity, points=pts, camera=capture.camera)
    reg = Regions.from_labels(regions.labels, speckled)
    nrm = region_normals(speckled, reg, 2, NORMAL_REACH_PX, 5)
    assert len(nrm) > 0.5 * reg.pixel_count[reg.index_of[2]]
    across, along = normal_spreads_deg(nrm)
    assert across - along > 70.0
    assert _by_id(AreaCircle(AreaCircle.Params(curved_min_deg=30.0)).classify(speckled, reg))[2] == "curved"


def test_a_domed_top_turns_both_ways_and_is_not_curved():
    """A sack-like dome (normals turning ~40 deg across and ~40 deg along) is not a cylinder."""
    cam = CAM
    du, dv = np.meshgrid((np.arange(cam.width) - cam.cx) / cam.fx, (np.arange(cam.height) - cam.cy) / cam.fy)
    x, y = du * 2.6, dv * 2.6
    inside = (np.abs(x) < 0.3) & (np.abs(y) < 0.2)
    dome = 0.12 * (1 - (x / 0.3) ** 2) * (1 - (y / 0.2) ** 2)  # 12 cm high, slopes up to ~40 deg
    depth = np.where(inside, 2.6 - dome, 2.8)
    capture = type(_scene(DRUM)[0])(intensity=np.full(depth.shape, 0.5, np.float32),
                                    points=cam.unproject_depth(depth.astype(np.float32)), camera=cam)
    reg = Regions.from_labels(np.where(inside, 1, 2).astype(np.int32), capture)
    across, along = normal_spreads_deg(region_normals(capture, reg, 1, NORMAL_REACH_PX, 5))
    assert across > 35.0 and along > 25.0 and across - along < 20.0
    assert _by_id(AreaCircle(AreaCircle.Params(curved_min_deg=30.0)).classify(capture, reg))[1] == "box"


def test_spreads_on_known_normals():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, 20000)  # upper half of a cylinder along y, uniform in projected x
    cyl = np.column_stack([s, np.zeros_like(s), -np.sqrt(1 - s * s)])
    across, along = normal_spreads_deg(cyl)
    assert across == pytest.approx(2 * np.degrees(np.arcsin(0.8)), abs=1.0) and along < 1e-6
    sigma = np.radians(2.0)  # a flat face, 2 and 1 deg normal noise: about 2 * 1.28 sigma each way
    flat = np.column_stack([rng.normal(0, sigma, 20000), rng.normal(0, sigma / 2, 20000), -np.ones(20000)])
    flat /= np.linalg.norm(flat, axis=1, keepdims=True)
    across, along = normal_spreads_deg(flat)
    assert across == pytest.approx(2 * 1.2816 * 2.0, rel=0.05)
    assert along == pytest.approx(2 * 1.2816 * 1.0, rel=0.05)
    with_nan = np.vstack([cyl, np.full((100, 3), np.nan)])
    assert normal_spreads_deg(with_nan) == pytest.approx(normal_spreads_deg(cyl))
    assert normal_spreads_deg(cyl[:2]) == (0.0, 0.0)
