"""The scorer on hand-made cases with numbers worked out by hand (FORMATS.md section 4).

Camera: fx = fy = 1000 px, principal point at the image centre; faces at z = 2.5 m, so 1 m in
the face plane spans 400 px. A 0.40 x 0.30 m top face projects to a 160 x 120 px rectangle.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scene_builder import pose_of_top

from framework.evaluation import EvalParams, category_order, failed_scene_score, score_scene, summarise
from framework.evaluation.matching import greedy_match
from framework.evaluation.metrics import inplane_error_deg
from framework.evaluation.rectangles import coverage_matrix, iou_matrix, project_rectangles, rect_area
from framework.evaluation.summary import scene_to_json, summary_to_json
from framework.types import Camera, GroundTruthItem, Item, Result

CAM = Camera(width=640, height=480, fx=1000.0, fy=1000.0, cx=319.5, cy=239.5)
Z = 2.5


def gt(x=0.0, y=0.0, sx=0.40, sy=0.30, yaw=0.0, occluded=False, category="box", item_id=None, z=Z):
    return GroundTruthItem(id=item_id or f"gt-{x:+.3f}-{y:+.3f}", category=category, kind="box",
                           pose=pose_of_top(x, y, z, yaw), size=(sx, sy, 0.2), occluded=occluded)


def det(x=0.0, y=0.0, sx=0.40, sy=0.30, yaw=0.0, pose=None):
    return Item(kind="box", pose=pose if pose is not None else pose_of_top(x, y, Z, yaw), size=(sx, sy), score=1.0)


def result(*items, total_ms=12.0):
    return Result(items=tuple(items), timing_ms={"total": total_ms}, scene="s")


# -- rectangles -----------------------------------------------------------------------------
def test_projected_rectangle_matches_hand_numbers():
    rects = project_rectangles(np.stack([pose_of_top(0, 0, Z, 0), pose_of_top(0.1, 0, Z, 90)]),
                               np.array([[0.4, 0.3], [0.4, 0.3]]), CAM)
    assert_allclose(rects[0], [319.5 - 80, 239.5 - 60, 319.5 + 80, 239.5 + 60], atol=1e-9)
    assert_allclose(rects[1], [359.5 - 60, 239.5 - 80, 359.5 + 60, 239.5 + 80], atol=1e-9)  # yaw 90: 120 x 160
    assert_allclose(rect_area(rects), [19200.0, 19200.0])


def test_rectangle_of_a_yawed_face_bounds_its_corners():
    rect = project_rectangles(pose_of_top(0, 0, Z, 45)[None], np.array([[0.4, 0.4]]), CAM)[0]
    half = 400 * 0.2 * np.sqrt(2)
    assert_allclose(rect, [319.5 - half, 239.5 - half, 319.5 + half, 239.5 + half], atol=1e-9)


def test_face_behind_the_camera_is_invalid_and_overlaps_nothing():
    rects = project_rectangles(np.stack([pose_of_top(0, 0, -1.0, 0), pose_of_top(0, 0, Z, 0)]),
                               np.array([[0.4, 0.3], [0.4, 0.3]]), CAM)
    assert np.isnan(rects[0]).all()
    assert rect_area(rects)[0] == 0
    assert_allclose(iou_matrix(rects, rects), [[0, 0], [0, 1]])


def test_iou_matrix_equals_a_pairwise_reference():
    rng = np.random.default_rng(7)
    a = np.sort(rng.uniform(0, 100, (6, 2, 2)), axis=1).transpose(0, 2, 1).reshape(6, 4)[:, [0, 2, 1, 3]]
    b = np.sort(rng.uniform(0, 100, (5, 2, 2)), axis=1).transpose(0, 2, 1).reshape(5, 4)[:, [0, 2, 1, 3]]

    def ref(p, q):
        w = max(0.0, min(p[2], q[2]) - max(p[0], q[0]))
        h = max(0.0, min(p[3], q[3]) - max(p[1], q[1]))
        inter = w * h
        area = (p[2] - p[0]) * (p[3] - p[1]) + (q[2] - q[0]) * (q[3] - q[1]) - inter
        return inter / area

    expected = np.array([[ref(p, q) for q in b] for p in a])
    assert_allclose(iou_matrix(a, b), expected, atol=1e-12)
    assert_allclose(coverage_matrix(a[:1], a[:1]), [[1.0]])


# -- matching ---------------------------------------------------------------------------------
def test_greedy_matching_takes_the_highest_iou_first():
    # Hungarian would pair (0, 1) and (1, 0) for a total of 1.65; greedy takes 0.9 first
    m = greedy_match(np.array([[0.9, 0.8], [0.85, 0.0]]))
    assert m.gt_to_det.tolist() == [0, -1]
    assert m.det_to_gt.tolist() == [0, -1]
    assert_allclose(m.iou, [0.9, 0.0])


def test_greedy_ties_break_by_index():
    m = greedy_match(np.array([[0.7, 0.7], [0.7, 0.7]]))
    assert m.gt_to_det.tolist() == [0, 1]


# -- per-scene score ------------------------------------------------------------------------
def test_perfect_detection():
    s = score_scene([gt()], result(det()), CAM)
    assert s.recognised.tolist() == [True] and s.scored.tolist() == [True]
    assert_allclose(s.iou, [1.0])
    for f in ("translation_mm", "normal_deg", "inplane_deg", "size_x_mm", "size_y_mm"):
        assert_allclose(getattr(s, f), [0.0], atol=1e-6)
    assert (s.false_positives, s.merges, s.splits, s.latency_ms) == (0, 0, 0, 12.0)


@pytest.mark.parametrize(("shift_m", "iou", "ok"), [
    (0.10, 120 / 200, True),     # 40 px: inter 120*120, union 2*19200 - 14400
    (0.125, 110 / 210, True),    # 50 px: IoU (160 - d) / (160 + d)
    (0.14, 104 / 216, False),    # 56 px: just under 0.5
    (0.20, 80 / 240, False),     # 80 px: one third
])
def test_shifted_detection(shift_m, iou, ok):
    s = score_scene([gt()], result(det(x=shift_m)), CAM)
    assert_allclose(s.iou, [iou], rtol=1e-9)
    assert s.recognised.tolist() == [ok]
    assert s.false_positives == (0 if ok else 1)
    if ok:
        assert_allclose(s.translation_mm, [shift_m * 1000], rtol=1e-9)
    else:
        assert np.isnan(s.translation_mm).all()


def test_two_detections_on_one_item_one_matched_one_false_positive():
    for order in ((0, 1), (1, 0)):
        dets = [det(), det(x=0.05)]  # IoU 1 and (160-20)/(160+20)
        s = score_scene([gt()], result(*[dets[i] for i in order]), CAM)
        assert s.recognised.tolist() == [True]
        assert s.matched_det.tolist() == [order.index(0)]
        assert s.false_positives == 1
        assert s.splits == 0  # each detection covers the item, not half of it


def test_occluded_items_are_not_scored_nor_their_detections_false_positives():
    items = [gt(occluded=True, item_id="hidden"), gt(x=0.6, item_id="seen")]
    s = score_scene(items, result(det(), det(x=0.02)), CAM)  # both detections on the hidden item
    assert s.scored.tolist() == [False, True]
    assert s.recognised.tolist() == [False, False]
    assert s.false_positives == 0
    assert (s.n_scored, s.n_recognised) == (1, 0)


def test_visible_strip_of_an_occluded_item_is_not_a_false_positive():
    # a 40x30 cm item whose right three quarters are covered: the detection of its visible
    # 10x30 cm strip has IoU 0.25 with the whole top face, is paired with it, and is excused
    items = [gt(occluded=True, item_id="covered"), gt(x=0.6, item_id="seen")]
    s = score_scene(items, result(det(x=-0.15, sx=0.10, sy=0.30)), CAM)
    assert_allclose(s.iou, [0.25, 0.0], rtol=1e-9)
    assert s.matched_det.tolist() == [0, -1]
    assert (s.false_positives, s.occluded_partial) == (0, 1)


def test_strip_paired_with_a_scored_item_stays_a_false_positive():
    # the same strip over a scored item is a wrong detection for the robot
    s = score_scene([gt()], result(det(x=-0.15, sx=0.10, sy=0.30)), CAM)
    assert (s.false_positives, s.occluded_partial) == (1, 0)


def test_occluded_item_pairs_one_detection_only():
    # two strips on one covered item: the one-to-one matching pairs the larger, the other is a
    # false positive (it matches nothing)
    items = [gt(occluded=True, item_id="covered")]
    s = score_scene(items, result(det(x=-0.15, sx=0.10, sy=0.30), det(x=-0.125, sx=0.15, sy=0.30)), CAM)
    assert s.matched_det.tolist() == [1]
    assert (s.false_positives, s.occluded_partial) == (1, 1)


def test_merge_one_detection_over_two_items():
    items = [gt(x=-0.21, item_id="a"), gt(x=0.21, item_id="b")]  # 2 cm gap
    s = score_scene(items, result(det(sx=0.82, sy=0.30)), CAM)
    assert_allclose(s.iou, [0.12 / 0.246, 0.0], rtol=1e-9)  # one-to-one; under 0.5: not recognised
    assert s.recognised.tolist() == [False, False]
    assert (s.merges, s.splits, s.false_positives) == (1, 0, 1)


def test_no_merge_over_an_occluded_item():
    items = [gt(x=-0.21, item_id="a"), gt(x=0.21, item_id="b", occluded=True)]
    s = score_scene(items, result(det(sx=0.82, sy=0.30)), CAM)
    assert s.merges == 0


def test_split_two_detections_in_one_item():
    s = score_scene([gt()], result(det(x=-0.1, sx=0.19, sy=0.28), det(x=0.1, sx=0.19, sy=0.28)), CAM)
    assert_allclose(s.iou, [0.19 * 0.28 / 0.12], rtol=1e-9)
    assert s.recognised.tolist() == [False]
    assert (s.merges, s.splits, s.false_positives) == (0, 1, 2)


@pytest.mark.parametrize(("yaw_deg", "expected"), [(180.0, 0.0), (178.0, 2.0), (-3.0, 3.0), (183.0, 3.0),
                                                   (5.0, 5.0)])
def test_inplane_error_is_symmetric_under_half_turn(yaw_deg, expected):
    s = score_scene([gt(yaw=30.0)], result(det(yaw=30.0 + yaw_deg)), CAM)
    assert s.recognised.all()
    assert_allclose(s.inplane_deg, [expected], atol=1e-9)
    assert_allclose(s.normal_deg, [0.0], atol=1e-6)


def test_detection_reporting_y_longer_than_x_is_compared_on_its_long_axis():
    s = score_scene([gt(yaw=10.0)], result(det(sx=0.30, sy=0.40, yaw=100.0)), CAM)
    assert_allclose(s.iou, [1.0])
    assert_allclose(s.inplane_deg, [0.0], atol=1e-9)
    assert_allclose([s.size_x_mm[0], s.size_y_mm[0]], [0.0, 0.0], atol=1e-9)


def test_square_faces_fold_in_plane_error_at_45_deg():
    p = [pose_of_top(0, 0, Z, 0)]
    sq = np.array([[0.4, 0.4]])
    rot = np.stack([pose_of_top(0, 0, Z, 80)])
    assert_allclose(inplane_error_deg(np.stack(p), sq, rot, sq, 0.05), [10.0], atol=1e-9)
    assert_allclose(inplane_error_deg(np.stack(p), np.array([[0.4, 0.3]]), rot, sq, 0.05), [80.0], atol=1e-9)


def test_normal_tilt_and_size_errors():
    tilt = np.radians(10.0)
    rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    pose = pose_of_top(0.01, 0.0, Z, 0)
    pose[:3, :3] = pose[:3, :3] @ rx
    s = score_scene([gt()], result(det(pose=pose, sx=0.37, sy=0.32)), CAM)
    assert s.recognised.all()
    assert_allclose(s.normal_deg, [10.0], atol=1e-9)
    assert_allclose(s.inplane_deg, [0.0], atol=1e-9)  # tilt about x leaves x in the plane
    assert_allclose([s.translation_mm[0], s.size_x_mm[0], s.size_y_mm[0]], [10.0, 30.0, 20.0], atol=1e-6)


def test_empty_scene_and_no_detections():
    s = score_scene([], result(det()), CAM)
    assert (s.n_scored, s.false_positives) == (0, 1)
    s = score_scene([gt()], result(), CAM)
    assert (s.n_scored, s.n_recognised, s.false_positives) == (1, 0, 0)


def test_min_iou_param_moves_the_threshold():
    s = score_scene([gt()], result(det(x=0.10)), CAM, EvalParams(min_iou=0.7))
    assert s.recognised.tolist() == [False]


# -- aggregation ------------------------------------------------------------------------------
def test_category_order_paper_first_then_alphabetical_then_all():
    cats = ["zeta", "bottles", "cans_tight", "box", "alpha", "case", "box"]
    assert category_order(cats) == ("case", "box", "bottles", "alpha", "cans_tight", "zeta", "all")


def test_summary_counts_failed_scenes_as_unrecognised():
    items = [gt(item_id="a"), gt(x=0.6, item_id="b", category="bottles"), gt(x=-0.6, item_id="c", occluded=True)]
    good = score_scene(items, result(det(), det(x=0.6), det(y=0.5), total_ms=10.0), CAM, scene="s1")
    bad = failed_scene_score("s2", items, "boom")
    summary = summarise("cfg", [good, bad], category_order(i.category for i in items))
    assert list(summary.categories) == ["box", "bottles", "all"]
    assert summary.categories["box"].cell() == "50.0% (1 / 2)"
    assert summary.categories["all"].cell() == "50.0% (2 / 4)"
    assert summary.failed == (("s2", "boom"),)
    assert (summary.false_positives, summary.fp_per_scene, summary.latency_median_ms) == (1, 1.0, 10.0)
    assert summary.categories["all"].errors["translation_mm"].n == 2


def test_summary_and_json_report_strips_of_occluded_items():
    items = [gt(occluded=True, item_id="covered"), gt(x=0.6, item_id="seen")]
    scores = [score_scene(items, result(det(x=-0.15, sx=0.10, sy=0.30), det(x=0.6)), CAM, scene=f"s{k}")
              for k in range(3)]
    summary = summarise("cfg", scores, category_order(i.category for i in items))
    assert (summary.false_positives, summary.occluded_partial) == (0, 3)
    assert summary_to_json(summary)["occluded_partial_matches"] == 3
    assert scene_to_json(scores[0])["occluded_partial_matches"] == 1


def test_refusals_are_counted_by_kind_in_the_summary_json_and_report():
    from framework.evaluation.metrics import refusal_kind
    from framework.evaluation.report import markdown, refusal_rows
    from framework.evaluation.runner import EvalReport, RunEval, RunSpec
    from framework.types import PoseFailure

    assert refusal_kind("merged packs? a 1.206 x 0.324 m pack of 53 products is larger") == "merged packs?"
    assert refusal_kind("covered: 80% of its top face lies under surfaces 0.05 m above it") == "covered"
    assert refusal_kind("plane explains only 20% of 400 points (min_inlier_ratio 0.3)") == \
        "plane explains only #% of # points"
    assert refusal_kind("only 12 of 40 points support the best cylinder") == \
        "only # of # points support the best cylinder"
    assert refusal_kind("no plane found") == "no plane found"
    assert refusal_kind("") == "(no reason)"
    fails = (PoseFailure("merged packs? a 0.9 x 0.3 m pack of 40 products"), PoseFailure("covered: 50% of it"),
             PoseFailure("merged packs? a 1.1 x 0.3 m pack of 50 products"))
    items = [gt(item_id="a")]
    scores = [score_scene(items, Result(items=(det(),), failures=fails[:k], timing_ms={"total": 5.0}), CAM,
                          scene=f"s{k}") for k in (1, 3)]
    summary = summarise("cfg", scores, category_order(i.category for i in items))
    assert summary.refusals == {"merged packs?": 3, "covered": 1}
    assert list(summary.refusals) == ["merged packs?", "covered"]  # most frequent first
    assert summary_to_json(summary)["refusals"] == {"merged packs?": 3, "covered": 1}
    assert scene_to_json(scores[1])["refusals"] == {"merged packs?": 2, "covered": 1}
    assert summary.categories["all"].cell() == "100.0% (2 / 2)"  # a refusal is no false positive nor a miss
    report = EvalReport(dataset="d", scenes=("s1", "s3"), categories=("box", "all"), params=EvalParams(),
                        runs=(RunEval(spec=RunSpec(name="cfg", path=None), scores=tuple(scores), summary=summary),),
                        skipped=())
    assert refusal_rows(report) == [["refused as", "cfg"], ["merged packs?", "3"], ["covered", "1"]]
    assert "| merged packs? | 3 |" in markdown(report)
