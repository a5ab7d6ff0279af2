"""Beyond the paper: product tops the depth sensor barely saw (black caps with ~15% of their
pixels valid) are found as circles in the intensity image; texture without circles gives none."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scene_builder as sb

import plugins.intensity_tops as it
from framework.types import Capture, Regions
from plugins.area_circle import AreaCircle
from plugins.intensity_tops import CircleSearch, IntensityCircleRule, circle_search, intensity_circles, search_circles

CAM = sb.camera(560, 440, 2000.0)  # 1.4 mm/px at 2.8 m
F = 2000.0
RULE = IntensityCircleRule(min_radius_m=0.008, max_radius_m=0.07)
SPACING, CAP_R, HEIGHT = 0.08, 0.016, 0.3


def _black_caps(seed: int = 0):
    """A 2 x 3 pack of black caps (albedo 0.05) over grey shoulders; 85% of each cap's pixels
    have no depth (the projector cannot light them)."""
    shoulders = [sb.BoxTop(0.0, 0.0, 3 * SPACING, 2 * SPACING, HEIGHT - 0.02, albedo=0.45)]
    caps = [sb.Disc(d.x, d.y, d.radius_m, d.height_m, albedo=0.05)
            for d in sb.pack(0.0, 0.0, 2, 3, SPACING, CAP_R, HEIGHT)]
    scene = sb.Scene(boxes=shoulders, discs=caps)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    points = cap.points.copy()
    lost = (truth >= 2) & (np.random.default_rng(seed).random(truth.shape) < 0.85)
    points[lost] = np.nan
    return Capture(intensity=cap.intensity, points=points, camera=CAM), truth, caps


def _pixel(x: float, y: float, height: float) -> tuple[float, float]:
    z = 2.8 - height
    return CAM.cx + x * CAM.fx / z, CAM.cy + y * CAM.fy / z


def test_black_caps_with_few_depth_pixels_are_found_at_their_centres():
    cap, truth, caps = _black_caps()
    free = truth > 0
    found = intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), F, RULE)
    assert len(found) == 6
    r_true = CAP_R * F / (2.8 - HEIGHT)
    for c in caps:
        u, v = _pixel(c.x, c.y, HEIGHT)
        best = min(found, key=lambda t: np.hypot(t[0] - u, t[1] - v))
        assert np.hypot(best[0] - u, best[1] - v) < 1.5 and abs(best[2] - r_true) < 2.0
        assert best[3].size >= 5  # the cap's own valid pixels


def test_found_caps_become_product_tops_whose_nodes_are_the_cap_centres():
    cap, truth, caps = _black_caps()
    labels = np.where(truth == 1, 1, np.where(truth == 0, 2, 0)).astype(np.int32)  # shoulders, floor
    labels[(truth >= 2) & cap.valid] = 3  # the caps' few valid pixels: one noise fragment
    regions = Regions.from_labels(labels, cap)
    plain = AreaCircle().classify(cap, regions)
    assert list(plain.labels).count("product_top") == 0
    cls = AreaCircle(AreaCircle.Params(intensity_circles=True)).classify(cap, regions)
    tops = [i for i, lab in enumerate(cls.labels) if lab == "product_top"]
    assert len(tops) == 6
    centres = cls.regions.centroid[tops]
    for c in caps:
        d = np.hypot(centres[:, 0] - c.x, centres[:, 1] - c.y)
        assert d.min() < 0.002  # metres, on the cap's axis


def test_texture_without_circles_gives_no_tops():
    box = sb.BoxTop(0.0, 0.0, 0.3, 0.2, 0.3, albedo=0.5)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM, intensity_noise=0.08, seed=3)
    truth = sb.label_image(scene, CAM)
    free = truth > 0
    assert intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), F, RULE) == []


def test_extreme_depths_give_no_circles_and_no_crash():
    """Regression (long fuzz run): sub-millimetre depths made the radius range overflow OpenCV's int."""
    cap, truth, _ = _black_caps()
    tiny = Capture(intensity=cap.intensity, points=cap.points * 1e-9, camera=CAM)
    free = truth > 0
    assert isinstance(intensity_circles(tiny, free, np.zeros_like(free), np.zeros((0, 3)), F, RULE), list)


