"""Beyond the paper: identical cartons pressed together, merged into one box region, are split at
seams (luminance steps or depth dropouts, slightly turned, into 2x2 blocks) or at their
repeated print; a single carton is never split by its own stripes or print."""

from __future__ import annotations

import cv2
import numpy as np
import scene_builder as sb

from framework.types import Capture, Regions
from plugins.carton_seams import SeamRule, _round_in_place, _row_medians, split_at_seams

CAM = sb.camera(560, 440, 2000.0)  # 1.4 mm/px at 2.8 m
F = 2000.0
SEAMS = SeamRule(min_span=0.8, contrast=0.1, min_side_m=0.1)
REPEAT = SeamRule(min_span=0.8, contrast=0.1, min_side_m=0.1, repeat_min_ncc=0.5)


def _print(shape: tuple[int, int], seed: int, margin_px: int = 0) -> np.ndarray:
    """A carton's print: seeded blotches a few millimetres across, intensity 0.3-0.7, optionally
    fading to plain board ``margin_px`` from the edges (so touching cartons show no seam)."""
    noise = np.random.default_rng(seed).normal(0.0, 1.0, shape).astype(np.float32)
    blot = cv2.GaussianBlur(noise, (0, 0), 3.0)
    if margin_px:
        ramp = [np.clip(np.minimum(np.arange(n), np.arange(n)[::-1]) / margin_px - 0.5, 0, 1) for n in shape]
        blot *= (ramp[0][:, None] * ramp[1][None, :]).astype(np.float32)
    return (0.5 + 0.2 * blot / blot.std()).astype(np.float32)


def _block(cols: int, rows: int, size=(0.18, 0.26), yaw_deg: float = 0.0):
    """``cols x rows`` identical cartons touching (no gap, same height) rendered as one scene;
    returns the capture, the truth label image and the region ids (one region: all cartons)."""
    sx, sy = size
    boxes = [sb.BoxTop((i - (cols - 1) / 2) * sx, (j - (rows - 1) / 2) * sy, sx, sy, 0.4, yaw_deg=yaw_deg)
             for i in range(cols) for j in range(rows)]
    scene = sb.Scene(boxes=boxes)
    return scene, sb.render(scene, CAM), sb.label_image(scene, CAM)


def _regions(cap: Capture, truth: np.ndarray) -> Regions:
    return Regions.from_labels(np.where(truth > 0, 1, 2).astype(np.int32), cap)


def _parts_match_truth(regions: Regions, pix: np.ndarray, part: np.ndarray, truth: np.ndarray) -> list[float]:
    """Best IoU of each true carton with one of the parts."""
    flat = truth.reshape(-1)[pix]
    out = []
    for t in np.unique(flat[flat > 0]):
        out.append(max(((flat == t) & (part == k)).sum() / ((flat == t) | (part == k)).sum()
                       for k in range(1, int(part.max()) + 1)))
    return out


