"""Film-valley split: packs pressed together exactly aligned, told apart by the film in their joint."""

from __future__ import annotations

import numpy as np
import scene_builder as sb

from framework.types import Regions
from plugins.film_valleys import best_valley_cut, film_valley_split, joint_drops
from plugins.surface_graph import SurfaceGraphGrouper

CAN_S, TOP_H = 0.066, 0.30
CAM = sb.camera(640, 512, fx=1000.0)  # 2.7 mm pixels at the tops


def lattice(rows: int, cols: int, s: float = CAN_S) -> tuple[np.ndarray, np.ndarray]:
    """Centres (rows x cols, x along cols) and their 4-neighbour edges."""
    xy = np.array([((j - (cols - 1) / 2) * s, (i - (rows - 1) / 2) * s) for i in range(rows) for j in range(cols)])
    idx = np.arange(rows * cols).reshape(rows, cols)
    pairs = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1)])
    return xy, pairs


def gap_points(xy: np.ndarray, s: float, level: float, joint_x: float | None, dip: float, noise: float,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Film points on a 1 mm grid between the products (beyond s/2 of every centre), ``dip`` lower
    within 6 mm of the line x = ``joint_x``, with Gaussian depth noise."""
    g = np.arange(-0.2, 0.2, 0.001)
    gx, gy = np.meshgrid(g, g)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    lo, hi = xy.min(axis=0) - s / 2, xy.max(axis=0) + s / 2
    inside = ((pts >= lo) & (pts <= hi)).all(axis=1)
    far = np.min(((pts[:, None, :] - xy[None]) ** 2).sum(-1), axis=1) > (s / 2) ** 2
    pts = pts[inside & far]
    h = np.full(len(pts), level)
    if joint_x is not None:
        h[np.abs(pts[:, 0] - joint_x) < 0.006] -= dip
    return pts, h + np.random.default_rng(seed).normal(0.0, noise, len(h))


def test_a_valley_along_the_joint_cuts_two_packs_apart():
    xy, pairs = lattice(4, 4)  # two 4 x 2 packs side by side along x, joint at x = 0
    pts, h = gap_points(xy, CAN_S, -0.015, 0.0, 0.010, 0.0005)
    side = best_valley_cut(xy, pairs, pts, h, 0.004)
    assert side is not None
    assert set(np.nonzero(side)[0]) in ({i for i in range(16) if xy[i, 0] > 0}, {i for i in range(16) if xy[i, 0] < 0})
    labels = film_valley_split(xy, pairs, pts, h, 0.004, min_part=6)
    assert sorted(np.bincount(labels).tolist()) == [8, 8]
    assert len(set(labels[xy[:, 0] < 0])) == 1 and len(set(labels[xy[:, 0] > 0])) == 1


def test_level_film_a_shallow_valley_or_small_parts_cut_nothing():
    xy, pairs = lattice(4, 4)
    flat, hf = gap_points(xy, CAN_S, -0.015, None, 0.0, 0.0005)
    assert best_valley_cut(xy, pairs, flat, hf, 0.004) is None  # one pack: its film is level
    pts, h = gap_points(xy, CAN_S, -0.015, 0.0, 0.002, 0.0005)
    assert best_valley_cut(xy, pairs, pts, h, 0.004) is None  # 2 mm: within what sag does
    pts, h = gap_points(xy, CAN_S, -0.015, 0.0, 0.010, 0.0005)
    assert best_valley_cut(xy, pairs, pts, h, 0.004, min_part=9) is None  # parts of 8 < 9
    assert best_valley_cut(xy, pairs, pts[:5], h[:5], 0.004) is None  # no film seen: nothing cut
    # a valley at the outermost line has no row beyond it: a single row is never cut off
    xy3, pairs3 = lattice(4, 3)
    p3, h3 = gap_points(xy3, CAN_S, -0.015, CAN_S, 0.010, 0.0005)
    assert best_valley_cut(xy3, pairs3, p3, h3, 0.004) is None


def _lids_under_film(films: list, discs: list, missed: tuple[int, ...] = ()) -> tuple:
    """Capture, regions and region ids of lids under film sheets: the film is no region, only
    the lids are product tops, except the ``missed`` discs (by index: tops the segmenter lost)."""
    scene = sb.Scene(boxes=films, discs=discs)
    cap = sb.render(scene, CAM)
    labels = sb.label_image(scene, CAM)
    labels[(labels <= len(films)) | np.isin(labels, [len(films) + k + 1 for k in missed])] = 0
    regions = Regions.from_labels(labels, cap)
    return cap, regions, tuple(int(r) for r in regions.ids)


def _two_touching_packs(joint_groove_m: float, lid_noise_m: float = 0.0) -> tuple:
    """Two 4 x 4 can packs pressed together exactly aligned (lids r 30 mm at 66 mm), each under
    a film sheet 15 mm below the lids whose edges round down by ``joint_groove_m`` (a valley of
    about 8.6 mm in the band medians for 20 mm); lid heights scattered by ``lid_noise_m``."""
    half = 2 * CAN_S
    discs = sb.pack(-half, 0.0, 4, 4, CAN_S, 0.03, TOP_H) + sb.pack(half, 0.0, 4, 4, CAN_S, 0.03, TOP_H)
    jitter = np.random.default_rng(3).normal(0.0, lid_noise_m, len(discs))
    discs = [sb.Disc(d.x, d.y, d.radius_m, d.height_m + float(dz)) for d, dz in zip(discs, jitter, strict=True)]
    films = [sb.BoxTop(x, 0.0, 4 * CAN_S, 4 * CAN_S, TOP_H - 0.015, edge_radius_m=joint_groove_m)
             for x in (-half, half)]
    return _lids_under_film(films, discs)


def test_grouper_cuts_packs_pressed_together_at_their_film_joint():
    cap, regions, ids = _two_touching_packs(0.02)
    merged = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(), seed=0).group(cap, regions, ids)
    assert [len(g.region_ids) for g in merged.groups] == [32]  # the paper's failure
    out = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(film_valley_split=True), seed=0).group(cap, regions, ids)
    assert sorted(len(g.region_ids) for g in out.groups) == [16, 16]
    xs = sorted(float(np.mean(np.asarray(g.info["centres_m"])[:, 0])) for g in out.groups)
    np.testing.assert_allclose(xs, [-2 * CAN_S, 2 * CAN_S], atol=0.003)


def test_grouper_keeps_one_pack_under_level_film_whole():
    cap, regions, ids = _two_touching_packs(0.0)  # film without a joint: one sheet's level
    out = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(film_valley_split=True), seed=0).group(cap, regions, ids)
    assert [len(g.region_ids) for g in out.groups] == [32]


def test_no_joint_beside_a_ragged_row():
    """The rows either side of a joint are whole sides of two packs: where one of them lacks
    products (a pack seen in part, tops missed), a valley there cuts nothing."""
    xy, pairs = lattice(4, 4)
    pts, h = gap_points(xy, CAN_S, -0.015, 0.0, 0.010, 0.0005)
    gone = np.nonzero(np.isclose(xy[:, 0], CAN_S / 2) & (xy[:, 1] > 0))[0]  # 2 of the 4 beside the joint
    keep = np.setdiff1d(np.arange(16), gone)
    remap = np.full(16, -1)
    remap[keep] = np.arange(len(keep))
    sub = remap[pairs]
    sub = sub[(sub >= 0).all(axis=1)]
    assert best_valley_cut(xy[keep], sub, pts, h, 0.004) is None
    assert best_valley_cut(xy, pairs, pts, h, 0.004) is not None


def test_tops_as_noisy_as_the_valley_is_deep_cut_nothing():
    """The valley must also be 3 x the tops' own depth noise (robust sigma of the measured lid
    heights): 6 mm of scatter puts the bound beyond this 8.6 mm valley."""
    params = SurfaceGraphGrouper.Params(film_valley_split=True)
    cap, regions, ids = _two_touching_packs(0.02, lid_noise_m=0.0005)
    assert sorted(len(g.region_ids) for g in SurfaceGraphGrouper(params, seed=0).group(cap, regions, ids).groups) \
        == [16, 16]
    cap, regions, ids = _two_touching_packs(0.02, lid_noise_m=0.006)  # (one lid leaves the layer)
    assert len(SurfaceGraphGrouper(params, seed=0).group(cap, regions, ids).groups) == 1
    loose = params.model_copy(update={"film_valley_noise_k": 0.0})
    halves = SurfaceGraphGrouper(loose, seed=0).group(cap, regions, ids).groups
    assert len(halves) == 2 and min(len(g.region_ids) for g in halves) >= 15


def test_joint_drops_measure_each_line_against_the_lines_beside_it():
    xy, _ = lattice(4, 4)  # columns along x: lines at x = -66, 0, +66 mm
    rows = np.round(xy[:, 0] / CAN_S + 1.5).astype(np.int64)
    pts, h = gap_points(xy, CAN_S, -0.015, 0.0, 0.010, 0.0005)
    drop, bins = joint_drops(xy, rows, pts, h)
    assert bins.tolist() == [4, 4, 4]  # one bin per product along each line
    np.testing.assert_allclose(drop, [-0.010, 0.010, -0.010], atol=0.001)  # the joint lies 10 mm lower
    flat, hf = gap_points(xy, CAN_S, -0.015, None, 0.0, 0.0005)
    np.testing.assert_allclose(joint_drops(xy, rows, flat, hf)[0], 0.0, atol=0.001)
    drop, bins = joint_drops(xy, rows, flat[:5], hf[:5])  # no film seen
    assert bins.tolist() == [0, 0, 0] and np.isnan(drop).all()
    drop, bins = joint_drops(xy[:4], np.zeros(4, dtype=np.int64), flat, hf)  # one row: no line
    assert drop.size == 0 and bins.size == 0


def _pack_beside_two_halves(film: str) -> tuple:
    """Two 2 x 4 packs of cans standing apart (the lattice unit) and a 4 x 4 lattice of the same
    cans, under film 15 mm below the lids: ``taut`` one film, 2 mm higher over the middle
    column of gaps (one pack); ``joint`` two films pressed together, rounding down into their
    joint (two 2 x 4 packs); ``none`` no film seen."""
    discs = (sb.pack(-0.42, -0.12, 2, 4, CAN_S, 0.03, TOP_H) + sb.pack(-0.42, 0.12, 2, 4, CAN_S, 0.03, TOP_H)
             + sb.pack(0.2, 0.0, 4, 4, CAN_S, 0.03, TOP_H))
    films = {"taut": [sb.BoxTop(0.2, 0.0, 4 * CAN_S, 4 * CAN_S, TOP_H - 0.017),
                      sb.BoxTop(0.2, 0.0, CAN_S, 4 * CAN_S, TOP_H - 0.015)],
             "joint": [sb.BoxTop(x, 0.0, 2 * CAN_S, 4 * CAN_S, TOP_H - 0.015, edge_radius_m=0.02)
                       for x in (0.2 - CAN_S, 0.2 + CAN_S)],
             "none": []}[film]
    return _lids_under_film(films, discs)


def test_film_level_along_a_joint_the_lattice_prior_proposes_keeps_the_pack_whole():
    """Beyond the paper: the lattice prior would cut the 4 x 4 lattice into two 2 x 4 packs; the
    film seen along that joint lies higher than the lines beside it (one pack's taut film), so
    with ``lattice_film_veto`` the pack stays whole. Film wrapping down into the joint, or no
    film seen at all, leaves the prior's split."""
    prior = SurfaceGraphGrouper.Params(lattice_prior=True)
    veto = SurfaceGraphGrouper.Params(lattice_prior=True, lattice_film_veto=True)
    for film, with_veto in (("taut", [8, 8, 16]), ("joint", [8, 8, 8, 8]), ("none", [8, 8, 8, 8])):
        cap, regions, ids = _pack_beside_two_halves(film)
        sizes = sorted(len(g.region_ids) for g in SurfaceGraphGrouper(prior, seed=0).group(cap, regions, ids).groups)
        assert sizes == [8, 8, 8, 8], film
        out = SurfaceGraphGrouper(veto, seed=0).group(cap, regions, ids)
        assert sorted(len(g.region_ids) for g in out.groups) == with_veto, film
        if film == "taut":  # the whole pack, centred where it stands
            whole = max(out.groups, key=lambda g: len(g.region_ids))
            np.testing.assert_allclose(np.asarray(whole.info["centres_m"])[:, :2].mean(axis=0), [0.2, 0.0], atol=0.003)


def _two_lattices_beside_three_packs(film: str) -> tuple:
    """Three 2 x 4 packs of cans standing apart and two 4 x 4 lattices of the same cans (each
    shows the other's size, the 2 x 4 is shown more often), film 15 mm below the lids as in
    :func:`_pack_beside_two_halves`: ``joint`` each lattice two packs whose films round down into
    their joint, ``taut`` each one pack under one film, ``none`` no film seen."""
    discs = [d for y in (-0.3, 0.0, 0.3) for d in sb.pack(-0.3, y, 2, 4, CAN_S, 0.03, TOP_H)]
    films = []
    for y in (-0.17, 0.17):
        discs += sb.pack(0.25, y, 4, 4, CAN_S, 0.03, TOP_H)
        films += {"taut": [sb.BoxTop(0.25, y, 4 * CAN_S, 4 * CAN_S, TOP_H - 0.017),
                           sb.BoxTop(0.25, y, CAN_S, 4 * CAN_S, TOP_H - 0.015)],
                  "joint": [sb.BoxTop(x, y, 2 * CAN_S, 4 * CAN_S, TOP_H - 0.015, edge_radius_m=0.02)
                            for x in (0.25 - CAN_S, 0.25 + CAN_S)],
                  "none": []}[film]
    return _lids_under_film(films, discs)


def test_a_pack_size_that_more_packs_tile_splits_where_the_film_confirms_its_joint():
    """Beyond the paper: each 4 x 4 lattice is a size another pack shows, so the lattice prior
    keeps it whole; with ``lattice_outnumbered`` the 2 x 4 (shown three times) splits it in two,
    but only where the film seen along the joint lies lower than the lines beside it."""
    base = SurfaceGraphGrouper.Params(lattice_prior=True, lattice_min_support=2, lattice_film_veto=True)
    more = base.model_copy(update={"lattice_outnumbered": True})
    for film, with_rule in (("joint", [8] * 7), ("taut", [8, 8, 8, 16, 16]), ("none", [8, 8, 8, 16, 16])):
        cap, regions, ids = _two_lattices_beside_three_packs(film)
        sizes = sorted(len(g.region_ids) for g in SurfaceGraphGrouper(base, seed=0).group(cap, regions, ids).groups)
        assert sizes == [8, 8, 8, 16, 16], film
        out = SurfaceGraphGrouper(more, seed=0).group(cap, regions, ids)
        assert sorted(len(g.region_ids) for g in out.groups) == with_rule, film
        if film == "joint":  # each half a 2 x 4 block beside the joint at x = 0.25
            for g in out.groups:
                c = np.asarray(g.info["centres_m"])
                if c[:, 0].mean() > 0:
                    assert abs(abs(c[:, 0].mean() - 0.25) - CAN_S) < 0.004
                    assert np.ptp(c[:, 0]) < 1.5 * CAN_S and np.ptp(c[:, 1]) > 2.5 * CAN_S


def _lattice_with_empty_sites(film: str) -> tuple:
    """Three 2 x 4 packs of cans standing apart and a 4 x 4 lattice of the same cans (two 2 x 4
    packs pressed together, joint at x = 0.25) with empty sites: ``joint`` the two packs' films
    round down into the joint and a carton 10 cm high stands on two sites of the right pack;
    ``missed`` one taut film over one pack, and three tops of its outer right column are missed
    (their lids, 5 mm below the tops, are seen but no product tops)."""
    discs = [d for y in (-0.3, 0.0, 0.3) for d in sb.pack(-0.3, y, 2, 4, CAN_S, 0.03, TOP_H)]
    lattice_discs = sb.pack(0.25, 0.0, 4, 4, CAN_S, 0.03, TOP_H)
    if film == "joint":
        films = [sb.BoxTop(x, 0.0, 2 * CAN_S, 4 * CAN_S, TOP_H - 0.015, edge_radius_m=0.02)
                 for x in (0.25 - CAN_S, 0.25 + CAN_S)]
        films.append(sb.BoxTop(0.25 + 1.5 * CAN_S, 0.0, 1.2 * CAN_S, 1.2 * CAN_S, TOP_H + 0.1))  # on 2 sites
        lattice_discs = [d for d in lattice_discs if not (d.x > 0.25 + CAN_S and abs(d.y) < CAN_S)]
        return _lids_under_film(films, discs + lattice_discs)
    films = [sb.BoxTop(0.25, 0.0, 4 * CAN_S, 4 * CAN_S, TOP_H - 0.017),
             sb.BoxTop(0.25, 0.0, CAN_S, 4 * CAN_S, TOP_H - 0.015)]
    missed = [i for i, d in enumerate(lattice_discs) if d.x > 0.25 + CAN_S and d.y < CAN_S]
    for k in missed:
        lid = lattice_discs[k]
        lattice_discs[k] = sb.Disc(lid.x, lid.y, lid.radius_m, TOP_H - 0.005)
    return _lids_under_film(films, discs + lattice_discs, missed=tuple(len(discs) + k for k in missed))


def test_a_lattice_with_empty_sites_splits_into_its_complete_blocks_where_the_film_confirms_the_joint():
    """Beyond the paper: with ``lattice_partial`` a 4 x 4 lattice with two sites under a carton
    is tiled by the 2 x 4 the other packs show; the film confirms the joint, so the complete
    left block is a pack and the right block's six tops stay one group (the pose stage refuses it
    as covered). One pack under one taut film with three tops missed (their lids seen 5 mm below
    the tops) stays whole: the film along the middle line lies higher than beside it."""
    base = SurfaceGraphGrouper.Params(lattice_prior=True, lattice_min_support=2, lattice_film_veto=True,
                                      lattice_outnumbered=True)
    partial = base.model_copy(update={"lattice_partial": True})
    cap, regions, ids = _lattice_with_empty_sites("joint")
    assert sorted(len(g.region_ids) for g in SurfaceGraphGrouper(base, seed=0).group(cap, regions, ids).groups) \
        == [8, 8, 8, 14]
    out = SurfaceGraphGrouper(partial, seed=0).group(cap, regions, ids)
    sizes = {len(g.region_ids): np.asarray(g.info["centres_m"]) for g in out.groups if g.info["centres_m"][0][0] > 0}
    assert sorted(len(g.region_ids) for g in out.groups) == [6, 8, 8, 8, 8]
    np.testing.assert_allclose(sizes[8][:, :2].mean(axis=0), [0.25 - CAN_S, 0.0], atol=0.003)
    assert np.ptp(sizes[8][:, 0]) < 1.5 * CAN_S and np.ptp(sizes[6][:, 0]) < 1.5 * CAN_S
    cap, regions, ids = _lattice_with_empty_sites("missed")
    for params in (base, partial):
        assert sorted(len(g.region_ids) for g in SurfaceGraphGrouper(params, seed=0).group(cap, regions, ids).groups) \
            == [8, 8, 8, 13]


def test_joint_drops_along_the_given_axis_on_rows_of_unequal_extent():
    """Three tops of the last row missing tilt the axis taken from the first and last rows'
    centroids, and the lines' bands with it; the lattice's own axis, given,
    keeps every line's four bins and finds the 10 mm valley at the middle line."""
    xy, _ = lattice(4, 4)
    rows = np.round(xy[:, 0] / CAN_S + 1.5).astype(np.int64)
    pts, h = gap_points(xy, CAN_S, -0.015, 0.0, 0.010, 0.0005)
    keep = ~((rows == 3) & (xy[:, 1] < CAN_S))
    drop, bins = joint_drops(xy[keep], rows[keep], pts, h, np.array([1.0, 0.0]))
    assert bins.tolist() == [4, 4, 4]
    np.testing.assert_allclose(drop, [-0.010, 0.010, -0.010], atol=0.001)
    tilted, _ = joint_drops(xy[keep], rows[keep], pts, h)
    assert tilted[1] < 0.005  # along the tilted axis the valley is lost


def test_film_confirms_a_joint_only_beyond_the_tops_own_depth_noise():
    """``film_confirms``: a 2 mm drop over 4 bins confirms a joint when the tops' heights scatter
    by 0.5 mm, not when they scatter by 4 mm (a consumer camera's film scatters as much); too
    few bins confirm nothing."""
    grouper = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(lattice_outnumbered_drop_m=0.0015), seed=0)
    up = np.array([0.0, 0.0, -1.0])
    drop, bins = np.array([0.002]), np.array([4])
    for scatter, confirmed in ((0.0005, True), (0.004, False)):
        discs = sb.pack(0.0, 0.0, 4, 4, CAN_S, 0.03, TOP_H)
        dz = np.random.default_rng(5).normal(0.0, scatter, len(discs))
        discs = [sb.Disc(d.x, d.y, d.radius_m, d.height_m + float(z)) for d, z in zip(discs, dz, strict=True)]
        cap, regions, ids = _lids_under_film([], discs)
        g = SurfaceGraphGrouper(seed=0).group(cap, regions, ids).groups[0]
        assert grouper.film_confirms(g, up, regions, drop, bins) is confirmed, scatter
        assert not grouper.film_confirms(g, up, regions, drop, np.array([1]))


def test_joint_drops_abstain_without_a_warning_when_a_row_is_empty():
    """Row indices 0 and 2 only (no product in row 1): no lattice, every joint NaN, and no
    'Mean of empty slice' warning (it used to be numpy's NaN that made the cue abstain)."""
    import warnings

    xy, _ = lattice(3, 3)
    rows = np.repeat([0, 1, 2], 3)
    keep = rows != 1
    gap_xy, gap_h = gap_points(xy, CAN_S, TOP_H, None, 0.0, 0.0005)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        drop, bins = joint_drops(xy[keep], rows[keep], gap_xy, gap_h)
    assert drop.shape == (2,) and np.isnan(drop).all() and (bins == 0).all()
    drop, _ = joint_drops(xy, rows, gap_xy, gap_h)  # (the full lattice: both joints read)
    assert np.isfinite(drop).all()