# -- packed lids on a noisy depth sensor (consumer RGB-D) --------------------------------------
PACKED_F, PACKED_Z, LID_PX, RECESS_PX = 2000.0, 2.5, 16, 3  # 20 mm lids at 2.5 m
PACKED_CAM = sb.camera(200, 200, PACKED_F)
LID_CENTRES = [(60 + 40 * i, 60 + 40 * j) for i in range(3) for j in range(3)]


def _packed_lids() -> np.ndarray:
    """Intensity of a 3 x 3 pack of lids as bright as the film between them, each inside a
    3 px dark rim recess: the disc differs from the wide ring around it by nothing."""
    img = np.full((200, 200), 0.6, np.float32)
    vv, uu = np.mgrid[0:200, 0:200]
    for u, v in LID_CENTRES:
        d = np.hypot(uu - u, vv - v)
        img[(d > LID_PX) & (d <= LID_PX + RECESS_PX)] = 0.2
    return img


def test_lids_as_bright_as_their_neighbours_are_found_by_their_rim_band():
    depth = np.full((200, 200), PACKED_Z, np.float32)
    cap = Capture(intensity=_packed_lids(), points=PACKED_CAM.unproject_depth(depth), camera=PACKED_CAM)
    free = np.ones((200, 200), bool)
    none = np.zeros((0, 3))
    plain = IntensityCircleRule(min_radius_m=0.008, max_radius_m=0.04)
    assert intensity_circles(cap, free, np.zeros_like(free), none, PACKED_F, plain) == []
    banded = IntensityCircleRule(min_radius_m=0.008, max_radius_m=0.04, edge_band=True)
    found = intensity_circles(cap, free, np.zeros_like(free), none, PACKED_F, banded)
    assert len(found) == 9
    for u, v in LID_CENTRES:
        best = min(found, key=lambda t: np.hypot(t[0] - u, t[1] - v))
        assert np.hypot(best[0] - u, best[1] - v) < 1.0 and LID_PX - 1 <= best[2] <= LID_PX + RECESS_PX + 1


def _lids_in_pieces() -> tuple[Capture, Regions]:
    """The packed lids 0.4 m above the layer below; of each lid only a round piece off its centre
    (7 px radius, 9 px off) is a region, the rest left to no region: depth noise broke it up."""
    depth = np.full((200, 200), PACKED_Z + 0.4, np.float32)
    labels = np.ones((200, 200), np.int32)  # 1: the layer below
    vv, uu = np.mgrid[0:200, 0:200]
    for k, (u, v) in enumerate(LID_CENTRES):
        lid = np.hypot(uu - u, vv - v) <= LID_PX + RECESS_PX
        depth[lid] = PACKED_Z
        labels[lid] = 0
        labels[lid & (np.hypot(uu - (u - 9), vv - v) <= 7)] = 2 + k
    cap = Capture(intensity=_packed_lids(), points=PACKED_CAM.unproject_depth(depth), camera=PACKED_CAM)
    return cap, Regions.from_labels(labels, cap)


def _top_pixels(cls) -> np.ndarray:
    tops = [i for i, lab in enumerate(cls.labels) if lab == "product_top"]
    c = cls.regions.centroid[tops]
    return np.c_[PACKED_F * c[:, 0] / c[:, 2] + PACKED_CAM.cx, PACKED_F * c[:, 1] / c[:, 2] + PACKED_CAM.cy]


