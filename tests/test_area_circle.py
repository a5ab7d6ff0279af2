"""The ``area_circle`` classifier: box / product_top / noise / support on a small pallet-like
scene (floor, deck boards, two boxes, a 2x3 cap pack, a paper-roll ring, film blobs), circle
refinement and merging, and its params."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import scene_builder as sb
from pydantic import ValidationError

from framework.config import load_config
from framework.types import Capture, Regions
from plugins.area_circle import AreaCircle, circle_share, fit_circle_lsq
from plugins.watershed_edges import WatershedEdges

CAM = sb.camera(560, 440, 2000.0)  # 1.4 mm/px at 2.8 m; 0.78 x 0.62 m of floor
DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"

BOARDS = [sb.BoxTop(-0.25, 0.0, 0.1, 0.6, 0.144, albedo=0.45),
          sb.BoxTop(0.05, 0.0, 0.1, 0.6, 0.144, albedo=0.45)]
BOXES = [sb.BoxTop(-0.1, -0.12, 0.4, 0.2, 0.45, stripes=True),
         sb.BoxTop(-0.1, 0.12, 0.4, 0.2, 0.40)]
FILM = [sb.BoxTop(0.2, -0.06, 0.03, 0.012, 0.3, albedo=0.9, yaw_deg=30),
        sb.BoxTop(0.32, -0.05, 0.02, 0.05, 0.28, albedo=0.9)]
CAPS = sb.pack(0.25, 0.1, 2, 3, 0.065, 0.014, 0.33)
ROLL = sb.Disc(0.25, -0.17, 0.055, 0.25, albedo=0.8, inner_radius_m=0.02)


@pytest.fixture(scope="module")
def pallet():
    scene = sb.Scene(boxes=BOARDS + BOXES + FILM, discs=CAPS + [ROLL])
    cap = sb.render(scene, CAM)
    regions = WatershedEdges().segment(cap)
    return scene, cap, regions, AreaCircle().classify(cap, regions)


def _labels_by_truth(scene, cls):
    """For each true face (label_image id), the classifier labels of the regions it mostly holds."""
    truth = sb.label_image(scene, CAM)
    reg = cls.regions
    out = {}
    for k in range(0, int(truth.max()) + 1):
        ids, counts = np.unique(reg.labels[(truth == k) & (reg.labels > 0)], return_counts=True)
        total = int((truth == k).sum())
        out[k] = {cls.labels[reg.index_of[int(r)]] for r, n in zip(ids, counts, strict=True) if n > 0.2 * total
                  or n > 0.5 * reg.pixel_count[reg.index_of[int(r)]]}
    return truth, out


def test_emitted_labels_are_exact():
    assert AreaCircle().emitted_labels() == frozenset({"box", "product_top", "noise", "support"})


def test_labels_on_a_pallet_scene(pallet):
    scene, cap, regions, cls = pallet
    truth, by_face = _labels_by_truth(scene, cls)
    assert len(cls.labels) == len(cls.regions)
    nb = len(scene.boxes)
    assert by_face[0] == {"support"}                      # the floor, in several pieces
    assert by_face[1] == {"support"} and by_face[2] == {"support"}   # deck boards
    assert by_face[3] == {"box"} and by_face[4] == {"box"}
    assert by_face[5] <= {"noise"} and by_face[6] <= {"noise"}       # film blobs without circles
    for k in range(nb + 1, nb + 7):
        assert by_face[k] == {"product_top"}, k
    assert by_face[nb + 7] == {"product_top"}            # the paper-roll ring
    counts = {lab: cls.labels.count(lab) for lab in set(cls.labels)}
    assert counts["box"] == 2
    assert counts["product_top"] == 7
    # nothing at floor or deck level is ever offered as an item
    z = cls.regions.centroid[:, 2]
    offered = np.array([lab in ("box", "product_top") for lab in cls.labels])
    assert (z[offered] < 2.8 - 0.144 - 0.05).all()
    # boxes: IoU with the true faces
    for k in (3, 4):
        rid = np.bincount(cls.regions.labels[truth == k]).argmax()
        mask = cls.regions.labels == rid
        iou = (mask & (truth == k)).sum() / (mask | (truth == k)).sum()
        assert iou > 0.9


def test_circles_match_the_true_discs(pallet):
    scene, cap, regions, cls = pallet
    circ = cls.details["circle"]
    assert circ.shape == (len(cls.regions), 3)
    assert cls.details["area_m2"].shape == (len(cls.regions),)
    is_prod = np.array([lab == "product_top" for lab in cls.labels])
    assert np.isnan(circ[~is_prod]).all() and np.isfinite(circ[is_prod]).all()
    for d in CAPS + [ROLL]:
        z = 2.8 - d.height_m
        u, v = CAM.fx * d.x / z + CAM.cx, CAM.fy * d.y / z + CAM.cy
        dist = np.hypot(circ[is_prod, 0] - u, circ[is_prod, 1] - v)
        j = int(np.argmin(dist))
        assert dist[j] < 2.0
        assert circ[is_prod][j, 2] == pytest.approx(d.radius_m * CAM.fx / z, abs=3.0)


def test_refined_product_tops_lie_within_their_circle(pallet):
    _, _, _, cls = pallet
    reg = cls.regions
    w = reg.labels.shape[1]
    for i, lab in enumerate(cls.labels):
        if lab != "product_top":
            continue
        v, u = np.divmod(reg.pixels(int(reg.ids[i])), w)
        cu, cv, r = cls.details["circle"][i]
        assert (np.hypot(u - cu, v - cv) <= r + 0.5).all()


def _disc_capture(h=120, w=120, z=2.5):
    depth = np.full((h, w), 2.8, np.float32)
    cam = sb.camera(w, h, 2000.0)
    return depth, cam


def _classify_top(region: np.ndarray, share: float):
    """(classification, index of region 1) of a (120, 120) top ``region`` 0.3 m above the floor,
    classified with ``circle_min_region_share=share``."""
    depth, cam = _disc_capture()
    depth[region] = 2.5
    cap = Capture(intensity=np.full(depth.shape, 0.5, np.float32), points=cam.unproject_depth(depth), camera=cam)
    labels = np.where(region, 1, 2).astype(np.int32)
    cls = AreaCircle(AreaCircle.Params(circle_min_region_share=share)).classify(cap, Regions.from_labels(labels, cap))
    return cls, cls.regions.index_of[1]


@pytest.mark.parametrize("share", [0.0, 0.7])
def test_a_cap_with_a_leaked_tail_is_trimmed_to_its_circle(share):
    vv, uu = np.mgrid[0:120, 0:120]
    disc = (uu - 60) ** 2 + (vv - 60) ** 2 <= 11 ** 2
    tail = (uu >= 60) & (uu < 95) & (np.abs(vv - 60) <= 3)  # film stuck to the cap
    cls, i = _classify_top(disc | tail, share)
    assert cls.labels[i] == "product_top"
    u, v, r = cls.details["circle"][i]
    assert (u, v) == pytest.approx((60, 60), abs=1.0) and r == pytest.approx(11, abs=1.5)
    kept = cls.regions.labels == 1
    assert not (kept & tail & ~disc).any()
    assert (kept & disc).sum() >= 0.95 * disc.sum()


def _oblong_carton_top(long_px: int = 56, short_px: int = 32, corner_px: int = 12) -> np.ndarray:
    """(120, 120) bool: a carton product's top (e.g. 70 x 40 mm at 2.5 m), corners rounded."""
    m = np.zeros((120, 120), np.uint8)
    x0, x1, y0, y1 = 60 - long_px // 2, 60 + long_px // 2, 60 - short_px // 2, 60 + short_px // 2
    cv2.rectangle(m, (x0 + corner_px, y0), (x1 - corner_px, y1), 1, -1)
    cv2.rectangle(m, (x0, y0 + corner_px), (x1, y1 - corner_px), 1, -1)
    for cx in (x0 + corner_px, x1 - corner_px):
        for cy in (y0 + corner_px, y1 - corner_px):
            cv2.circle(m, (cx, cy), corner_px, 1, -1)
    return m > 0


