"""The ``watershed_edges`` segmenter on small top-down scenes with known faces (1.4 mm/px at
2.8 m, as the paper's sensor): counts, metric areas and IoU with the true face masks."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import scene_builder as sb
from pydantic import ValidationError

from framework.types import Capture
from plugins import watershed_edges as we

CAM = sb.camera(320, 256, 2000.0)  # 1.4 mm per pixel at 2.8 m


def segment(scene: sb.Scene, cam=CAM, **render_kw):
    cap = sb.render(scene, cam, **render_kw)
    return cap, we.WatershedEdges().segment(cap)


def best_match(regions, truth: np.ndarray) -> tuple[int, float]:
    """Region id with the highest IoU against a boolean truth mask, and that IoU."""
    ids, counts = np.unique(regions.labels[truth], return_counts=True)
    best, best_iou = 0, 0.0
    for rid, _ in zip(ids, counts, strict=True):
        if rid == 0:
            continue
        mask = regions.labels == rid
        iou = float((mask & truth).sum() / (mask | truth).sum())
        if iou > best_iou:
            best, best_iou = int(rid), iou
    return best, best_iou


def face_ids(regions, truth_labels: np.ndarray, k: int, min_iou: float) -> int:
    rid, iou = best_match(regions, truth_labels == k)
    assert iou >= min_iou, f"face {k}: best IoU {iou:.2f} < {min_iou}"
    return rid


def test_printed_box_top_stays_one_region():
    box = sb.BoxTop(0.0, 0.0, 0.26, 0.18, 0.4, stripes=True)
    scene = sb.Scene(boxes=[box])
    cap, regions = segment(scene)
    truth = sb.label_image(scene, CAM) == 1
    rid, iou = best_match(regions, truth)
    assert iou >= 0.9
    # no other region takes a noticeable part of the face
    others = regions.labels[truth & (regions.labels != rid) & (regions.labels > 0)]
    assert others.size < 0.01 * truth.sum()
    assert len(regions) == 2  # the box and the floor
    area = regions.area_m2[regions.index_of[rid]]
    assert area == pytest.approx(0.26 * 0.18, rel=0.15)


def test_boxes_with_a_3mm_gap_are_two_regions():
    a = sb.BoxTop(-0.0665, 0.0, 0.13, 0.18, 0.4)
    b = sb.BoxTop(0.0665, 0.0, 0.13, 0.18, 0.4)
    scene = sb.Scene(boxes=[a, b])
    _, regions = segment(scene)
    truth = sb.label_image(scene, CAM)
    ra, rb = face_ids(regions, truth, 1, 0.85), face_ids(regions, truth, 2, 0.85)
    assert ra != rb
    assert len(regions) == 3


def test_touching_same_colour_boxes_split_at_a_rounded_edge_seam():
    # 0 mm gap, same height and albedo: only the 4 mm deep groove of the rounded edges separates
    a = sb.BoxTop(-0.065, 0.0, 0.13, 0.18, 0.4, edge_radius_m=0.004)
    b = sb.BoxTop(0.065, 0.0, 0.13, 0.18, 0.4, edge_radius_m=0.004)
    scene = sb.Scene(boxes=[a, b])
    _, regions = segment(scene)
    truth = sb.label_image(scene, CAM)
    ra, rb = face_ids(regions, truth, 1, 0.85), face_ids(regions, truth, 2, 0.85)
    assert ra != rb
    areas = regions.area_m2[[regions.index_of[ra], regions.index_of[rb]]]
    np.testing.assert_allclose(areas, 0.13 * 0.18, rtol=0.15)


def test_cap_pattern_gives_one_region_per_cap():
    discs = sb.pack(0.0, 0.0, 2, 3, 0.065, 0.014, 0.3)
    scene = sb.Scene(discs=discs)
    _, regions = segment(scene)
    truth = sb.label_image(scene, CAM)
    ids = {face_ids(regions, truth, k, 0.6) for k in range(1, 7)}
    assert len(ids) == 6
    assert len(regions) == 7  # six caps and the floor
    cap_area = np.pi * 0.014 ** 2
    footprint = 2.5 / 2000.0  # metres per pixel on the caps
    for rid in ids:
        # pixel area (the metric Regions.area_m2 also counts the tilted normals at the cap rim)
        assert regions.pixel_count[regions.index_of[rid]] * footprint ** 2 == pytest.approx(cap_area, rel=0.25)


def test_invalid_holes_neither_create_edges_nor_spread_nan():
    scene = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.26, 0.18, 0.4)])
    cap = sb.render(scene, CAM)
    pts = cap.points.copy()
    pts[120:136, 150:170] = np.nan  # a hole inside the box top
    rng = np.random.default_rng(4)
    pts[rng.integers(80, 170, 60), rng.integers(90, 230, 60)] = np.nan  # scattered dropouts
    holed = Capture(intensity=cap.intensity, points=pts, camera=cap.camera)
    regions = we.WatershedEdges().segment(holed)
    for key in ("edge", "l", "c"):
        arr = regions.debug[key]
        assert arr.dtype == np.float32 and arr.shape == holed.shape
        assert np.isfinite(arr).all(), key
    assert (regions.labels[~holed.valid] == 0).all()
    # no edge in a band around the hole
    band = np.zeros(holed.shape, bool)
    band[116:140, 146:174] = True
    band[120:136, 150:170] = False
    far = np.zeros(holed.shape, bool)  # same-size patch of the top, away from the hole
    far[96:120, 100:128] = True
    far &= holed.valid
    c = regions.debug["c"]
    assert c[band].mean() < c[far].mean() + 0.05
    assert np.percentile(c[band], 95) < np.percentile(c[far], 95) + 0.1
    assert np.percentile(regions.debug["edge"][band], 95) < we.WatershedEdges.Params().marker_edge_max
    truth = sb.label_image(scene, CAM) == 1
    rid, iou = best_match(regions, truth & holed.valid)
    assert iou >= 0.9
    assert len(regions) == 2


def _band_curvature(cap: Capture, c: np.ndarray, box: sb.BoxTop, lo_m: float, hi_m: float) -> float:
    """Mean curvature over the box-top pixels whose metric distance to the nearest box edge is in
    [lo_m, hi_m], i.e. the same physical band whatever the resolution or distance."""
    z = cap.points[..., 2]
    x, y = cap.points[..., 0], cap.points[..., 1]
    d = np.minimum(box.size_x / 2 - np.abs(x - box.x), box.size_y / 2 - np.abs(y - box.y))
    on_top = z < z.max() - 0.05  # the box top, not the floor
    sel = on_top & (d >= lo_m) & (d <= hi_m)
    assert sel.sum() > 50
    return float(c[sel].mean())


@pytest.mark.parametrize("other", [
    {"fx": 1000.0, "height": 2.8, "size": (160, 128)},   # half the resolution
    {"fx": 2000.0, "height": 3.2, "size": (320, 256)},   # farther away
])
def test_curvature_is_metric(other):
    # a 50 mm edge radius: a gentle, known curvature far enough from the step to the floor
    box = sb.BoxTop(0.0, 0.0, 0.3, 0.24, 0.4, edge_radius_m=0.05)
    base_cap, base = segment(sb.Scene(boxes=[box]), CAM, depth_noise_m=0.0, intensity_noise=0.0)
    w, h = other["size"]
    box2 = dataclasses.replace(box, height_m=box.height_m + other["height"] - 2.8)
    cam2 = sb.camera(w, h, other["fx"])
    cap2, reg2 = segment(sb.Scene(boxes=[box2], camera_height_m=other["height"]), cam2,
                         depth_noise_m=0.0, intensity_noise=0.0)
    for lo, hi in ((0.02, 0.03), (0.03, 0.04)):
        c1 = _band_curvature(base_cap, base.debug["c"], box, lo, hi)
        c2 = _band_curvature(cap2, reg2.debug["c"], box2, lo, hi)
        assert c1 > 0.2  # the rounded edge is seen
        assert c2 == pytest.approx(c1, abs=0.12), (lo, hi)
    # flat interior: no curvature at either scale
    interior1 = _band_curvature(base_cap, base.debug["c"], box, 0.07, 0.1)
    interior2 = _band_curvature(cap2, reg2.debug["c"], box2, 0.07, 0.1)
    assert interior1 < 0.05 and interior2 < 0.05


def test_edge_value_is_eq1():
    l = np.array([[0.2, 0.8]], np.float32)
    c = np.array([[0.5, 0.25]], np.float32)
    np.testing.assert_allclose(we.edge_value(l, c, 0.5), l * c, rtol=1e-6)
    np.testing.assert_allclose(we.edge_value(l, c, 0.25), l ** 0.5 * c ** 1.5, rtol=1e-5)
    np.testing.assert_allclose(we.edge_value(l, c, 0.0), c ** 2, rtol=1e-6)


def test_luminance_step_of_the_contrast_reaches_one():
    img = np.zeros((20, 40), np.float32)
    img[:, 20:] = 0.15
    l = we.luminance_gradient(img, 1.0, 0.15)
    assert l.max() == pytest.approx(1.0, abs=0.02)
    assert we.luminance_gradient(img * 0.5, 1.0, 0.15).max() == pytest.approx(0.5, abs=0.02)


def test_params_are_validated():
    with pytest.raises(ValidationError):
        we.WatershedEdges.Params(alpha=1.5)
    with pytest.raises(ValidationError):
        we.WatershedEdges.Params(min_region_area_m2=-1)
    with pytest.raises(ValidationError):
        we.WatershedEdges.Params(typo_m=1.0)


def test_working_resolution_stride_keeps_faces_and_labels_every_pixel():
    """work_pixel_m 2.8 mm on 1.4 mm pixels segments every 2nd pixel: the same faces come out,
    labelled at full resolution, with regions' metric areas as at full resolution."""
    a = sb.BoxTop(-0.07, 0.0, 0.13, 0.18, 0.4)
    b = sb.BoxTop(0.07, 0.0, 0.13, 0.18, 0.35)
    scene = sb.Scene(boxes=[a, b], discs=sb.pack(0.0, 0.12, 1, 3, 0.065, 0.015, 0.3))
    cap = sb.render(scene, CAM)
    assert we.working_stride(0.0014, 0.0028) == 2 and we.working_stride(0.0014, 0.0) == 1
    full = we.WatershedEdges().segment(cap)
    fast = we.WatershedEdges(we.WatershedEdges.Params(work_pixel_m=0.0028)).segment(cap)
    assert fast.labels.shape == cap.shape and fast.debug["edge"].shape == cap.shape
    truth = sb.label_image(scene, CAM)
    for k in range(1, 6):
        rid_full = face_ids(full, truth, k, 0.6)
        rid_fast = face_ids(fast, truth, k, 0.6)
        # boxes keep their area; 30 mm caps lose or gain up to a ring of working pixels
        np.testing.assert_allclose(fast.area_m2[fast.index_of[rid_fast]], full.area_m2[full.index_of[rid_full]],
                                   rtol=0.05 if k <= 2 else 0.3)
    assert len(fast) == len(full)