def test_pieces_of_a_lid_are_absorbed_into_its_intensity_circle():
    cap, regions = _lids_in_pieces()
    common = {"intensity_circles": True, "intensity_edge_band": True}
    apart = AreaCircle(AreaCircle.Params(**common)).classify(cap, regions)
    assert len(_top_pixels(apart)) == 18  # each piece and its lid's circle: two tops per product
    cls = AreaCircle(AreaCircle.Params(**common, intensity_absorb_fragments=True)).classify(cap, regions)
    uv = _top_pixels(cls)
    assert len(uv) == 9
    for u, v in LID_CENTRES:
        assert np.hypot(uv[:, 0] - u, uv[:, 1] - v).min() < 1.0  # the node is the lid's centre
    assert not np.isin(cls.regions.ids, np.arange(2, 11)).any()  # the pieces are gone


@pytest.mark.parametrize(("offset_px", "n_found"), [(0, 0), (9, 9)])
def test_a_top_concentric_with_the_circle_is_not_absorbed(offset_px, n_found):
    """A cap inside its shoulder ring: the found cap's circle is concentric with the larger
    intensity circle, which is then the same product, not a lid to absorb the cap into; a piece
    off the centre is absorbed."""
    depth = np.full((200, 200), PACKED_Z, np.float32)
    cap = Capture(intensity=_packed_lids(), points=PACKED_CAM.unproject_depth(depth), camera=PACKED_CAM)
    fragments = np.zeros((200, 200), np.int64)
    vv, uu = np.mgrid[0:200, 0:200]
    known = []
    for k, (u, v) in enumerate(LID_CENTRES):
        fragments[np.hypot(uu - (u - offset_px), vv - v) <= 6] = 1 + k
        known.append((u - offset_px, v, 6.0))
    rule = IntensityCircleRule(min_radius_m=0.008, max_radius_m=0.04, edge_band=True)
    found = intensity_circles(cap, fragments == 0, fragments > 0, np.array(known), PACKED_F, rule, None, fragments)
    assert len(found) == n_found
    flat = fragments.ravel()
    for _, _, _, pix in found:
        assert np.unique(flat[pix][flat[pix] > 0]).size == 1  # its own piece, whole


def test_a_search_is_the_same_input_only_when_window_radii_and_mask_agree():
    cap, truth, _ = _black_caps()
    free = truth > 0
    search = circle_search(cap, free, F, RULE)
    assert search is not None and search.same_input(circle_search(cap, free.copy(), F, RULE))
    found = search.run()
    assert np.array_equal(found, search_circles(cap, free, F, RULE)) and len(found) >= 6
    seam = free.copy()
    seam[:, 279:282] = False  # a seam cut across the searched pixels (wider than the blank margin)
    assert not search.same_input(circle_search(cap, seam, F, RULE))
    assert not search.same_input(circle_search(cap, free, F, RULE, roi=(100, 100, 400, 300)))
    assert not search.same_input(None)


def _classify_both_ways(cap: Capture, regions: Regions, params: AreaCircle.Params, monkeypatch):
    """The classification with the intensity search started early, how many Hough searches it
    ran (1: the early one's circles were reused), and the classification with the search run
    only at the end."""
    runs: list[int] = []
    run = CircleSearch.run
    monkeypatch.setattr(CircleSearch, "run", lambda self: runs.append(1) or run(self))
    early = AreaCircle(params).classify(cap, regions)
    n_searches = len(runs)
    monkeypatch.setattr(AreaCircle, "_start_intensity_search", lambda self, *a: None)
    late = AreaCircle(params).classify(cap, regions)
    return early, n_searches, late


def _same_classification(a, b) -> None:
    assert a.labels == b.labels
    assert np.array_equal(a.regions.ids, b.regions.ids) and np.array_equal(a.regions.labels, b.regions.labels)
    assert np.allclose(a.regions.centroid, b.regions.centroid, equal_nan=True)