@pytest.mark.parametrize(("share", "kept_whole"), [(0.0, False), (0.7, True)])
def test_an_oblong_carton_top_is_not_cut_down_to_a_circle_at_one_end(share, kept_whole):
    """A circle fits one rounded end of a carton product's oblong top; cut down to it, the top's
    centre moves 12 px (15 mm) off the product's. With ``circle_min_region_share`` the filled
    rectangle stays whole and centred."""
    region = _oblong_carton_top()
    cls, i = _classify_top(region, share)
    assert cls.labels[i] == "product_top"
    vv, uu = np.nonzero(cls.regions.labels == 1)
    off_px = abs(float(uu.mean()) - 60.0)
    if kept_whole:
        assert np.isnan(cls.details["circle"][i]).all()
        assert vv.size == region.sum() and off_px < 0.6
    else:
        assert np.isfinite(cls.details["circle"][i]).all() and off_px > 8


def test_circle_share_counts_the_region_pixels_in_the_disc():
    labels = np.zeros((40, 40), np.int32)
    labels[10:30, 10:30] = 1  # 20 x 20 px square
    cap = Capture(intensity=np.zeros((40, 40), np.float32),
                  points=sb.camera(40, 40, 1000.0).unproject_depth(np.full((40, 40), 2.0, np.float32)),
                  camera=sb.camera(40, 40, 1000.0))
    regions = Regions.from_labels(labels, cap)
    assert circle_share(regions, 1, (19.5, 19.5, 100.0), 0.0) == 1.0
    assert circle_share(regions, 1, (19.5, 19.5, 10.0), 0.0) == pytest.approx(np.pi * 100 / 400, abs=0.03)
    assert circle_share(regions, 1, (100.0, 100.0, 5.0), 1.0) == 0.0


def test_concentric_rim_and_panel_merge_into_one_product_top():
    depth, cam = _disc_capture()
    vv, uu = np.mgrid[0:120, 0:120]
    rr = np.hypot(uu - 60, vv - 60)
    rim, panel = (rr <= 24) & (rr > 18), rr <= 16  # a can lid: rim ring, recessed panel
    depth[rim], depth[panel] = 2.5, 2.504
    cap = Capture(intensity=np.full(depth.shape, 0.5, np.float32), points=cam.unproject_depth(depth), camera=cam)
    labels = np.select([rim, panel], [1, 2], 3).astype(np.int32)
    cls = AreaCircle().classify(cap, Regions.from_labels(labels, cap))
    prods = [int(r) for r, lab in zip(cls.regions.ids, cls.labels, strict=True) if lab == "product_top"]
    assert prods == [1]
    assert (cls.regions.labels[panel] == 1).all()
    assert cls.details["circle"][cls.regions.index_of[1], 2] == pytest.approx(24, abs=1.5)