def _small_holes_by_cv2_stats(valid: np.ndarray, d: float) -> np.ndarray:
    """The rule of ``we.small_holes`` on ``cv2.connectedComponentsWithStats`` boxes."""
    import cv2
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~valid).astype(np.uint8), connectivity=8)
    bw, bh, area = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT], stats[:, cv2.CC_STAT_AREA]
    side = np.maximum(bw, bh)
    small = ((side <= 2) | (np.minimum(bw, bh) * 2 >= side)) & (side <= d) & (area <= np.pi / 4.0 * d**2 + 1)
    small[0] = False
    return small[lab]


@pytest.mark.parametrize("seed", range(3))
def test_small_holes_match_the_rule_on_opencv_component_statistics(seed):
    rng = np.random.default_rng(seed)
    valid = rng.random((120, 160)) > 0.15  # speckle: many holes of every shape
    valid[40:44, :] = False  # a gap line across
    valid[70:80, 30:38] = False  # a compact hole
    valid[0, :5] = False  # touching the border
    for d in (1.5, 4.0, 9.0):
        assert np.array_equal(we.small_holes(valid, d), _small_holes_by_cv2_stats(valid, d))


def test_small_holes_with_more_holes_than_16_bit_labels():
    valid = np.ones((780, 780), bool)
    valid[::3, ::3] = False  # 67600 isolated dropouts
    valid[300:302, 100:140] = False  # and a gap line
    assert np.array_equal(we.small_holes(valid, 4.0), _small_holes_by_cv2_stats(valid, 4.0))


