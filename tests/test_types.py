"""Regions built again from an edited label image (``relabelled``) equal regions built from
scratch: the same pixel runs, ids, counts and boxes; unchanged regions keep their stats."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb

from framework.types import Camera, Capture, Regions, _sort_by_label


def _scene():
    scene = sb.Scene(boxes=[sb.BoxTop(-0.5, -0.3, 0.4, 0.3, 0.5), sb.BoxTop(0.3, 0.2, 0.5, 0.4, 0.3, yaw_deg=20)],
                     discs=[sb.Disc(-0.4, 0.4, 0.1, 0.4), sb.Disc(0.5, -0.4, 0.08, 0.35)])
    cap = sb.render(scene)
    cap.points[100:104, 50:60] = np.nan  # a dropout
    return cap, sb.label_image(scene)


def _edits(labels: np.ndarray) -> list[tuple[np.ndarray, list[int]]]:
    """Edited label images and the ids whose pixels each edit changes."""
    cut = labels.copy()
    cut[:, :160][cut[:, :160] == 3] = 0  # a disc cut in half
    split = labels.copy()
    split[:, 170:][split[:, 170:] == 2] = 9  # a box split into a new id
    merged = labels.copy()
    merged[merged == 4] = 2  # a disc merged into a box
    gone = labels.copy()
    gone[gone == 1] = 0  # a region removed
    return [(labels.copy(), []), (cut, [3]), (split, [2, 9]), (merged, [2, 4]), (gone, [1])]


@pytest.mark.parametrize("case", range(5))
def test_relabelled_regions_equal_regions_built_from_scratch(case):
    cap, truth = _scene()
    old = Regions.from_labels(truth, cap)
    labels, changed = _edits(truth)[case]
    new = old.relabelled(labels, cap, np.array(changed, np.int64))
    ref = Regions.from_labels(labels, cap)
    for name in ("labels", "ids", "pixel_count", "bbox"):
        assert np.array_equal(getattr(new, name), getattr(ref, name)), name
        assert getattr(new, name).dtype == getattr(ref, name).dtype, name
    for a, b in zip(new._pixel_order, ref._pixel_order, strict=True):
        assert np.array_equal(a, b)
    np.testing.assert_allclose(new.centroid, ref.centroid, rtol=1e-12)
    np.testing.assert_allclose(new.area_m2, ref.area_m2, rtol=1e-12)
    for rid in old.ids:
        if rid in new.ids and rid not in changed:  # reused as they were
            assert np.array_equal(new.centroid[new.index_of[rid]], old.centroid[old.index_of[rid]])


def test_relabelled_regions_built_by_hand_are_sorted_from_scratch():
    cap, truth = _scene()
    ref = Regions.from_labels(truth, cap)
    keep = ref.ids != 3  # ids that do not name every labelled pixel
    hand = Regions(labels=ref.labels, ids=ref.ids[keep], pixel_count=ref.pixel_count[keep],
                   area_m2=ref.area_m2[keep], centroid=ref.centroid[keep], normal=ref.normal[keep],
                   bbox=ref.bbox[keep])
    new = hand.relabelled(truth, cap, np.zeros(0, np.int64))
    assert np.array_equal(new.ids, ref.ids)
    assert np.array_equal(new.bbox, ref.bbox)
    for a, b in zip(new._pixel_order, ref._pixel_order, strict=True):
        assert np.array_equal(a, b)


def _stable_argsort_by_label(flat: np.ndarray):
    """The reference: a stable argsort of the labels, background dropped."""
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=1) if flat.size else np.zeros(1, np.int64)
    ids = np.flatnonzero(counts[1:]).astype(np.int32) + np.int32(1)
    ends = np.cumsum(counts[ids]).astype(np.int64)
    return order[int(counts[0]):], ends - counts[ids], ends, ids


def test_sort_by_label_equals_a_stable_argsort():
    rng = np.random.default_rng(2)
    runs = rng.integers(1, 30, 300)
    cases = [np.zeros(0, np.int32), np.zeros(10, np.int32), np.array([5], np.int32),
             np.array([0, 3, 3, 0, 2, 3], np.int32), rng.integers(0, 4, 1000).astype(np.int32),
             rng.integers(0, 70000, 5000).astype(np.int32),  # labels beyond 16 bits
             np.repeat(rng.integers(0, 50, 300), runs).astype(np.int32)]
    for flat in cases:
        for got, want in zip(_sort_by_label(flat), _stable_argsort_by_label(flat), strict=True):
            assert np.array_equal(got, want) and got.dtype == want.dtype


def test_with_stats_keeps_the_pixel_sort_and_refuses_other_fields():
    cam = Camera(width=4, height=3, fx=10.0, fy=10.0, cx=1.5, cy=1.0)
    pts = np.dstack([*np.meshgrid(np.arange(4.0), np.arange(3.0)), np.full((3, 4), 2.0)]).astype(np.float32)
    cap = Capture(intensity=np.zeros((3, 4), np.float32), points=pts, camera=cam)
    lab = np.array([[1, 1, 2, 2], [1, 1, 2, 2], [0, 0, 2, 2]])
    regions = Regions.from_labels(lab, cap)
    moved = regions.with_stats(centroid=regions.centroid + 1.0)
    assert moved.__dict__["_pixel_order"] is regions.__dict__["_pixel_order"]
    np.testing.assert_array_equal(moved.pixels(2), regions.pixels(2))
    np.testing.assert_allclose(moved.centroid, regions.centroid + 1.0)
    np.testing.assert_array_equal(moved.area_m2, regions.area_m2)
    with pytest.raises(ValueError, match="labels"):
        regions.with_stats(labels=lab)


@pytest.mark.parametrize("min_area_m2", [0.0, 2e-4, 0.05, 10.0])
def test_regions_from_components_equal_the_area_filter_then_from_labels(min_area_m2):
    """The fused area filter keeps, numbers and describes exactly the regions that the
    watershed's separate filter followed by ``from_labels`` gives."""
    from plugins.watershed_edges import drop_small_pieces
    cap, truth = _scene()
    pieces = truth.copy()
    pieces[pieces == 3] = 7       # id gaps
    pieces[200:203, 20:23] = 5    # a tiny piece
    pieces[100:104, 50:60] = 6    # a piece of invalid pixels only (the dropout)
    kept = drop_small_pieces(pieces, cap.pixel_area_m2, min_area_m2)
    kept = np.unique(np.where(cap.valid, kept, 0), return_inverse=True)[1].reshape(kept.shape).astype(np.int32)
    ref = Regions.from_labels(kept, cap)  # (numbered 1..N over the regions with valid pixels)
    got = Regions.from_components(pieces, cap, min_area_m2)
    kept = (ref.ids.size, got.ids.size)
    assert kept[0] == kept[1]
    assert np.array_equal(got.ids, np.arange(1, kept[1] + 1))
    np.testing.assert_array_equal(got.labels, ref.labels)
    for name in ("pixel_count", "area_m2", "centroid", "normal", "bbox"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    for rid in got.ids:
        np.testing.assert_array_equal(got.pixels(int(rid)), ref.pixels(int(rid)))
    if min_area_m2 == 2e-4:
        assert 0 < kept[1] < len(np.unique(truth)) + 1  # the tiny piece went, the others stayed