def test_lsq_circle_fit():
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    pts = np.stack([10 + 7 * np.cos(t), -3 + 7 * np.sin(t)], 1)
    np.testing.assert_allclose(fit_circle_lsq(pts), (10, -3, 7), atol=1e-9)
    assert fit_circle_lsq(pts[:2]) is None
    # far from the origin (image pixels of a large capture) the centred fit stays exact
    np.testing.assert_allclose(fit_circle_lsq(pts + [1900.0, 1400.0]), (1910, 1397, 7), atol=1e-7)
    # a quarter arc of rounded pixel positions: within half a pixel
    arc = np.rint(np.stack([40 + 12 * np.cos(t[:13]), 25 + 12 * np.sin(t[:13])], 1))
    np.testing.assert_allclose(fit_circle_lsq(arc), (40, 25, 12), atol=0.5)
    # collinear points or one repeated point: no circle (and no exception)
    assert fit_circle_lsq(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])) is None
    assert fit_circle_lsq(np.full((5, 2), 3.0)) is None


def test_params_are_validated():
    with pytest.raises(ValidationError, match="circle_min_radius_m"):
        AreaCircle.Params(circle_min_radius_m=0.08, circle_max_radius_m=0.07)
    with pytest.raises(ValidationError):
        AreaCircle.Params(box_min_area_m2=0.0)
    with pytest.raises(ValidationError):
        AreaCircle.Params(support_higher_frac=1.5)


def test_square_carton_tops_of_a_pack_are_product_tops_and_thin_strips_are_not():
    """Beyond the paper: a 2x3 pack of 50 mm carton tops (flat squares, 2 mm seams) is a set of
    product tops although no circle fits them; a 100 x 8 mm strip (film fold) stays noise."""
    cartons = [sb.BoxTop(0.1 + 0.052 * j, -0.05 + 0.052 * i, 0.05, 0.05, 0.25) for i in range(2) for j in range(3)]
    strip = [sb.BoxTop(-0.15, 0.0, 0.1, 0.008, 0.25)]
    scene = sb.Scene(boxes=cartons + strip)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    regions = Regions.from_labels(truth, cap)
    cls = AreaCircle().classify(cap, regions)
    by_id = {int(r): lab for r, lab in zip(cls.regions.ids, cls.labels, strict=True)}
    assert [by_id[k] for k in range(1, 7)] == ["product_top"] * 6
    assert by_id[7] == "noise"
    # kept whole (no circle to cut them to): each keeps its full metric area
    areas = cls.regions.area_m2[[cls.regions.index_of[k] for k in range(1, 7)]]
    np.testing.assert_allclose(areas, 0.05 * 0.05, rtol=0.12)


def test_noisy_floor_is_still_support():
    """With consumer RGB-D noise (20 mm) the floor's border looks 'lower' by noise alone; heights
    compared in units of the floor's own noise still find it as the ground."""
    cam = sb.camera(320, 240, 300.0)
    scene = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.5, 0.4, 0.45)], camera_height_m=1.8)
    cap = sb.render(scene, cam, depth_noise_m=0.02)
    truth = sb.label_image(scene, cam)
    left = np.arange(cam.width)[None, :] < cam.width // 2
    labels = np.where(truth == 0, np.where(left, 2, 3), truth)  # the floor in two halves
    regions = Regions.from_labels(labels, cap)
    by_id = dict(zip(map(int, regions.ids), AreaCircle().classify(cap, regions).labels, strict=True))
    assert by_id == {1: "box", 2: "support", 3: "support"}
    from plugins.area_circle import border_height_fractions

    p = AreaCircle.Params()
    _, low_fixed = border_height_fractions(cap, regions, p.support_ring_m, p.support_step_m, 12, 0.0)
    _, low_noise = border_height_fractions(cap, regions, p.support_ring_m, p.support_step_m, 12, 3.0)
    # the floor's ring (next to the box) drops below a fixed 20 mm by noise alone, not below 3 sigma
    assert low_fixed[1] > 0.03 and low_noise[1] < 0.005


def _two_cartons(seam: bool, stripes: bool = False):
    """Two identical 0.26 x 0.18 m cartons pressed together (no gap, same height) as one region;
    optionally a dark 2 px seam line across the joint in the intensity image."""
    a = sb.BoxTop(-0.09, 0.0, 0.18, 0.26, 0.4, stripes=stripes)
    b = sb.BoxTop(0.09, 0.0, 0.18, 0.26, 0.4, stripes=stripes)
    scene = sb.Scene(boxes=[a, b])
    cap = sb.render(scene, CAM, intensity_noise=0.01)
    truth = sb.label_image(scene, CAM)
    inten = cap.intensity.copy()
    if seam:
        u_seam = int(round(CAM.cx))  # x = 0 at the image centre column
        inten[:, u_seam - 1:u_seam + 1] *= 0.4
    cap = Capture(intensity=inten, points=cap.points, camera=cap.camera)
    labels = np.where(truth > 0, 1, 2).astype(np.int32)  # both cartons one region, floor 2
    return cap, truth, Regions.from_labels(labels, cap)


def test_cartons_pressed_together_split_at_their_luminance_seam():
    cap, truth, regions = _two_cartons(seam=True)
    cls = AreaCircle(AreaCircle.Params(seam_min_span=0.8)).classify(cap, regions)
    boxes = [int(r) for r, lab in zip(cls.regions.ids, cls.labels, strict=True) if lab == "box"]
    assert len(boxes) == 2
    for k in (1, 2):  # each part is one carton
        part = cls.regions.labels == boxes[k - 1]
        iou = [(part & (truth == j)).sum() / (part | (truth == j)).sum() for j in (1, 2)]
        assert max(iou) > 0.9
    # off by default, and no seam line: one box
    assert list(AreaCircle().classify(cap, regions).labels).count("box") == 1
    cap2, _, regions2 = _two_cartons(seam=False)
    assert list(AreaCircle(AreaCircle.Params(seam_min_span=0.8)).classify(cap2, regions2).labels).count("box") == 1