def test_a_dropout_on_a_depth_step_is_not_bridged():
    """A 2 x 2 hole inside a flat face is bridged; the same hole where a box edge (1.9 m) meets
    the floor (2.3 m) is not, once its neighbours' depth span is checked."""
    z = np.full((40, 60), 2.3, np.float32)
    z[:, :30] = 1.9  # a box top left of column 30, the floor right of it
    valid = np.ones(z.shape, bool)
    valid[10:12, 29:31] = False  # on the step
    valid[25:27, 10:12] = False  # inside the box top
    z[~valid] = np.nan
    plain = we.small_holes(valid, 4.0)
    assert plain[10:12, 29:31].all() and plain[25:27, 10:12].all()
    checked = we.small_holes(valid, 4.0, z, 0.02)
    assert not checked[10:12, 29:31].any() and checked[25:27, 10:12].all()
    z_noisy = z + np.random.default_rng(0).normal(0.0, 0.004, z.shape).astype(np.float32)
    assert np.array_equal(we.small_holes(valid, 4.0, z_noisy, 0.05), checked)  # noise < span limit


def test_hole_span_rule_separates_a_box_from_the_floor_across_dropouts():
    """Rendered box over the floor; its whole left edge is a dashed line of 2 x 2 dropouts
    (every other pair of rows). With the span rule on, box and floor stay separate regions."""
    cam = sb.camera(200, 160, 300.0)
    scene = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.4, 0.3, 0.4)], camera_height_m=1.8)
    cap = sb.render(scene, cam)
    truth = sb.label_image(scene, cam)
    cols = np.flatnonzero((truth == 1).any(axis=0))
    edge = int(cols[0])
    pts = cap.points.copy()
    for v in range(0, 160, 4):
        pts[v:v + 2, edge - 1:edge + 1] = np.nan
    cap2 = Capture(intensity=cap.intensity, points=pts, camera=cam)
    p = we.WatershedEdges.Params(hole_max_span_steps=2.0)
    regions = we.WatershedEdges(p).segment(cap2)
    box_label = np.bincount(regions.labels[truth == 1]).argmax()
    floor_px = (truth == 0) & np.isfinite(pts[..., 2])
    assert box_label > 0 and (regions.labels[floor_px] == box_label).mean() < 0.01