def test_the_early_search_is_reused_and_changes_nothing(monkeypatch):
    """The black caps over their shoulders: nothing is split or cut to a circle, so the search
    started on the helper thread before the product tops were found has the final input; its
    circles are reused."""
    cap, truth, caps = _black_caps()
    labels = np.where(truth == 1, 1, np.where(truth == 0, 2, 0)).astype(np.int32)  # shoulders, floor
    labels[(truth >= 2) & cap.valid] = 3  # the caps' few valid pixels: one noise fragment
    regions = Regions.from_labels(labels, cap)
    params = AreaCircle.Params(intensity_circles=True, intensity_absorb_fragments=True)
    early, n_searches, late = _classify_both_ways(cap, regions, params, monkeypatch)
    assert n_searches == 1
    assert early.labels.count("product_top") == 6
    _same_classification(early, late)


def test_a_box_split_into_product_tops_makes_the_search_run_again(monkeypatch):
    """Six touching paper-roll tops segmented as one box-sized region, which the touching-disc
    rule splits into product tops: the final search covers them, the early one did not, so the
    early circles are not reused and the result is the same as with the search run only at the end."""
    d = 0.11
    rolls = [sb.Disc((j - 1) * d, (i - 0.5) * d, d / 2, 0.3, albedo=0.8, inner_radius_m=0.02)
             for i in range(2) for j in range(3)]
    scene = sb.Scene(discs=rolls)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    near = cv2.dilate((truth > 0).astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
    labels = np.where(truth > 0, 1, np.where(near, 0, 2)).astype(np.int32)  # the floor near them: no region
    regions = Regions.from_labels(labels, cap)
    params = AreaCircle.Params(intensity_circles=True, intensity_absorb_fragments=True, touching_discs=True)
    early, n_searches, late = _classify_both_ways(cap, regions, params, monkeypatch)
    assert n_searches == 2
    assert early.labels.count("product_top") == 6
    _same_classification(early, late)


def test_the_search_window_stays_the_load_as_segmented(monkeypatch):
    """A lone lid at the load's left edge, segmented together with a flat tab beside it: refining
    it to its circle narrows the load's bounding box by the tab. The search keeps the window of
    the load as segmented (a window a few pixels narrower would move the Hough accumulator's grid),
    so the circles searched early are reused, with the same result as a search run at the end."""
    cap0, truth0, caps = _black_caps()
    lid = sb.Disc(-0.2, 0.0, 0.03, HEIGHT, albedo=0.8)
    tab = sb.BoxTop(-0.2 - 0.03 - 0.004, 0.0, 0.012, 0.01, HEIGHT, albedo=0.8)
    shoulders = sb.BoxTop(0.0, 0.0, 3 * SPACING, 2 * SPACING, HEIGHT - 0.02, albedo=0.45)
    scene = sb.Scene(boxes=[shoulders, tab], discs=[*caps, lid])
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)  # shoulders 1, tab 2, caps 3..8, lid 9
    points = cap.points.copy()
    points[(truth >= 3) & (truth <= 8) & ~cap0.valid] = np.nan  # the black caps' lost depth, as in _black_caps
    cap = Capture(intensity=cap.intensity, points=points, camera=CAM)
    labels = np.select([truth == 1, truth == 0, (truth == 2) | (truth == 9)], [1, 2, 4], 0).astype(np.int32)
    labels[(truth >= 3) & (truth <= 8) & cap.valid] = 3  # the caps' few valid pixels: one noise fragment
    regions = Regions.from_labels(labels, cap)
    windows: list[tuple[int, int, int, int]] = []
    import plugins.area_circle as area_circle
    search = area_circle.circle_search
    monkeypatch.setattr(area_circle, "circle_search",
                        lambda c, s, f, rule, roi=None: windows.append(roi) or search(c, s, f, rule, roi))
    params = AreaCircle.Params(intensity_circles=True, intensity_absorb_fragments=True)
    early, n_searches, late = _classify_both_ways(cap, regions, params, monkeypatch)
    lid_top = early.regions.labels == early.regions.ids[early.labels.index("product_top")]
    left_before, left_after = np.nonzero(labels == 4)[1].min(), np.nonzero(lid_top)[1].min()
    assert left_after >= left_before + 3  # the tab was cut off the lid: the load is narrower now
    assert len(set(windows)) == 1  # every search had the window of the load as segmented
    assert n_searches == 1
    assert early.labels.count("product_top") == 7  # the lid and the six black caps
    _same_classification(early, late)