def test_printed_stripes_do_not_split_a_carton():
    box = sb.BoxTop(0.0, 0.0, 0.36, 0.26, 0.4, stripes=True)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM)
    labels = np.where(sb.label_image(scene, CAM) > 0, 1, 2).astype(np.int32)
    cls = AreaCircle(AreaCircle.Params(seam_min_span=0.8)).classify(cap, Regions.from_labels(labels, cap))
    assert list(cls.labels).count("box") == 1


def _inner_seams(truth: np.ndarray) -> np.ndarray:
    """Pixels on the borders between touching truth labels, away from the outer outline."""
    return (cv2.morphologyEx(truth.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((2, 2), np.uint8)) > 0) & \
        (cv2.erode((truth > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)


def _product_top_ids(cls) -> list[int]:
    """Ids of the regions a classification labels product tops."""
    return [int(r) for r, lab in zip(cls.regions.ids, cls.labels, strict=True) if lab == "product_top"]


def _best_iou(labels: np.ndarray, region_ids: list[int], truth: np.ndarray) -> float:
    """Highest IoU of any of ``region_ids`` with the truth mask."""
    return max(float(((labels == r) & truth).sum() / ((labels == r) | truth).sum()) for r in region_ids)

def test_pressed_carton_products_in_one_region_are_split_into_product_tops():
    """Beyond the paper: six 55 x 45 mm carton tops pressed together in a pack, segmented as one
    region, become six rectangular product tops at their dark seams (product_seam_split)."""
    tops = [sb.BoxTop((j - 1) * 0.055, (i - 0.5) * 0.045, 0.055, 0.045, 0.3) for i in range(2) for j in range(3)]
    scene = sb.Scene(boxes=tops)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    inten = cap.intensity.copy()
    seams = _inner_seams(truth)
    inten[seams] *= 0.4  # the thin gaps between the products are dark
    cap = Capture(intensity=inten, points=cap.points, camera=cap.camera)
    regions = Regions.from_labels(np.where(truth > 0, 1, 2).astype(np.int32), cap)
    off = AreaCircle(AreaCircle.Params(seam_min_span=0.8)).classify(cap, regions)
    assert list(off.labels).count("product_top") == 0
    on = AreaCircle(AreaCircle.Params(seam_min_span=0.8, product_seam_split=True)).classify(cap, regions)
    tops_found = _product_top_ids(on)
    assert len(tops_found) == 6
    for t in range(1, 7):
        assert _best_iou(on.regions.labels, tops_found, truth == t) > 0.8


def test_two_carton_products_passing_as_one_rectangle_are_split():
    """Beyond the paper: two 60 x 60 mm carton tops merged across their seam make one 120 x 60 mm
    region, which already passes as one rectangular product top (aspect 2); with
    product_seam_split_rect it is tried at seams too and becomes the two products."""
    tops = [sb.BoxTop(j * 0.06 - 0.03, 0.0, 0.06, 0.06, 0.3) for j in range(2)]
    scene = sb.Scene(boxes=tops)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    points = cap.points.copy()
    points[_inner_seams(truth)] = np.nan  # the sensor loses the thin gap between the products
    cap = Capture(intensity=cap.intensity, points=points, camera=cap.camera)
    regions = Regions.from_labels(np.where(truth > 0, 1, 2).astype(np.int32), cap)
    params = dict(seam_min_span=0.8, product_seam_split=True)
    off = AreaCircle(AreaCircle.Params(**params)).classify(cap, regions)
    assert list(off.labels).count("product_top") == 1  # one rectangle: left alone
    on = AreaCircle(AreaCircle.Params(**params, product_seam_split_rect=True)).classify(cap, regions)
    tops_found = _product_top_ids(on)
    assert len(tops_found) == 2
    for t in (1, 2):
        assert _best_iou(on.regions.labels, tops_found, truth == t) > 0.85
    # a single carton top of the same size has no seam and stays one product top
    one = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.12, 0.06, 0.3)])
    cap1 = sb.render(one, CAM)
    regions1 = Regions.from_labels(np.where(sb.label_image(one, CAM) > 0, 1, 2).astype(np.int32), cap1)
    single = AreaCircle(AreaCircle.Params(**params, product_seam_split_rect=True)).classify(cap1, regions1)
    assert list(single.labels).count("product_top") == 1

def _products_with_mates(gap_m: float):
    """Twelve 60 x 60 mm carton products in two rows: the first three columns segmented as one
    0.18 x 0.12 m region (box-sized), the other three columns, ``gap_m`` further along x, one
    region each; dark seams between touching products. Returns the capture, the truth labels and
    the regions."""
    tops = [sb.BoxTop((j - 2.5) * 0.06 + (gap_m if j >= 3 else 0.0), (i - 0.5) * 0.06, 0.06, 0.06, 0.3)
            for j in range(6) for i in range(2)]
    scene = sb.Scene(boxes=tops)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    inten = cap.intensity.copy()
    inten[_inner_seams(truth)] *= 0.4  # the thin gaps between the products are dark
    cap = Capture(intensity=inten, points=cap.points, camera=cap.camera)
    merged = (truth >= 1) & (truth <= 6)
    regions = Regions.from_labels(np.where(truth == 0, 2, np.where(merged, 1, truth + 10)).astype(np.int32), cap)
    return cap, truth, regions


