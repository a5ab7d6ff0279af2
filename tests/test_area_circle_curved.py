"""``area_circle``'s ``curved_min_deg`` option: a lying cylinder's region is ``curved``, a flat box
top (even printed, even with rounded edges) stays ``box``; off by default (no ``curved`` label
emitted at all); the normal-spread measure on known normals."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb
from test_cylinder_ransac import LyingCylinder, render_with_cylinder

from framework.types import Regions
from plugins.area_circle import NORMAL_REACH_PX, AreaCircle, interior_pixels, normal_spread_deg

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
    on = AreaCircle(AreaCircle.Params(curved_min_deg=50.0))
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


def test_spread_of_the_rendered_regions():
    capture, regions = _scene(DRUM)
    nrm = capture.normals.reshape(-1, 3)
    drum = normal_spread_deg(nrm[interior_pixels(regions, 2, NORMAL_REACH_PX)])
    box = normal_spread_deg(nrm[interior_pixels(regions, 1, NORMAL_REACH_PX)])
    # seen from above, pixels are ~uniform across the drum: 10th..90th percentile of
    # asin(x / r) over x uniform in [-r, r] is 2 asin(0.8) = 106 deg (less: the grazing sides are
    # trimmed with the border band)
    assert 80.0 < drum < 106.0
    assert box < 6.0
    # the border band is left out: its normals mix in the floor 0.35 m below the box top
    assert normal_spread_deg(nrm[regions.pixels(1)]) > 20.0
    inner = interior_pixels(regions, 1, NORMAL_REACH_PX)
    assert np.isin(inner, regions.pixels(1)).all() and 0.6 < inner.size / regions.pixels(1).size < 0.9


def test_spread_on_known_normals():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, 20000)  # upper half of a cylinder along y, uniform in projected x
    cyl = np.column_stack([s, np.zeros_like(s), -np.sqrt(1 - s * s)])
    assert normal_spread_deg(cyl) == pytest.approx(2 * np.degrees(np.arcsin(0.8)), abs=1.0)
    sigma = np.radians(2.0)  # a flat face with 2 deg normal noise: about 2 * 1.28 sigma
    flat = np.column_stack([rng.normal(0, sigma, 20000), rng.normal(0, sigma / 3, 20000), -np.ones(20000)])
    flat /= np.linalg.norm(flat, axis=1, keepdims=True)
    assert normal_spread_deg(flat) == pytest.approx(2 * 1.2816 * 2.0, rel=0.05)
    with_nan = np.vstack([cyl, np.full((100, 3), np.nan)])
    assert normal_spread_deg(with_nan) == pytest.approx(normal_spread_deg(cyl))
    assert normal_spread_deg(cyl[:2]) == 0.0