def test_hole_span_limit_is_a_slope_share_plus_a_noise_share():
    assert we.hole_span_limit(0.02, 0.5, 0.10) == pytest.approx(0.07)
    assert we.hole_span_limit(0.0, 2.0, 0.012) == pytest.approx(0.024)
    assert we.hole_span_limit(0.0, 0.0, 0.05) == float("inf")


def test_on_a_noisy_sensor_a_hole_on_an_edge_is_kept_and_one_inside_a_face_bridged():
    """9 mm of depth noise (neighbour step threshold ~10 cm): a 3 x 3 dropout hole on a 15 cm edge
    has neighbours 13-17 cm apart, one inside a face only the noise's ~4 cm. Two noise-scaled
    steps (~20 cm) bridge both; 2 cm plus half a step (~7 cm) keeps the edge's hole a boundary
    and still bridges the face's."""
    rng = np.random.default_rng(5)
    h, w = 60, 80
    z = np.where(np.arange(w)[None, :] < 40, 1.65, 1.80) + rng.normal(0.0, 0.009, (h, w))
    z = z.astype(np.float32)
    valid = np.ones((h, w), bool)
    valid[20:23, 39:42] = False  # on the edge
    valid[40:43, 15:18] = False  # inside the near face
    z[~valid] = np.nan
    thr = we.depth_steps_and_threshold(z, valid, 0.01, 8.0)[1]
    assert 0.08 < thr < 0.14
    old = we.small_holes(valid, 5.0, z, we.hole_span_limit(0.0, 2.0, thr))
    new = we.small_holes(valid, 5.0, z, we.hole_span_limit(0.02, 0.5, thr))
    assert old[20:23, 39:42].all() and old[40:43, 15:18].all()
    assert not new[20:23, 39:42].any() and new[40:43, 15:18].all()