@pytest.mark.parametrize("start", [(0.0, 0.0), (0.7, -0.4), (-0.9, 1.1), (1.3, 0.2)])
def test_refined_centre_is_the_rims_centre_wherever_the_hough_centre_fell(start):
    """A lid's rim at a sub-pixel centre: started up to 1.3 px off (a Hough centre on another
    phase of its 1.5 px accumulator), the refinement lands on the same grid point within a
    quarter pixel of the truth."""
    from plugins.intensity_tops import refined_centre
    h, w, cu, cv, r = 120, 140, 70.37, 58.81, 17.0
    vv, uu = np.mgrid[0:h, 0:w]
    d = np.hypot(uu - cu, vv - cv)
    image = np.where(d <= r, 0.8, 0.3).astype(np.float32)
    image = cv2.GaussianBlur(image, (0, 0), 0.8)
    image[d <= 6] = 0.5  # print on the lid
    u, v = refined_centre(image, cu + start[0], cv + start[1], r + 1.5 * start[0])
    assert abs(u - cu) <= 0.25 and abs(v - cv) <= 0.25
    assert (u, v) == refined_centre(image, cu, cv, r)


def test_refined_centres_are_closer_to_the_caps_than_the_hough_centres():
    """With ``refine_centres`` the black caps' tops are centred on their rims: closer to the
    true centres than the Hough centres (which land on the accumulator's 1.5 px grid)."""
    import dataclasses
    cap, truth, caps = _black_caps()
    free = truth > 0
    errors = {}
    for refine in (False, True):
        rule = dataclasses.replace(RULE, refine_centres=refine)
        found = intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), F, rule)
        assert len(found) == 6
        errors[refine] = [min(np.hypot(t[0] - u, t[1] - v) for t in found)
                          for u, v in (_pixel(c.x, c.y, HEIGHT) for c in caps)]
    assert max(errors[True]) < 0.5
    assert np.mean(errors[True]) < np.mean(errors[False])


LOW_RES = sb.camera(320, 256, 580.0)  # a consumer RGB-D camera's 640x480 optics, cropped: 4.3 mm/px at 2.5 m


def _small_caps(cap_albedo: float, cap_r_m: float = 0.016, spacing_m: float = 0.12):
    """A 2 x 3 pack of caps (radius 3.7 px at 2.5 m) on dark shoulders, seen by LOW_RES."""
    shoulders = [sb.BoxTop(0.0, 0.0, 3 * spacing_m, 2 * spacing_m, HEIGHT - 0.03, albedo=0.2)]
    caps = [sb.Disc(d.x, d.y, d.radius_m, d.height_m, albedo=cap_albedo)
            for d in sb.pack(0.0, 0.0, 2, 3, spacing_m, cap_r_m, HEIGHT)]
    scene = sb.Scene(boxes=shoulders, discs=caps, camera_height_m=2.8)
    return sb.render(scene, LOW_RES, intensity_noise=0.02, seed=4), sb.label_image(scene, LOW_RES), caps


