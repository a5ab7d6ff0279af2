"""Synthetic ``lying_cylinders`` (kegs, drums, big rolls on their side): ground truth consistent
with the rendering (top face = the rectangle bounding the cylinder seen from above, at its top
line, +x along the axis), the layout schema, and the ``lying`` mix. Small images (scale 0.25)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_synth import _outline_from_above

from framework.types import SyntheticScene
from plugins.synth.layouts import (
    MIXES,
    ItemSpec,
    LayoutError,
    layout_from_data,
    sample_layout,
    sample_lying_cylinder,
)
from plugins.synth.meshes import PART_TOP
from plugins.synth.source import SyntheticSource
from plugins.synth.truth import projected_polygon_mask

LAYOUT = Path(__file__).resolve().parents[1] / "configs" / "layouts" / "lying_cylinders.yaml"
STYLES = ["drum", "keg", "paper_roll", "film_roll"]  # the layout's items, in order


@pytest.fixture(scope="module")
def lying() -> SyntheticScene:
    return SyntheticSource(SyntheticSource.Params(scale=0.25, layout_file=str(LAYOUT))).generate(0)


def _specs(scene: SyntheticScene) -> list[ItemSpec]:
    return list(scene.layout.items)


def test_items_are_boxes_sized_length_diameter_diameter(lying: SyntheticScene) -> None:
    assert [s.style for s in _specs(lying)] == STYLES
    for g, spec in zip(lying.ground_truth, _specs(lying), strict=True):
        assert g.category == "lying_cylinders" and g.kind == "box" and not g.occluded
        assert g.size == pytest.approx((spec.length_m, spec.diameter_m, spec.diameter_m))
        R = g.pose[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert R[2, 2] < -0.99  # +z up, towards the camera
        yaw = np.degrees(np.arctan2(-R[1, 0], R[0, 0]))  # camera y points down: pallet y = -camera y
        assert abs((yaw - spec.yaw_deg + 90.0) % 180.0 - 90.0) < 0.5  # +x along the axis


def test_projected_gt_top_face_bounds_the_rendered_mantle(lying: SyntheticScene) -> None:
    """The rendered mantle (part TOP) dropped orthographically onto the top-face plane fills the
    GT rectangle: IoU > 0.9 (the existing per-category check for tops that are not flat)."""
    cam = lying.capture.camera
    item, part = lying.debug["item"], lying.debug["part"]
    for i, g in enumerate(lying.ground_truth):
        top = (item == i + 1) & (part == PART_TOP)
        assert top.sum() > 200, STYLES[i]
        rect = projected_polygon_mask(cam, g.top_corners())
        hull = _outline_from_above(lying, i, top)
        iou = (rect & hull).sum() / (rect | hull).sum()
        assert iou > 0.9, (STYLES[i], iou)


def test_rendered_mantle_lies_on_the_gt_cylinder(lying: SyntheticScene) -> None:
    """In the GT frame the axis is the line y = 0, z = -r: clean mantle points are r from it (the
    bodies of kegs and drums 4-6 mm inside their rolling rings), none above the top line (z = 0),
    within the length, and the top line itself is reached."""
    cam = lying.capture.camera
    depth = lying.debug["depth_clean"]
    pts = cam.unproject_depth(np.where(np.isfinite(depth), depth, 0))
    item, part = lying.debug["item"], lying.debug["part"]
    for i, g in enumerate(lying.ground_truth):
        r = g.size[1] / 2
        p = pts[(item == i + 1) & (part == PART_TOP)].astype(np.float64)
        inv = np.linalg.inv(g.pose)
        local = p @ inv[:3, :3].T + inv[:3, 3]
        radial = np.hypot(local[:, 1], local[:, 2] + r)
        assert radial.max() == pytest.approx(r, abs=1e-3), STYLES[i]
        assert radial.min() > r - 0.0075, STYLES[i]
        assert local[:, 2].max() == pytest.approx(0.0, abs=1.5e-3), STYLES[i]
        assert np.abs(local[:, 0]).max() <= g.size[0] / 2 + 0.002, STYLES[i]
        assert np.abs(local[:, 1]).max() <= r + 0.001, STYLES[i]
        # points near the top line sit over the whole length
        near_top = local[local[:, 2] > -0.01, 0]
        assert near_top.min() < -0.4 * g.size[0] and near_top.max() > 0.4 * g.size[0], STYLES[i]


def test_sensor_measures_the_mantle(lying: SyntheticScene) -> None:
    valid = np.isfinite(lying.capture.points[..., 2])
    item, part = lying.debug["item"], lying.debug["part"]
    for i in range(len(lying.ground_truth)):
        assert valid[(item == i + 1) & (part == PART_TOP)].mean() > 0.4, STYLES[i]


def test_random_lying_units_follow_the_style_sizes() -> None:
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(200):
        s = sample_lying_cylinder(rng)
        r, length = s.diameter_m / 2, s.length_m
        seen.add(s.style)
        if s.style == "keg":
            assert r == pytest.approx(0.2) and 0.5 <= length <= 0.6
        elif s.style == "drum":
            assert 0.28 <= r <= 0.3 and 0.85 <= length <= 0.9
        else:
            assert 0.1 <= r <= 0.2 and 0.6 <= length <= 1.2
    assert seen == set(STYLES)


def test_lying_mix_is_mostly_lying_cylinders_and_some_cartons() -> None:
    mix = MIXES["lying"]
    assert mix.scenes == 40 and mix.sensors == {"structured_light": 1.0}
    cats = [it.category for i in range(40)
            for it in sample_layout(np.random.default_rng(np.random.SeedSequence([1, i, 0])), mix).items]
    assert set(cats) == {"lying_cylinders", "box"}
    assert 0.6 < cats.count("lying_cylinders") / len(cats) < 0.9
    scene = SyntheticSource(SyntheticSource.Params(scale=0.25, mix="lying"), seed=1).generate(0)
    assert any(g.category == "lying_cylinders" for g in scene.ground_truth)


@pytest.mark.parametrize(("item", "message"), [
    ({"category": "lying_cylinders", "position_m": [0, 0], "diameter_m": 0.4}, "needs length_m"),
    ({"category": "lying_cylinders", "position_m": [0, 0], "diameter_m": 0.4, "length_m": 0.5, "style": "vat"},
     "items.0.style"),
    ({"category": "box", "position_m": [0, 0], "size_m": [0.3, 0.2, 0.2], "length_m": 0.5},
     "length_m is for lying_cylinders only"),
    ({"category": "bottles", "position_m": [0, 0], "grid": [2, 2], "diameter_m": 0.4, "height_m": 0.3},
     "at most 0.3 m"),
])
def test_layout_schema_errors(item: dict, message: str) -> None:
    with pytest.raises(LayoutError, match=message):
        layout_from_data({"items": [item]}, "x.yaml")