def test_ramp_steps_take_an_edge_from_one_level_to_another_not_a_valley():
    """On the depth averaged along an edge, a 12 cm rise over 4 pixels is a step; a valley as
    deep and narrow (down and up again: between two rolls of a pack) is none, with the plateau
    check; without it both are."""
    h, w = 40, 120
    u = np.arange(w, dtype=np.float64)
    edge = 1.80 - 0.12 * np.clip((u - 30.0) / 4.0, 0.0, 1.0)  # floor, then a top from u = 34
    valley = 1.68 + 0.12 * np.clip(1.0 - np.abs(u - 90.0) / 3.0, 0.0, 1.0)  # dip at u = 90
    z = np.where(u < 60, edge, valley)[None, :].repeat(h, 0).astype(np.float32)
    z += np.random.default_rng(2).normal(0.0, 0.002, z.shape).astype(np.float32)
    valid = np.ones(z.shape, bool)
    with_plateau = we.ramp_steps(z, valid, 0.01, 8.0, 4, 9, 6)
    without = we.ramp_steps(z, valid, 0.01, 8.0, 4, 9, 0)
    rows = slice(5, 35)
    assert with_plateau[rows, 28:37].any(axis=1).all() and without[rows, 28:37].any(axis=1).all()
    assert without[rows, 85:96].any(axis=1).all()
    assert not with_plateau[rows, 70:110].any()
    assert not with_plateau[rows, 45:60].any() and not with_plateau[rows, :20].any()


def test_carton_packs_on_a_pallet_seen_by_consumer_rgbd_are_found_with_ramp_steps(tmp_path):
    """Four carton packs on a pallet, rendered with the consumer RGB-D model at 640x480 and 1.5 m
    (the layout of probe_vga15 scene-0009, its other items left out). Their edges over the deck
    rise 13-20 cm over 4-5 pixels under noise correlated over several pixels: no pixel pair
    shows them, the packs leak into the deck and are dropped as support. With the depth averaged
    4 cm along the edges (the default) all four are found."""
    import yaml

    from framework.engine import Engine
    from framework.evaluation import score_scene
    from plugins.synth.source import SyntheticSource

    pack = {"category": "packs", "yaw_deg": 0.0, "tilt_deg": [0.0, 0.0], "grid": [2, 3],
            "product_m": [0.095, 0.064, 0.167], "cap_diameter_m": 0.03, "core_diameter_m": 0.045,
            "gap_m": 0.0018, "appearance_seed": 911053619}
    layout = {"name": "four carton packs, consumer RGB-D at 640x480 and 1.5 m", "seed": 1183395534,
              "camera": {"sensor": "rgbd_consumer", "resolution_px": [640, 480], "distance_m": 1.5,
                         "target_m": [0.0095, 0.0018], "tilt_deg": [2.8054, -0.6456], "yaw_deg": 178.9095},
              "pallet": "eur",
              "items": [dict(pack, position_m=[x, 0.0474]) for x in (-0.4589, -0.248, -0.0241, 0.1759)]}
    path = tmp_path / "layout.yaml"
    path.write_text(yaml.safe_dump(layout))
    scene = SyntheticSource(SyntheticSource.Params(layout_file=str(path)), seed=0).generate(0)
    found = {}
    for ramp_m in (0.04, 0.0):
        engine = Engine.from_file("configs/default.yaml")
        seg = engine.graph.segmenter
        seg.params = seg.params.model_copy(update={"ramp_average_m": ramp_m})
        score = score_scene(scene.ground_truth, engine.run(scene.capture), scene.capture.camera)
        found[ramp_m] = (int((score.recognised & score.scored).sum()), int(score.scored.sum()), score.false_positives)
    assert found[0.04] == (4, 4, 0)
    assert found[0.0][0] <= 1


