"""Touching equal product tops segmented as one box-sized region (paper-roll tops joined where
they touch) are split into their discs; rectangles, L-shapes and unequal discs are not."""

from __future__ import annotations

import cv2
import numpy as np
import scene_builder as sb

from framework.types import Regions
from plugins.area_circle import AreaCircle
from plugins.circle_evidence import hole_filled
from plugins.touching_discs import DiscRule, rect_fill, touching_discs

CAM = sb.camera(560, 440, 2000.0)  # 1.4 mm/px at 2.8 m
R_M, CORE_M = 0.055, 0.02


def _rolls(rows: int, cols: int) -> list[sb.Disc]:
    """A rows x cols block of touching paper-roll tops (rings) 0.3 m above the floor."""
    d = 2 * R_M
    return [sb.Disc((j - (cols - 1) / 2) * d, (i - (rows - 1) / 2) * d, R_M, 0.3, albedo=0.8,
                    inner_radius_m=CORE_M) for i in range(rows) for j in range(cols)]


def _merged(scene: sb.Scene):
    """The capture and one region holding every item's pixels (label 1), the floor label 2."""
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    return cap, truth, Regions.from_labels(np.where(truth > 0, 1, 2).astype(np.int32), cap)


def _classify(cap, regions, on: bool):
    return AreaCircle(AreaCircle.Params(touching_discs=on)).classify(cap, regions)


def test_touching_roll_tops_in_one_region_become_one_product_top_each():
    scene = sb.Scene(discs=_rolls(2, 3))
    cap, truth, regions = _merged(scene)
    assert regions.area_m2[0] > 0.016  # box-sized: the paper's rule calls it a carton
    assert _classify(cap, regions, on=False).labels.count("box") == 1
    out = _classify(cap, regions, on=True)
    tops = [(int(r), c) for r, lab, c in zip(out.regions.ids, out.labels, out.details["circle"], strict=True)
            if lab == "product_top"]
    assert len(tops) == 6 and "box" not in out.labels
    r_px = R_M * CAM.fx / (scene.camera_height_m - 0.3)
    for t in range(1, 7):
        true = truth == t
        ious = [np.logical_and(out.regions.labels == r, true).sum() / np.logical_or(out.regions.labels == r, true).sum()
                for r, _ in tops]
        best = int(np.argmax(ious))
        assert ious[best] > 0.85
        assert abs(tops[best][1][2] - r_px) < 0.05 * r_px  # the circle's radius is the roll's


def test_rectangles_and_l_shapes_are_not_discs():
    rect = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.30, 0.20, 0.3)])
    ell = sb.Scene(boxes=[sb.BoxTop(-0.05, 0.0, 0.30, 0.12, 0.3), sb.BoxTop(0.04, 0.1, 0.12, 0.12, 0.3)])
    for scene in (rect, ell):
        cap, _, regions = _merged(scene)
        assert _classify(cap, regions, on=True).labels.count("box") == 1


def test_unequal_or_apart_discs_are_not_a_cluster():
    rule = DiscRule()
    for (r1, r2, gap) in ((40, 24, 0), (40, 40, 40)):
        mask = np.zeros((140, 260), np.uint8)
        cv2.circle(mask, (60, 70), r1, 255, -1)
        cv2.circle(mask, (60 + r1 + r2 + gap, 70), r2, 255, -1)
        cv2.line(mask, (60, 70), (60 + r1 + r2 + gap, 70), 255, 9)  # joined by a neck
        assert touching_discs(mask, hole_filled(mask), (10.0, 50.0), 2.0, rule) is None
    mask = np.zeros((140, 260), np.uint8)
    for cx in (60, 140):
        cv2.circle(mask, (cx, 70), 40, 255, -1)
    assert rect_fill(mask) < 0.85
    discs = touching_discs(mask, hole_filled(mask), (10.0, 50.0), 2.0, rule)
    assert discs is not None and len(discs) == 2
    np.testing.assert_allclose(np.sort(discs[:, 0]), [60, 140], atol=2.0)
    np.testing.assert_allclose(discs[:, 2], 40, atol=2.0)