@pytest.mark.parametrize("cap_albedo", [0.6, 0.02])  # brighter and darker than the shoulders
def test_caps_too_small_for_the_alt_detector_are_found(cap_albedo):
    """OpenCV's HOUGH_GRADIENT_ALT finds none of these 3.7 px caps; the small band finds every
    one, bright or dark, at its centre and radius."""
    cap, truth, caps = _small_caps(cap_albedo)
    free = truth > 0
    z = 2.8 - HEIGHT
    r_true = 0.016 * 580.0 / z
    search = circle_search(cap, free, 580.0, RULE)
    alt = cv2.HoughCircles(search.image8, cv2.HOUGH_GRADIENT_ALT, dp=1.5, minDist=2.0 * search.radius_px[0],
                           param1=it._CANNY_HIGH, param2=RULE.min_perfectness, minRadius=search.radius_px[0],
                           maxRadius=search.radius_px[1])
    assert alt is None  # (the detector's blind spot that the small band covers)
    found = intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), 580.0, RULE)
    assert len(found) == 6
    for c in caps:
        u, v = LOW_RES.cx + c.x * 580.0 / z, LOW_RES.cy + c.y * 580.0 / z
        best = min(found, key=lambda t: np.hypot(t[0] - u, t[1] - v))
        assert np.hypot(best[0] - u, best[1] - v) < 1.5 and abs(best[2] - r_true) < 1.0


def test_a_small_circle_overlapping_a_larger_one_is_dropped(monkeypatch):
    """Tops do not overlap: a small-band circle on a lid the ALT search found (its tab, print or
    recessed panel) is no second top."""
    img = np.full((80, 80), 40, np.uint8)
    cv2.circle(img, (40, 40), 14, 160, -1, lineType=cv2.LINE_AA)  # a lid ALT finds
    cv2.circle(img, (45, 40), 4, 60, -1, lineType=cv2.LINE_AA)  # a dark tab on it
    cv2.circle(img, (12, 12), 4, 160, -1, lineType=cv2.LINE_AA)  # a small cap on its own
    img = cv2.GaussianBlur(img, (5, 5), 1.0)
    found = CircleSearch(img, (0, 0), (3, 20), 0.8).run()
    assert len(found) == 2
    assert any(np.hypot(u - 40, v - 40) < 1.5 and r > 10 for u, v, r in found)
    assert any(np.hypot(u - 12, v - 12) < 1.5 and r < 7 for u, v, r in found)
    assert len(it.small_circles(img, (3, 6), it._SMALL_MIN_AGREEMENT)) == 2  # (the tab, before the overlap test)


def test_small_band_keeps_no_circle_in_texture():
    box = sb.BoxTop(0.0, 0.0, 0.4, 0.3, 0.3, albedo=0.5)
    scene = sb.Scene(boxes=[box])
    for seed in range(3):
        cap = sb.render(scene, LOW_RES, intensity_noise=0.08, seed=seed)
        free = sb.label_image(scene, LOW_RES) > 0
        assert intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), 580.0, RULE) == []


def test_rim_agreement_tells_a_disc_from_noise():
    img = np.full((60, 60), 60, np.uint8)
    cv2.circle(img, (30, 30), 5, 140, -1, lineType=cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (5, 5), 1.0)
    noise = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 255, (60, 60)).astype(np.uint8), (5, 5), 1.0)
    circles = np.array([[30.0, 30.0, 5.0], [30.0, 30.0, 12.0]])
    disc, off = it.rim_agreement(img, circles)
    assert disc > 0.95 and off < 0.8  # the rim; a circle around it crosses no edge
    assert (it.rim_agreement(noise, np.array([[u, v, 5.0] for u in (15, 30, 45) for v in (15, 30, 45)])) < 0.8).all()


def test_small_band_is_a_param_above_one_turns_it_off():
    import dataclasses

    cap, truth, _ = _small_caps(0.6)
    free = truth > 0
    off = dataclasses.replace(RULE, small_min_agreement=1.5)
    assert intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), 580.0, off) == []
    assert len(intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), 580.0, RULE)) == 6
    a, b = circle_search(cap, free, 580.0, RULE), circle_search(cap, free, 580.0, off)
    assert not a.same_input(b)  # (an early search with the other threshold is not reused)
    assert AreaCircle(AreaCircle.Params(intensity_small_min_agreement=1.5))._intensity_rule().small_min_agreement == 1.5