def _ramped_box(noise_m: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Depth (m) of a 0.4 m tall box top over a floor at 1.8 m whose edges a sensor smoothed into
    5-pixel ramps (8 cm per pixel), with white noise; and the box-top mask."""
    h, w = 120, 160
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    dist = np.minimum.reduce([u - 40.0, 119.0 - u, v - 30.0, 89.0 - v])  # inside the top: >= 0
    rise = np.clip((dist + 1.0) / 5.0, 0.0, 1.0)  # 0 on the floor, 1 on the top, 5 px between
    z = 1.8 - 0.4 * rise + np.random.default_rng(seed).normal(0.0, noise_m, (h, w))
    return z.astype(np.float32), rise >= 1.0


def _top_reaches_floor(steps: np.ndarray, top: np.ndarray) -> bool:
    import cv2

    _, lab = cv2.connectedComponents((~steps).astype(np.uint8), connectivity=4)
    inner = np.unique(lab[top & ~steps])
    return bool(np.isin(lab[0, 0], inner))


def test_long_span_steps_close_a_ramped_edge_on_a_noisy_sensor():
    """Beyond the paper: with 8 mm noise the neighbour threshold (8 sigma, ~9 cm) is above the
    ramp's 8 cm per pixel, so the box top leaks into the floor; spans of up to 4 pixels find the
    ramp (32 cm over 4 pixels) and close the outline. A quiet sensor is left as it was."""
    z, top = _ramped_box(0.008)
    valid = np.ones(z.shape, bool)
    one, thr = we.depth_steps_and_threshold(z, valid, 0.01, 8.0)
    assert thr > 0.08 and _top_reaches_floor(one, top)
    four, thr4 = we.depth_steps_and_threshold(z, valid, 0.01, 8.0, span_px=4)
    assert thr4 == thr and not _top_reaches_floor(four, top)
    assert four[top].mean() < 0.25  # the face keeps its interior (a band up to 4 px wide is marked)
    quiet, _ = _ramped_box(0.0005)
    np.testing.assert_array_equal(we.depth_steps_and_threshold(quiet, valid, 0.01, 8.0)[0],
                                  we.depth_steps_and_threshold(quiet, valid, 0.01, 8.0, span_px=4)[0])



@pytest.mark.parametrize("n", [3, 11, 19, 37])
def test_diagonal_line_sums_equal_the_direct_filter(n):
    import cv2

    rng = np.random.default_rng(n)
    for shape in ((57, 83), (4, 9)):
        mask = (rng.random(shape) < 0.5).astype(np.uint8)
        main, anti = we.diagonal_line_sums(mask, n)
        k_main, k_anti = we._diagonal_kernels(n)
        np.testing.assert_array_equal(main, cv2.filter2D(mask, cv2.CV_16S, k_main, borderType=cv2.BORDER_CONSTANT))
        np.testing.assert_array_equal(anti, cv2.filter2D(mask, cv2.CV_16S, k_anti, borderType=cv2.BORDER_CONSTANT))


@pytest.mark.parametrize("n", [5, 19])
def test_dense_dropouts_at_some_pixels_equal_the_whole_image_test_there(n):
    rng = np.random.default_rng(n)
    z = (2.5 + 0.01 * rng.random((90, 130))).astype(np.float32)
    z[:, 70:] += 0.2  # a depth step: windows across it are not smooth
    valid = rng.random(z.shape) > 0.3
    valid[40:44, :] = False  # a line of dropouts
    z[~valid] = np.nan
    where = np.zeros_like(valid)
    where[20:35, 60:100] = True  # a window reaching across the step
    where[80:, :8] = True  # ... and one at the image corner
    where &= ~valid
    full = we.dense_dropouts(z, valid, n, 0.4, 0.02)
    assert full[where].any() and not full[where].all()
    np.testing.assert_array_equal(we.dense_dropouts_at(z, valid, n, 0.4, 0.02, where), full & where)
    assert not we.dense_dropouts_at(z, valid, n, 0.4, 0.02, np.zeros_like(valid)).any()


@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.25, 0.5, 0.75, 0.8, 1.0])
def test_edge_value_exponents_match_numpy_power_within_two_ulp(alpha):
    """The products-of-square-roots fast path for half-whole exponents stays within 2 float32 ulp."""
    rng = np.random.default_rng(3)
    l, c = (rng.random((40, 50), dtype=np.float32) for _ in range(2))
    ref = (np.power(l, np.float32(2 * alpha)) * np.power(c, np.float32(2 * (1 - alpha)))).astype(np.float32)
    l0, c0 = l.copy(), c.copy()
    got = we.edge_value(l, c, alpha)
    assert got.dtype == np.float32 and got.shape == l.shape
    assert np.abs(got.view(np.int32).astype(np.int64) - ref.view(np.int32)).max() <= 2
    np.testing.assert_array_equal(l, l0)  # the inputs are not written to
    np.testing.assert_array_equal(c, c0)


def test_surface_deviation_takes_the_normal_planes_or_the_merged_normals_alike():
    """``Capture.normal_planes`` are the merged ``Capture.normals`` split, and the curvature is the
    same from either form."""
    cam = sb.camera(120, 100, 300.0)
    scene = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.3, 0.2, 0.3)], discs=[sb.Disc(0.2, 0.1, 0.04, 0.2)],
                     camera_height_m=1.8)
    cap = sb.render(scene, cam, depth_noise_m=0.002)
    planes = cap.normal_planes
    assert len(planes) == 3 and all(p.shape == cap.shape and p.dtype == np.float32 for p in planes)
    for plane, part in zip(planes, cv2.split(cap.normals), strict=True):
        np.testing.assert_array_equal(plane, part)
    from_planes = we.surface_deviation(cap.points, cap.valid, planes, 1, 7, cap.filled_planes)
    from_merged = we.surface_deviation(cap.points, cap.valid, cap.normals, 1, 7, cap.filled_planes)
    np.testing.assert_array_equal(from_planes, from_merged)
    assert from_planes.max() > 0.01  # the box and disc edges are creases


def _flood_counter(monkeypatch) -> list[int]:
    calls: list[int] = []
    flood = we._flood
    monkeypatch.setattr(we, "_flood", lambda *a: calls.append(a[0].shape[0]) or flood(*a))
    return calls


def test_the_flood_in_two_halves_equals_one_flood_of_the_whole_image(monkeypatch):
    """Cells of a grid, each with its own seed, walls of high edge value between them, a
    depth-step barrier and invalid pixels: the two overlapping halves agree, and their result is
    the labels of one flood of the whole image."""
    rng = np.random.default_rng(3)
    h, w = 700, 300
    v = (0.05 * rng.random((h, w))).astype(np.float32)
    v[::50, :] = 0.9
    v[:, ::60] = 0.9
    markers = np.zeros((h, w), np.int32)
    for k, (i, j) in enumerate((i, j) for i in range(25, h, 50) for j in range(30, w, 60)):
        markers[i - 5:i + 5, j - 5:j + 5] = k + 1
    valid = rng.random((h, w)) > 0.02
    barrier = np.zeros((h, w), bool)
    barrier[340:343, 40:200] = True
    calls = _flood_counter(monkeypatch)
    labels = we.watershed_labels(v, markers, valid, barrier)
    assert len(calls) == 2 and max(calls) < h  # two halves, no flood of the whole image
    np.testing.assert_array_equal(labels, we._flood(v, markers, valid, barrier))
    assert len(np.unique(labels[labels > 0])) == markers.max()


def test_a_flood_reaching_across_the_cut_is_redone_on_the_whole_image(monkeypatch):
    """One seed at the top of a featureless image: the lower half has no seed of its own, the
    halves disagree, and the whole image is flooded once more (one region everywhere)."""
    h, w = 600, 80
    v = np.full((h, w), 0.1, np.float32)
    markers = np.zeros((h, w), np.int32)
    markers[5:10, 5:10] = 1
    valid = np.ones((h, w), bool)
    calls = _flood_counter(monkeypatch)
    labels = we.watershed_labels(v, markers, valid, np.zeros((h, w), bool))
    assert calls[-1] == h  # the whole image, after the two halves
    np.testing.assert_array_equal(labels, we._flood(v, markers, valid, np.zeros((h, w), bool)))
    assert set(np.unique(labels[1:-1, 1:-1])) == {1}