def test_carton_products_segmented_as_one_box_beside_their_pack_mates_become_product_tops():
    """Beyond the paper: six 60 x 60 mm carton products of a pack segmented together make one
    box-sized region; with box_product_split it is split at its seams into six product tops,
    because the pack's other products continue their lattice beside it. Mates 2 cm away (another
    pack) or none at all (a box with a printed grid) leave it one box."""
    params = dict(seam_min_span=0.8, seam_min_side_m=0.15, product_seam_split=True)
    cap, truth, regions = _products_with_mates(0.0)
    off = AreaCircle(AreaCircle.Params(**params)).classify(cap, regions)
    assert off.labels[list(off.regions.ids).index(1)] == "box"
    on = AreaCircle(AreaCircle.Params(**params, box_product_split=True)).classify(cap, regions)
    tops_found = _product_top_ids(on)
    assert len(tops_found) == 12 and "box" not in on.labels
    for t in range(1, 7):
        assert _best_iou(on.regions.labels, tops_found, truth == t) > 0.8
    cap_gap, _, regions_gap = _products_with_mates(0.02)
    apart = AreaCircle(AreaCircle.Params(**params, box_product_split=True)).classify(cap_gap, regions_gap)
    assert apart.labels[list(apart.regions.ids).index(1)] == "box"
    alone = Regions.from_labels(np.where((truth >= 1) & (truth <= 6), 1, 2).astype(np.int32), cap)
    lone = AreaCircle(AreaCircle.Params(**params, box_product_split=True)).classify(cap, alone)
    assert lone.labels[list(lone.regions.ids).index(1)] == "box" and "product_top" not in lone.labels