def test_dashed_dropout_seams_split_a_turned_2x2_block_into_four():
    _, cap, truth = _block(2, 2, yaw_deg=1.0)
    points = cap.points.copy()
    seam = cv2.morphologyEx(truth.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((2, 2), np.uint8)) > 0
    seam &= cv2.erode((truth > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0  # inner joints only
    dashes = (np.arange(truth.shape[0])[:, None] + np.arange(truth.shape[1])[None, :]) % 9 < 6
    points[seam & dashes] = np.nan  # the sensor loses most of the thin gap
    cap = Capture(intensity=cap.intensity, points=points, camera=CAM)
    regions = _regions(cap, truth)
    pix, part = split_at_seams(cap, regions, 1, SEAMS, F)
    assert int(part.max()) == 4
    ious = _parts_match_truth(regions, pix, part, truth)
    assert len(ious) == 4 and min(ious) > 0.9


def test_repeated_print_splits_three_pressed_cartons_without_any_seam():
    scene, cap, truth = _block(3, 1)
    print_px = _print((185, 130), seed=3, margin_px=20)
    inten = np.full(truth.shape, 0.5, np.float32)
    for k in range(3):
        v, u = np.nonzero(truth == k + 1)
        inten[v, u] = print_px[np.clip(v - v.min(), 0, 184), np.clip(u - u.min(), 0, 129)]
    inten += np.random.default_rng(0).normal(0.0, 0.01, inten.shape).astype(np.float32)
    cap = Capture(intensity=inten, points=cap.points, camera=CAM)
    regions = _regions(cap, truth)
    assert split_at_seams(cap, regions, 1, SEAMS, F) is None  # no seam line at all
    pix, part = split_at_seams(cap, regions, 1, REPEAT, F)
    assert int(part.max()) == 3
    assert min(_parts_match_truth(regions, pix, part, truth)) > 0.9


def test_one_carton_is_not_split_by_its_print_or_stripes_along_it():
    _, cap, truth = _block(1, 1, size=(0.54, 0.26))
    v, u = np.nonzero(truth > 0)
    unique = np.full(truth.shape, 0.5, np.float32)
    unique[v, u] = _print(truth.shape, seed=5)[v, u]  # print that does not repeat
    stripes = np.full(truth.shape, 0.5, np.float32)
    stripes[v, u] = np.where((np.abs(v - v.mean()) // 40) % 2 == 0, 0.35, 0.65)  # bands along it
    for inten in (unique, stripes):
        cap_i = Capture(intensity=inten, points=cap.points, camera=CAM)
        assert split_at_seams(cap_i, _regions(cap_i, truth), 1, REPEAT, F) is None


def test_window_median_equals_numpy_median_exactly():
    rng = np.random.default_rng(3)
    for n in range(1, 40):
        for x in (rng.random(n), np.round(rng.random(n) * 5) / 5, np.zeros(n)):
            padded = np.concatenate([x, rng.random(7)])[None, :]  # entries past n are ignored
            assert _row_medians(padded, np.array([n]))[0] == float(np.median(x))


def test_round_in_place_equals_rint_including_ties():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.random(10000) * 3000, np.arange(0, 100, 0.5), np.nextafter(np.arange(0.5, 100), 0),
                        np.nextafter(np.arange(0.5, 100), 1), [0.0, 2.0**51]])
    assert np.array_equal(_round_in_place(x.copy()), np.rint(x).astype(np.int64))


def test_a_vanishing_minimum_side_is_capped_not_a_crash():
    """Regression (long fuzz run): seam_min_side_m = 5e-324 made the part count infinite."""
    _, cap, truth = _block(2, 1)
    rule = SeamRule(min_span=1.0, contrast=0.1, min_side_m=5e-324, repeat_min_ncc=0.5)
    out = split_at_seams(cap, _regions(cap, truth), 1, rule, F)
    assert out is None or int(out[1].max()) <= rule.max_parts ** 2


def _with_lines(cap: Capture, truth: np.ndarray, rows: list[int]) -> Capture:
    """The capture's box tops plain grey (0.5, faint noise) with 2-pixel dark lines (0.2) along
    the image rows ``rows`` (a flap seam, a joint between cartons)."""
    noise = np.random.default_rng(1).normal(0.0, 0.01, truth.shape).astype(np.float32)
    inten = np.float32(0.5) + noise
    for r in rows:
        inten[r:r + 2][truth[r:r + 2] > 0] = 0.2
    return Capture(intensity=inten, points=cap.points, camera=CAM)


FLAPS = SeamRule(min_span=0.8, contrast=0.1, min_side_m=0.1, flap_seams=True)


def test_a_cartons_own_flap_seam_is_no_joint_but_two_cartons_with_theirs_are_split():
    # one 0.50 x 0.36 m carton whose flaps meet along its middle (the longer side's direction)
    _, cap, truth = _block(1, 1, size=(0.50, 0.36))
    v = np.nonzero(truth > 0)[0]
    one = _with_lines(cap, truth, [int(round((v.min() + v.max()) / 2))])
    regions = _regions(one, truth)
    assert int(split_at_seams(one, regions, 1, SEAMS, F)[1].max()) == 2  # without the check: cut in two
    assert split_at_seams(one, regions, 1, FLAPS, F) is None
    # two 0.50 x 0.18 m cartons side by side: the joint plus each carton's own flap seam
    _, cap2, truth2 = _block(1, 2, size=(0.50, 0.18))
    spans = [np.nonzero(truth2 == k)[0] for k in (1, 2)]
    middles = [int(round((vk.min() + vk.max()) / 2)) for vk in spans]
    joint = max(int(vk.min()) for vk in spans)  # first row of the lower carton
    two = _with_lines(cap2, truth2, [*middles, joint - 1])
    regions2 = _regions(two, truth2)
    pix, part = split_at_seams(two, regions2, 1, FLAPS, F)
    assert int(part.max()) == 2
    assert min(_parts_match_truth(regions2, pix, part, truth2)) > 0.9


def test_band_profiles_one_turn_at_a_time_equal_all_turns_at_once(monkeypatch):
    """Large surfaces are binned one turn at a time (cache-sized arrays); the counts, seam counts,
    offsets and sizes are the very numbers of binning every turn at once."""
    import plugins.carton_seams as cs

    rng = np.random.default_rng(3)
    vv, uu = np.mgrid[0:180, 0:240]
    keep = rng.random(vv.size) > 0.05  # a ragged surface
    du = uu.ravel()[keep] - 119.5 + 0.25
    dv = vv.ravel()[keep] - 89.5
    seam_px = np.flatnonzero(rng.random(du.size) < 0.1)
    turns = np.radians(np.arange(-1.5, 1.5 + 1e-9, 0.25))
    axes = np.stack([np.cos(turns), np.sin(turns)], axis=1)
    monkeypatch.setattr(cs, "_ROWWISE_MIN_PIXELS", 10**9)
    at_once = cs.band_profiles(du.astype(np.float64), dv.astype(np.float64), axes, seam_px)
    monkeypatch.setattr(cs, "_ROWWISE_MIN_PIXELS", 0)
    per_turn = cs.band_profiles(du.astype(np.float64), dv.astype(np.float64), axes, seam_px)
    for a, b in zip(at_once, per_turn, strict=True):
        np.testing.assert_array_equal(a, b)
    count, seam, _, size = per_turn
    assert count.sum() == 13 * du.size and seam.sum() == 13 * seam_px.size
    assert (size >= 240).all() and (seam <= count).all()