def _product_layer(columns: int, rows: int, side_m: float, seams: str):
    """``columns`` x ``rows`` square tops of ``side_m`` pressed together and segmented as one
    region, with dark seams (``"all"``: between every two, ``"cartons"``: only every third
    column, i.e. between 3-column cartons). Returns the capture, truth labels and regions."""
    tops = [sb.BoxTop((j - (columns - 1) / 2) * side_m, (i - (rows - 1) / 2) * side_m, side_m, side_m, 0.3)
            for j in range(columns) for i in range(rows)]
    scene = sb.Scene(boxes=tops)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    inten = cap.intensity.copy()
    seam = _inner_seams(truth)
    if seams == "cartons":  # truth ids run column by column: a carton is 3 columns of `rows` tops
        carton = np.where(truth > 0, (truth - 1) // (3 * rows), -1)
        seam &= cv2.morphologyEx(carton.astype(np.uint8) + 1, cv2.MORPH_GRADIENT, np.ones((2, 2), np.uint8)) > 0
    inten[seam] *= 0.4
    cap = Capture(intensity=inten, points=cap.points, camera=cap.camera)
    regions = Regions.from_labels(np.where(truth > 0, 1, 2).astype(np.int32), cap)
    return cap, truth, regions


def test_a_layer_of_carton_products_cut_into_cartons_becomes_product_tops():
    """Beyond the paper: a 6 x 3 layer of 60 mm carton products segmented as one region is cut by
    the carton rule into two 0.18 x 0.18 m "cartons"; with box_product_lattice the seams inside
    them show they are products, and the region becomes the 18 product tops. Two cartons with no
    seams inside stay two boxes."""
    params = dict(seam_min_span=0.8, seam_min_side_m=0.15, product_seam_split=True)
    cap, truth, regions = _product_layer(6, 3, 0.06, "all")
    off = AreaCircle(AreaCircle.Params(**params)).classify(cap, regions)
    assert list(off.labels).count("box") == 2 and "product_top" not in off.labels
    on = AreaCircle(AreaCircle.Params(**params, box_product_lattice=True)).classify(cap, regions)
    tops_found = _product_top_ids(on)
    assert len(tops_found) == 18 and "box" not in on.labels
    for t in range(1, 19):
        assert _best_iou(on.regions.labels, tops_found, truth == t) > 0.8
    cap2, _, regions2 = _product_layer(6, 3, 0.06, "cartons")
    plain = AreaCircle(AreaCircle.Params(**params, box_product_lattice=True)).classify(cap2, regions2)
    assert list(plain.labels).count("box") == 2 and "product_top" not in plain.labels


def test_carton_products_beside_a_layer_split_into_products_become_product_tops_too():
    """Beyond the paper: the last two columns of an 8 x 3 layer of 60 mm carton products are
    segmented apart from the other six, as one box-sized region. box_product_split looks for
    product tops beside it among those the other splits made as well: the six-column region,
    split by box_product_lattice, continues its lattice, so it becomes six product tops."""
    params = dict(seam_min_span=0.8, seam_min_side_m=0.15, product_seam_split=True, box_product_lattice=True)
    cap, truth, _ = _product_layer(8, 3, 0.06, "all")
    two_columns = truth > 18  # truth ids run column by column
    regions = Regions.from_labels(np.where(truth == 0, 2, np.where(two_columns, 3, 1)).astype(np.int32), cap)
    off = AreaCircle(AreaCircle.Params(**params)).classify(cap, regions)
    assert off.labels[list(off.regions.ids).index(3)] == "box"
    on = AreaCircle(AreaCircle.Params(**params, box_product_split=True)).classify(cap, regions)
    tops_found = _product_top_ids(on)
    assert len(tops_found) == 24 and "box" not in on.labels
    for t in range(19, 25):
        assert _best_iou(on.regions.labels, tops_found, truth == t) > 0.8


def _border_fractions_per_region(cap, regions, ring_m, step_m, min_ring_px, noise_k):
    """Reference: each region's ring by its own elliptic dilation, its noise from np.median."""
    import cv2

    n = len(regions)
    out, low = np.full(n, np.nan), np.full(n, np.nan)
    f = float(np.sqrt(cap.camera.fx * cap.camera.fy))
    for i, rid in enumerate(regions.ids.tolist()):
        cen, nrm = regions.centroid[i], regions.normal[i]
        r = max(1, int(round(ring_m * f / cen[2])))
        mask = (regions.labels == rid).astype(np.uint8)
        ring = (cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0) \
            & (mask == 0) & cap.valid
        if ring.sum() < min_ring_px:
            continue
        height = (cap.points[ring].astype(np.float64) - cen) @ nrm
        own = regions.pixels(rid)
        dist = (cap.points.reshape(-1, 3)[own[::max(1, own.size // 400)]].astype(np.float64) - cen) @ nrm
        step = max(step_m, noise_k * 1.4826 * float(np.median(np.abs(dist - np.median(dist)))))
        out[i], low[i] = np.mean(height > step), np.mean(height < -step)
    return out, low


@pytest.mark.parametrize("noise_k", [0.0, 3.0])
def test_border_height_fractions_match_per_region_dilation(pallet, noise_k):
    """The tiled all-at-once rings and segment medians give each region's own ring fractions,
    also for regions cut by the image border and regions with holes (the paper-roll ring)."""
    from plugins.area_circle import border_height_fractions

    _, cap, regions, _ = pallet
    p = AreaCircle.Params()
    for ring_m in (p.support_ring_m, 0.004, 0.05):
        got = border_height_fractions(cap, regions, ring_m, p.support_step_m, 12, noise_k)
        want = _border_fractions_per_region(cap, regions, ring_m, p.support_step_m, 12, noise_k)
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
        assert np.isfinite(got[0]).sum() > len(regions) // 2


@pytest.mark.parametrize("r", [1, 2, 5, 8, 9, 10, 11, 17, 30])
def test_ellipse_is_a_union_of_rectangles(r):
    import cv2

    from plugins.area_circle import _ellipse_rectangles

    rects = _ellipse_rectangles(r)
    assert rects
    rebuilt = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    for wd, hd in rects:
        rebuilt[r - hd:r + hd + 1, r - wd:r + wd + 1] = 1
    np.testing.assert_array_equal(rebuilt, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))


def test_a_lid_seen_in_part_is_found_across_its_dropouts_with_its_true_centre():
    """Beyond the paper (circle_dropouts): a can lid whose specular half has no depth is a
    crescent region; with the dropouts as unknown its circle and centre are the lid's."""
    lid = sb.Disc(0.0, 0.0, 0.033, 0.3)
    scene = sb.Scene(discs=[lid])
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    points = cap.points.copy()
    v, u = np.mgrid[0:CAM.height, 0:CAM.width]
    glare = (truth == 1) & ((u - CAM.cx) ** 2 + (v - CAM.cy + 12) ** 2 < 20 ** 2)  # a highlight off-centre
    points[glare] = np.nan
    cap = Capture(intensity=cap.intensity, points=points, camera=CAM)
    labels = np.where(truth == 1, 1, 2).astype(np.int32)
    labels[glare] = 0
    regions = Regions.from_labels(labels, cap)
    plain = AreaCircle().classify(cap, regions)
    assert plain.labels[list(plain.regions.ids).index(1)] != "product_top"
    cls = AreaCircle(AreaCircle.Params(circle_dropouts=True)).classify(cap, regions)
    i = list(cls.regions.ids).index(1)
    assert cls.labels[i] == "product_top"
    u0, v0, r = cls.details["circle"][i]
    r_true = 0.033 * CAM.fx / (2.8 - 0.3)
    assert abs(u0 - CAM.cx) < 1.5 and abs(v0 - CAM.cy) < 1.5 and abs(r - r_true) < 2.0
    centre = cls.regions.centroid[i]  # the surface-graph node: the lid's axis, not the crescent's mean
    assert np.hypot(centre[0], centre[1]) < 0.002 and abs(centre[2] - 2.5) < 0.003


def test_intensity_tops_when_refinement_emptied_the_highest_region_id():
    """Regression (tight scene 27): a region that refinement or a split emptied (its id no longer
    in the label image) must not break the intensity-circle search over the ids."""
    cap = sb.render(sb.Scene(discs=[sb.Disc(0.0, 0.0, 0.02, 0.3, albedo=0.05)]), CAM)
    truth = sb.label_image(sb.Scene(discs=[sb.Disc(0.0, 0.0, 0.02, 0.3)]), CAM)
    labels = np.where(truth == 0, 1, 2).astype(np.int32)
    labels[:5, :5] = 3  # a small region with the highest id ...
    regions = Regions.from_labels(labels, cap)
    emptied = regions.labels.copy()
    emptied[emptied == 3] = 0  # ... that refinement emptied
    out_labels = ["support", "noise", "noise"]
    circles = np.full((3, 3), np.nan)
    seen: list = []
    classifier = AreaCircle(AreaCircle.Params(intensity_circles=True))
    split_ids, next_id = classifier._add_intensity_tops(cap, regions, emptied, out_labels, circles, [], 4,
                                                        2000.0, seen)
    assert next_id == 5 and out_labels[-1] == "product_top" and len(seen) == 1  # the dark disc
    assert 2 in split_ids and 4 in split_ids


def test_a_floor_seen_only_in_pieces_is_still_the_ground_under_a_large_carton():
    """The floor is cut into 12 x 12 small pieces (a speckled RGB-D floor), so the only large level
    region is a 0.5 x 0.4 m carton top with nothing lower along its border ring (its sides are
    steep). It must not be taken for the ground: most measured points lie 0.45 m below it. The
    lowest dense level of the points is the ground instead, and the floor pieces are support."""
    cam = sb.camera(320, 240, 300.0)
    scene = sb.Scene(boxes=[sb.BoxTop(0.0, 0.0, 0.5, 0.4, 0.45)], camera_height_m=1.8)
    cap = sb.render(scene, cam, depth_noise_m=0.005)
    truth = sb.label_image(scene, cam)
    vv, uu = np.mgrid[0:cam.height, 0:cam.width]
    pieces = 2 + (vv * 12 // cam.height) * 12 + uu * 12 // cam.width
    labels = np.where(truth == 0, pieces, truth)
    regions = Regions.from_labels(labels, cap)
    assert regions.area_m2[regions.index_of[1]] > 0.05 > regions.area_m2[regions.index_of[2]]
    from plugins.area_circle import border_height_fractions, lowest_dense_level, support_mask

    p = AreaCircle.Params(ground_max_lower_frac=1.0)  # the carton's ring passes the border test
    higher, lower = border_height_fractions(cap, regions, p.support_ring_m, p.support_step_m, 12, 3.0)
    naive = support_mask(regions, higher, lower, p)  # no point check: the carton is "the ground"
    assert naive[regions.index_of[1]]
    checked = support_mask(regions, higher, lower, p, cap.points)
    assert not checked[regions.index_of[1]]
    assert checked[[regions.index_of[r] for r in range(2, 146) if r in regions.index_of]].all()
    by_id = dict(zip(map(int, regions.ids), AreaCircle(p).classify(cap, regions).labels, strict=True))
    assert by_id[1] == "box" and {lab for r, lab in by_id.items() if r > 1} == {"support"}
    z = np.array([1.8, 1.8, 1.8, 1.35, 1.8])
    assert lowest_dense_level(-z, 0.03, 0.5) == pytest.approx(-1.8)
    assert lowest_dense_level(-z, 0.03, 0.9) is None


def test_circle_tolerance_is_never_below_a_pixel():
    """At 640 x 480 from 2 m (3.4 mm pixels) the 3 mm outline tolerance is 0.9 px, finer than
    the rim's own pixel quantisation (here a ragged segmentation: every rim pixel in or out at
    random): the tolerance is floored at one pixel, so can lids of 33 mm radius are still
    circles there."""
    cam = sb.camera(160, 120, fx=580.0)
    lids = [sb.Disc(x, y, 0.033, 0.3, albedo=0.5) for x in (-0.07, 0.0, 0.07) for y in (-0.035, 0.035)]
    scene = sb.Scene(discs=lids, camera_height_m=2.3)
    cap = sb.render(scene, cam)
    truth = sb.label_image(scene, cam)
    rng = np.random.default_rng(4)
    ragged = truth.copy()
    grown = cv2.dilate(truth.astype(np.uint16), np.ones((3, 3), np.uint8)).astype(truth.dtype)
    shrunk = cv2.erode(truth.astype(np.uint16), np.ones((3, 3), np.uint8)).astype(truth.dtype)
    flip = rng.random(truth.shape) < 0.5
    ragged[(grown != truth) & (truth == 0) & flip] = grown[(grown != truth) & (truth == 0) & flip]
    ragged[(shrunk != truth) & (truth > 0) & ~flip] = 0
    regions = Regions.from_labels(ragged, cap)
    out = AreaCircle().classify(cap, regions)
    assert list(out.labels).count("product_top") == 6
    r_px = 0.033 * 580.0 / 2.0
    found = out.details["circle"][np.array([lab == "product_top" for lab in out.labels])]
    np.testing.assert_allclose(found[:, 2], r_px, rtol=0.15)


def test_a_carton_printed_in_two_bands_is_split_only_into_cartons_that_look_alike():
    """Two identical 0.18 x 0.26 m cartons pressed together, each printed light on its left half
    and dark on its right: the seam search sees three equal cuts (two print steps and the joint)
    and splits into four quarters. With seam_max_part_difference the quarters do not look alike
    (0.8 against 0.35), the two-part split at the joint does, and each carton is one box."""
    cap, truth, regions = _two_cartons(seam=True)
    inten = cap.intensity.copy()
    x = np.arange(CAM.width)[None, :] - CAM.cx  # pixel columns from the joint
    half_px = 0.09 * CAM.fx / (2.8 - 0.4)
    left_band = ((x > -2 * half_px) & (x < -half_px)) | ((x > 0) & (x < half_px))
    inten = np.where((truth > 0) & left_band, 0.8, np.where(truth > 0, 0.35, inten)).astype(np.float32)
    inten[:, int(round(CAM.cx)) - 1:int(round(CAM.cx)) + 1] *= 0.4
    cap = Capture(intensity=inten, points=cap.points, camera=cap.camera)
    params = dict(seam_min_span=0.8, seam_min_side_m=0.08)  # quarters of 9 cm are allowed
    plain = AreaCircle(AreaCircle.Params(**params)).classify(cap, regions)
    assert list(plain.labels).count("box") == 4
    alike = AreaCircle(AreaCircle.Params(**params, seam_max_part_difference=0.3)).classify(cap, regions)
    boxes = [int(r) for r, lab in zip(alike.regions.ids, alike.labels, strict=True) if lab == "box"]
    assert len(boxes) == 2
    for b in boxes:
        part = alike.regions.labels == b
        assert max((part & (truth == j)).sum() / (part | (truth == j)).sum() for j in (1, 2)) > 0.9


def _tops(cap, regions, ids, k):
    cls = AreaCircle(AreaCircle.Params(product_slope_noise_k=k)).classify(cap, regions)
    by_id = dict(zip(map(int, cls.regions.ids), cls.labels, strict=True))
    return sum(by_id.get(i) == "product_top" for i in ids)


def test_lids_tilted_by_stereo_noise_alone_are_product_tops():
    """Under 15 mm of depth noise correlated over a few pixels, small lids look tilted by tens of
    degrees; their heights spread no more than the carton's noise, so they still count as level."""
    found_off, found_on = [], []
    for seed in range(3):
        cap, regions, lids = sb.lids_and_a_carton(0.015, 2.0, seed)
        found_off.append(_tops(cap, regions, lids, 0.0))
        found_on.append(_tops(cap, regions, lids, 2.0))
    assert sum(found_on) >= 17 and sum(found_on) > sum(found_off)


def test_sloped_fragments_seen_precisely_stay_noise():
    """Shoulder-like fragments sloping 40 deg under 0.5 mm of noise: their slope is measured."""
    cap, regions, lids = sb.lids_and_a_carton(0.0005, 0.0, 0, slope_deg=40.0)
    assert _tops(cap, regions, lids, 2.0) == 0
    cap, regions, lids = sb.lids_and_a_carton(0.0005, 0.0, 0)
    assert _tops(cap, regions, lids, 2.0) == 6  # level ones, the same sensor


def test_can_lids_on_a_deck_seen_without_the_floor_are_not_support():
    """A close view (1280x720-like optics at 0.7 m) shows a pallet deck and a 2 x 3 pack of cans
    11.5 cm tall standing on it, but no floor: the deck is the ground, and the support span (0.2 m,
    the pallet's height when the ground is the floor) holds the lids. They stand off every
    support level with their borders dropping, so they stay product tops; a deck board end at
    the deck's level, the deck itself and a round piece between two walls that overlook it
    stay support."""
    cam = sb.camera(800, 480, 1000.0)  # 0.7 mm/px at 0.7 m; 0.56 x 0.34 m of deck
    deck = sb.BoxTop(0.0, 0.0, 0.8, 0.6, 0.2, albedo=0.45)
    board_end = sb.BoxTop(-0.2, -0.1, 0.03, 0.02, 0.205, albedo=0.45)  # (5 mm off the deck, a level)
    walls = [sb.BoxTop(-0.04, -0.07, 0.04, 0.1, 0.45), sb.BoxTop(0.04, -0.07, 0.04, 0.1, 0.45)]
    lids = [sb.Disc(d.x, d.y, d.radius_m, d.height_m, albedo=0.6)
            for d in sb.pack(0.0, 0.07, 2, 3, 0.07, 0.033, 0.315)]
    between = sb.Disc(0.0, -0.07, 0.02, 0.26, albedo=0.45)  # round, overlooked by the walls beside it
    scene = sb.Scene(boxes=[deck, board_end, *walls], discs=[*lids, between], camera_height_m=0.9)
    cap = sb.render(scene, cam)
    truth = sb.label_image(scene, cam)
    regions = Regions.from_labels(truth, cap)
    lid_ids = [k for k in map(int, regions.ids) if 5 <= k <= 10]
    assert len(lid_ids) == 6

    def labels(**kw):
        return dict(zip(map(int, regions.ids), AreaCircle(AreaCircle.Params(**kw)).classify(cap, regions).labels,
                        strict=False))

    spared = labels()
    assert [spared[k] for k in lid_ids] == ["product_top"] * 6
    assert spared[1] == "support" and spared[2] == "support"  # the deck, the board end at its level
    assert spared[11] == "support"  # (the walls beside it overlook it: the deck seen between items)
    assert labels(span_top_max_higher_frac=1.0)[11] == "product_top"
    swept = labels(support_span_spares_tops=False)
    assert [swept[k] for k in lid_ids] == ["support"] * 6  # (the rule's absence: the pack is lost)


@pytest.mark.parametrize("n_strips, label", [(57, "support"), (0, "product_top")])
def test_round_pieces_at_a_level_of_many_pieces_stay_support(n_strips, label):
    """Seven round pieces standing 6 cm off the ground. Among 57 oblong ones at their height (the
    pallet's deck seen in pieces, which wood grain sometimes cuts round: 0.057 m2 at one level)
    they stay support; alone they are the lids of a few cans on a deck seen without floor, and
    are spared."""
    cam = sb.camera(800, 480, 1000.0)
    deck = sb.BoxTop(0.0, 0.0, 0.8, 0.6, 0.2, albedo=0.45)
    grid = [(x, y) for y in np.arange(-0.14, 0.141, 0.04) for x in np.arange(-0.21, 0.2101, 0.06)]
    discs = [sb.Disc(x, y, 0.015, 0.26, albedo=0.5) for x, y in grid[::10]]
    strips = [sb.BoxTop(x, y, 0.05, 0.02, 0.26, albedo=0.5) for k, (x, y) in enumerate(grid) if k % 10][:n_strips]
    assert len(discs) == 7 and len(strips) == n_strips
    scene = sb.Scene(boxes=[deck, *strips], discs=discs, camera_height_m=0.9)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    params = load_config(DEFAULT_CONFIG).config.classifier.params  # (its circle tolerances)
    by_id = dict(zip(map(int, regions.ids), AreaCircle(AreaCircle.Params(**params)).classify(cap, regions).labels,
                     strict=False))
    assert by_id[1] == "support"
    assert [by_id[k] for k in range(2 + n_strips, 9 + n_strips)] == [label] * 7
