"""surface_graph grouper: packs from product tops on small rendered scenes with known layout."""

from __future__ import annotations

import numpy as np
import pytest
import scene_builder as sb

from framework.geometry import scene_up
from framework.plugin_manager import build_registry, get_plugin_manager
from framework.types import Regions
from plugins.surface_graph import (
    SurfaceGraphGrouper,
    block_tilings,
    empty_site_centres,
    lattice_sites,
    lattice_splits,
    link_pairs,
    near_neighbour_mask,
    plane_ransac,
)

CAM = sb.camera(320, 256, fx=500.0)
BOTTLE_S, CAN_S = 0.08, 0.066


def run(discs, seed=0, **params):
    """Render discs, label them from the scene truth, group every top."""
    scene = sb.Scene(discs=discs)
    cap = sb.render(scene, CAM)
    regions = Regions.from_labels(sb.label_image(scene, CAM), cap)
    grouper = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params), seed=seed)
    return grouper.group(cap, regions, tuple(int(r) for r in regions.ids)), regions


def edge_lengths(grouping, regions, key):
    pairs = grouping.debug[key]
    c = regions.centroid[[regions.index_of[int(r)] for r in pairs.ravel()]].reshape(-1, 2, 3)
    return np.linalg.norm(c[:, 0] - c[:, 1], axis=1)


def test_registered():
    reg = build_registry(get_plugin_manager(load_entry_points=False))
    assert reg.get("grouper", "surface_graph").cls is SurfaceGraphGrouper


def test_2x3_caps_are_one_pack():
    out, regions = run(sb.pack(0.05, -0.02, 2, 3, BOTTLE_S, 0.015, 0.30))
    assert len(out.groups) == 1
    g = out.groups[0]
    assert sorted(g.region_ids) == sorted(regions.ids.tolist())
    assert g.info["spacing_m"] == pytest.approx(BOTTLE_S, abs=0.001)
    assert g.info["spacing_source"] == "edges"
    assert g.info["centres_m"].shape == (6, 3)
    assert len(out.debug["edges_kept"]) == 2 * 2 + 3 * 1  # 4-neighbours only
    assert len(out.debug["edges_cut"]) == 0
    np.testing.assert_allclose(g.info["plane_normal"], [0, 0, -1], atol=0.02)


def test_two_3x4_packs_20mm_apart_are_two():
    half = 4 * BOTTLE_S / 2 + 0.01
    a = sb.pack(-half, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30)
    b = sb.pack(half, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30)
    out, _ = run(a + b)
    assert [g.region_ids for g in out.groups] == [tuple(range(1, 13)), tuple(range(13, 25))]
    for g in out.groups:
        assert g.info["spacing_m"] == pytest.approx(BOTTLE_S, abs=0.001)


def test_median_cut_separates_packs_the_neighbour_rule_lets_through():
    half = 4 * BOTTLE_S / 2 + 0.01
    discs = sb.pack(-half, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30) + sb.pack(half, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30)
    out, regions = run(discs, neighbour_factor=1.35)  # the 100 mm cross edges become candidates
    assert [len(g.region_ids) for g in out.groups] == [12, 12]
    cut = edge_lengths(out, regions, "edges_cut")
    assert len(cut) == 3  # one per row across the 20 mm gap
    np.testing.assert_allclose(cut, BOTTLE_S + 0.02, atol=0.002)
    np.testing.assert_allclose(out.debug["median_m"], BOTTLE_S, atol=0.001)
    np.testing.assert_allclose(out.debug["tolerance_m"], 0.1 * BOTTLE_S, atol=0.0002)
    # a tolerance wider than the gap merges them: the paper's failure mode, on purpose
    merged, _ = run(discs, neighbour_factor=1.35, tolerance_rel=0.3)
    assert len(merged.groups) == 1


def test_film_blobs_off_the_cap_plane_are_dropped():
    caps = sb.pack(0.0, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30)
    s = BOTTLE_S
    film = [sb.Disc(-s, -s / 2, 0.012, 0.27), sb.Disc(0.0, s / 2, 0.012, 0.255), sb.Disc(s, -s / 2, 0.012, 0.26)]
    out, regions = run(caps + film)
    film_ids = {13, 14, 15}
    assert len(out.groups) == 1
    assert set(out.groups[0].region_ids) == set(range(1, 13))
    assert set(out.debug["nodes_dropped"].tolist()) == film_ids
    assert out.groups[0].info["spacing_m"] == pytest.approx(s, abs=0.001)
    # without the plane step the blobs (57 mm from four caps) would wreck the spacing
    assert len(out.debug["edges_kept"]) == 3 * 3 + 4 * 2


def test_diagonal_neighbours_are_not_edges():
    out, regions = run(sb.pack(0.0, 0.0, 3, 4, CAN_S, 0.028, 0.12, yaw_deg=30.0))
    assert len(out.groups) == 1
    kept = edge_lengths(out, regions, "edges_kept")
    assert len(kept) == 17
    np.testing.assert_allclose(kept, CAN_S, atol=0.0015)
    pruned = edge_lengths(out, regions, "edges_pruned")
    assert len(pruned) > 0 and pruned.min() > 1.3 * CAN_S  # the diagonals
    assert len(out.debug["edges_cut"]) == 0


def test_staggered_layout_keeps_all_six_neighbours():
    s = CAN_S
    discs = [sb.Disc((j + 0.5 * (i % 2)) * s - 0.1, i * s * np.sqrt(3) / 2 - 0.06, 0.028, 0.12)
             for i in range(3) for j in range(4)]
    out, regions = run(discs)
    assert len(out.groups) == 1 and len(out.groups[0].region_ids) == 12
    kept = edge_lengths(out, regions, "edges_kept")
    assert len(kept) == 3 * 3 + 2 * 7  # in-row + between-row neighbours of a 3x4 staggered grid
    np.testing.assert_allclose(kept, s, atol=0.0015)


def test_bottles_and_cans_in_one_scene_each_get_their_spacing():
    bottles = sb.pack(-0.20, 0.0, 2, 3, BOTTLE_S, 0.015, 0.30)
    can_x = -0.20 + 1.5 * BOTTLE_S + 0.02 + 2 * CAN_S  # 20 mm between the outlines
    cans = sb.pack(can_x, 0.0, 3, 4, CAN_S, 0.028, 0.30)
    out, _ = run(bottles + cans)
    assert [g.region_ids for g in out.groups] == [tuple(range(1, 7)), tuple(range(7, 19))]
    assert out.groups[0].info["spacing_m"] == pytest.approx(BOTTLE_S, abs=0.001)
    assert out.groups[1].info["spacing_m"] == pytest.approx(CAN_S, abs=0.001)
    assert len(out.debug["edges_cut"]) == 0  # a global median would have cut one product's edges


def test_pack_on_another_level_is_its_own_layer():
    low = sb.pack(-0.10, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30)
    high = sb.pack(0.10 + 2 * CAN_S, 0.0, 2, 2, CAN_S, 0.028, 0.38)  # 80 mm higher, 20 mm away
    out, _ = run(low + high, link_distance_m=0.2)
    assert [len(g.region_ids) for g in out.groups] == [12, 4]
    assert out.groups[1].info["spacing_m"] == pytest.approx(CAN_S, abs=0.001)
    assert len(out.debug["nodes_dropped"]) == 0


def test_lone_product_is_kept_or_dropped_by_param():
    discs = sb.pack(-0.2, 0.0, 2, 3, BOTTLE_S, 0.015, 0.30) + [sb.Disc(0.4, 0.1, 0.015, 0.30)]
    out, _ = run(discs)
    assert [len(g.region_ids) for g in out.groups] == [6, 1]
    lone = out.groups[1]
    assert lone.info["spacing_source"] == "top_diameter"
    assert lone.info["spacing_m"] == pytest.approx(0.03, abs=0.006)
    assert np.isnan(out.debug["median_m"][1])
    strict, _ = run(discs, min_pack_products=2)
    assert [len(g.region_ids) for g in strict.groups] == [6]


def test_deterministic_and_empty_input():
    discs = sb.pack(0.0, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30) + [sb.Disc(0.0, 0.04, 0.012, 0.26)]
    a, _ = run(discs)
    b, _ = run(discs)
    assert [g.region_ids for g in a.groups] == [g.region_ids for g in b.groups]
    np.testing.assert_array_equal(a.debug["edges_kept"], b.debug["edges_kept"])
    scene = sb.Scene()
    cap = sb.render(scene, CAM)
    regions = Regions.from_labels(sb.label_image(scene, CAM), cap)
    empty = SurfaceGraphGrouper().group(cap, regions, ())
    assert empty.groups == () and empty.debug["nodes"].shape == (0, 3)


def test_helpers():
    c = np.array([[0, 0, 1.0], [0.08, 0, 1.0], [0.16, 0, 1.0], [0.08, 0.08, 1.0]])
    pairs, lengths = link_pairs(c, 0.1)
    assert pairs.tolist() == [[0, 1], [1, 2], [1, 3]]
    np.testing.assert_allclose(lengths, 0.08)
    mask = near_neighbour_mask(4, np.array([[0, 1], [0, 3]]), np.array([0.08, 0.113]), 1.2)
    assert mask.tolist() == [True, False]
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.2, 0.2, (20, 2)), np.full(20, 2.5)]
    pts[:3, 2] += 0.05  # three off-plane nodes
    normal, offset, inl = plane_ransac(pts, np.tile([0, 0, -1.0], (20, 1)), 0.01, 20.0, 50, rng)
    assert inl.tolist() == [False] * 3 + [True] * 17
    np.testing.assert_allclose(normal, [0, 0, -1], atol=1e-9)
    assert offset == pytest.approx(2.5)


def test_lattice_prior_splits_packs_pressed_together_that_other_packs_size():
    """Beyond the paper: a 2x3 pack stands apart; two more 2x3 packs touch exactly aligned (one
    2x6 lattice). The lone pack's lattice splits the pair; without the prior they stay merged."""
    cam = sb.camera(480, 320, fx=500.0)
    lone = sb.pack(-0.35, 0.0, 2, 3, CAN_S, 0.015, 0.30)
    pair = sb.pack(0.15, 0.0, 2, 6, CAN_S, 0.015, 0.30)  # two 2x3 packs with no gap
    scene = sb.Scene(discs=lone + pair)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    ids = tuple(int(r) for r in regions.ids)
    plain = SurfaceGraphGrouper().group(cap, regions, ids)
    assert sorted(len(g.region_ids) for g in plain.groups) == [6, 12]
    prior = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(lattice_prior=True)).group(cap, regions, ids)
    assert sorted(len(g.region_ids) for g in prior.groups) == [6, 6, 6]
    for g in prior.groups:  # each part is a 2x3 block: 3 columns of 66 mm, 2 rows
        c = g.info["centres_m"]
        assert np.ptp(c[:, 0]) == pytest.approx(2 * CAN_S, abs=0.004)
        assert np.ptp(c[:, 1]) == pytest.approx(CAN_S, abs=0.004)


def test_lattice_prior_keeps_a_pack_size_that_another_pack_shows():
    """Two separate 2x6 packs and one 2x3: the 2x6 lattice is a pack size seen twice, so neither
    2x6 pack is split although it is a multiple of the 2x3."""
    cam = sb.camera(560, 400, fx=500.0)
    a = sb.pack(-0.25, -0.12, 2, 6, CAN_S, 0.015, 0.30)
    b = sb.pack(-0.25, 0.12, 2, 6, CAN_S, 0.015, 0.30)
    c = sb.pack(0.35, 0.0, 2, 3, CAN_S, 0.015, 0.30)
    scene = sb.Scene(discs=a + b + c)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    for outnumbered in (False, True):  # the 2x3 is shown once, no more often than each 2x6 shows the other
        params = SurfaceGraphGrouper.Params(lattice_prior=True, lattice_outnumbered=outnumbered)
        out = SurfaceGraphGrouper(params).group(cap, regions, tuple(int(r) for r in regions.ids))
        assert sorted(len(g.region_ids) for g in out.groups) == [6, 12, 12]


def test_lattice_splits_lists_every_axis_a_unit_tiles():
    idx = np.array([(a, b) for a in range(4) for b in range(4)])
    square = lattice_splits((4, 4), idx, [(2, 4)])  # 4 x 4 of 2 x 4: cut across either axis
    assert [np.bincount(p).tolist() for p in square] == [[8, 8], [8, 8]]
    assert (square[0] == idx[:, 0] // 2).all() and (square[1] == idx[:, 1] // 2).all()
    idx = np.array([(a, b) for a in range(6) for b in range(2)])
    long = lattice_splits((6, 2), idx, [(2, 3), (2, 2)])  # largest unit first, then the next
    assert [np.bincount(p).tolist() for p in long] == [[6, 6], [4, 4, 4]]
    assert lattice_splits((6, 2), idx, [(2, 6), (3, 4)]) == []  # a unit as large as the pack, or none fits


def test_lattice_sites_with_empty_sites_and_their_block_tilings():
    """A 4 x 6 lattice of 66 mm with three sites empty (under an item): every centre keeps its
    site, the empty ones are placed on the fitted lattice, and the 2 x 3 unit tiles it into four
    blocks, of which the one with the empty sites is incomplete."""
    grid = [(i, j) for i in range(4) for j in range(6)]
    gone = {(2, 3), (3, 3), (3, 4)}
    rng = np.random.default_rng(1)
    ij = np.array([g for g in grid if g not in gone])
    centres = np.c_[ij[:, 1] * CAN_S + 0.1, ij[:, 0] * CAN_S - 0.2, np.full(len(ij), 2.5)]
    centres[:, :2] += rng.normal(0.0, 0.002, (len(ij), 2))
    (na, nb), idx = lattice_sites(centres, CAN_S, np.array([0.0, 0.0, -1.0]))
    assert sorted((na, nb)) == [4, 6] and len(idx) == 21 and len({tuple(r) for r in idx.tolist()}) == 21
    empty = empty_site_centres(centres, idx, (na, nb))
    truth = np.array([[j * CAN_S + 0.1, i * CAN_S - 0.2, 2.5] for i, j in sorted(gone)])
    assert len(empty) == 3
    assert np.linalg.norm(empty[:, None] - truth[None], axis=2).min(axis=0).max() < 0.003  # each truth placed
    tilings = block_tilings((na, nb), idx, [(2, 3)])
    assert len(tilings) == 1 and tilings[0][1] in ((2, 3), (3, 2))
    counts = sorted(np.bincount(tilings[0][0]).tolist())
    assert counts == [3, 6, 6, 6]  # the block with the empty sites holds 3 of 6
    assert lattice_sites(np.r_[centres, centres[:1]], CAN_S, np.array([0.0, 0.0, -1.0])) is None  # two on one site
    off = centres.copy()
    off[0, 0] += 0.3 * CAN_S  # a centre between sites
    assert lattice_sites(off, CAN_S, np.array([0.0, 0.0, -1.0])) is None


@pytest.mark.parametrize("min_side,sizes", [(1, [3, 3, 3, 3, 3]), (2, [3, 12])])
def test_a_single_row_does_not_cut_a_complete_pack_into_rows(min_side, sizes):
    """A 1x3 row (the visible part of a pack under another) beside a complete 3x4 pack of the
    same cans: as a lattice unit it would cut the pack into four rows of three."""
    cam = sb.camera(480, 320, fx=500.0)
    row = sb.pack(-0.35, 0.0, 3, 1, CAN_S, 0.015, 0.30)
    pack = sb.pack(0.15, 0.0, 3, 4, CAN_S, 0.015, 0.30)
    scene = sb.Scene(discs=row + pack)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    params = SurfaceGraphGrouper.Params(lattice_prior=True, lattice_min_side=min_side)
    out = SurfaceGraphGrouper(params).group(cap, regions, tuple(int(r) for r in regions.ids))
    assert sorted(len(g.region_ids) for g in out.groups) == sizes


def _rect_pack(x: float, y: float, rows: int, cols: int, sx: float, sy: float, height_m: float = 0.3):
    """A rows x cols grid of small carton tops (drawn as 12 mm discs) at spacings sx x sy."""
    return [sb.Disc(x + (j - (cols - 1) / 2) * sx, y + (i - (rows - 1) / 2) * sy, 0.012, height_m)
            for i in range(rows) for j in range(cols)]


def test_lattice_rule_keeps_both_sides_of_rectangular_products_and_drops_diagonals():
    tops = _rect_pack(0.0, 0.0, 3, 4, 0.042, 0.055)  # aspect 1.31: nearest-neighbour prunes the 55 mm sides
    out, _ = run(tops, tolerance_rel=0.05)
    assert len(out.groups) > 1  # the paper's rule: rows only
    out, regions = run(tops, tolerance_rel=0.05, neighbour_rule="lattice", median_by_direction=True)
    assert len(out.groups) == 1 and len(out.groups[0].region_ids) == 12
    kept = edge_lengths(out, regions, "edges_kept")
    assert len(kept) == 3 * 3 + 2 * 4  # 4-neighbours, no diagonal
    assert np.all((np.abs(kept - 0.042) < 0.002) | (np.abs(kept - 0.055) < 0.002))


def test_a_2x2_pack_of_rectangular_products_keeps_its_two_spacings():
    """Two edges per direction (95 mm and 64 mm) are enough for a direction's own median: the
    common median (~80 mm) would cut every edge of the pack."""
    out, regions = run(_rect_pack(0.05, 0.0, 2, 2, 0.095, 0.064), tolerance_rel=0.05, neighbour_rule="lattice",
                       median_by_direction=True)
    assert len(out.groups) == 1 and len(out.groups[0].region_ids) == 4
    kept = np.sort(edge_lengths(out, regions, "edges_kept"))
    np.testing.assert_allclose(kept, [0.064, 0.064, 0.095, 0.095], atol=0.002)


def test_direction_medians_still_cut_a_gap_between_rectangular_packs():
    a = _rect_pack(-0.095, 0.0, 3, 4, 0.042, 0.055)
    b = _rect_pack(0.095, 0.0, 3, 4, 0.042, 0.055)  # 4 x 42 mm + 22 mm gap: 64 mm links across
    out, regions = run(a + b, tolerance_rel=0.05, neighbour_rule="lattice", median_by_direction=True,
                       neighbour_factor=1.6)  # the cross links become candidates: the median cut must act
    assert sorted(len(g.region_ids) for g in out.groups) == [12, 12]
    np.testing.assert_allclose(edge_lengths(out, regions, "edges_cut"), 0.042 + 0.022, atol=0.003)


def test_lattice_rule_keeps_a_staggered_layout_connected():
    s = 0.07
    tops = [sb.Disc((j + 0.5 * (i % 2)) * s - 0.1, i * s * np.sqrt(3) / 2 - 0.06, 0.015, 0.3)
            for i in range(3) for j in range(4)]
    out, _ = run(tops, neighbour_rule="lattice", median_by_direction=True)
    assert len(out.groups) == 1 and len(out.groups[0].region_ids) == 12


def test_pieces_of_one_top_become_one_product_of_the_pack():
    """Beyond the paper: a speckled lid segmented in two regions. Without the rule its pieces are
    two products 2 cm apart (13 products, so no complete 3 x 4 lattice for the lattice prior);
    with ``fragment_max_rel`` they are one product at their merged centre and the pack keeps
    both regions."""
    discs = sb.pack(0.0, 0.0, 3, 4, CAN_S, 0.025, 0.30)
    scene = sb.Scene(discs=discs)
    cap = sb.render(scene, CAM)
    labels = sb.label_image(scene, CAM)
    vs, us = np.nonzero(labels == 6)  # one lid in the middle row
    right = us > np.median(us)
    labels[vs[right], us[right]] = 99  # its right half: a second region
    regions = Regions.from_labels(labels, cap)
    ids = tuple(int(r) for r in regions.ids)
    params = {"neighbour_rule": "lattice", "median_by_direction": True, "tolerance_rel": 0.05,
              "min_pack_products": 3}
    plain = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params)).group(cap, regions, ids)
    assert [len(np.unique(g.info["product_index"])) for g in plain.groups] == [13]
    out = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params, fragment_max_rel=0.35)).group(cap, regions, ids)
    assert [len(g.region_ids) for g in out.groups] == [13]
    g = out.groups[0]
    assert set(g.region_ids) == set(ids)
    prod = g.info["product_index"]
    assert len(np.unique(prod)) == 12
    k6, k99 = g.region_ids.index(6), g.region_ids.index(99)
    assert prod[k6] == prod[k99]
    true_centre = np.average(
        [regions.centroid[regions.index_of[6]], regions.centroid[regions.index_of[99]]], axis=0,
        weights=[regions.pixel_count[regions.index_of[6]], regions.pixel_count[regions.index_of[99]]])
    np.testing.assert_allclose(g.info["centres_m"][k6], true_centre, atol=1e-5)  # area weights: z^2 px
    np.testing.assert_allclose(g.info["centres_m"][k99], g.info["centres_m"][k6])
    assert g.info["spacing_m"] == pytest.approx(CAN_S, abs=0.001)


def test_a_top_between_the_products_does_not_cut_their_edges():
    """A small top in the gap between four rolls of a 2 x 4 pack (film, the rolls' gap seen as a
    disc) shortcuts the two edges across the middle, so the lattice rule drops them and the
    median cut then leaves it alone: the pack fell into two halves. With drop_interlopers the
    layer is linked again without it."""
    rolls = sb.pack(0.0, 0.0, 2, 4, 0.117, 0.05, 0.30)
    between = [sb.Disc(0.0, 0.0, 0.012, 0.30)]
    params = dict(link_distance_m=0.15, neighbour_rule="lattice", median_by_direction=True, tolerance_rel=0.05)
    out, _ = run(rolls + between, **params)
    assert sorted(len(g.region_ids) for g in out.groups) == [1, 4, 4]
    out, _ = run(rolls + between, drop_interlopers=True, **params)
    assert sorted(len(g.region_ids) for g in out.groups) == [1, 8]
    assert out.groups[0].info["spacing_m"] == pytest.approx(0.117, abs=0.002)
    out, _ = run(rolls + between, drop_interlopers=True, min_pack_products=3, **params)
    assert [len(g.region_ids) for g in out.groups] == [8]
    out, _ = run(rolls, drop_interlopers=True, **params)  # nothing between: the same one pack
    assert [len(g.region_ids) for g in out.groups] == [8]


def test_a_top_between_the_products_is_set_aside_even_when_it_isolates_them_all():
    """A 2 x 3 roll pack without one corner roll and a small top in the gap between the first
    two columns: every roll is linked to that top only, so the median cut leaves all of them
    alone. The top with the most candidate edges is set aside first, and the rolls link up."""
    rolls = sb.pack(0.0, 0.0, 2, 3, 0.117, 0.05, 0.30)[1:]  # no corner roll
    between = [sb.Disc(-0.0585, 0.0, 0.012, 0.30)]
    params = dict(link_distance_m=0.15, neighbour_rule="lattice", median_by_direction=True, tolerance_rel=0.05)
    out, _ = run(rolls + between, drop_interlopers=True, min_pack_products=3, **params)
    assert [len(g.region_ids) for g in out.groups] == [5]
    assert out.groups[0].info["spacing_m"] == pytest.approx(0.117, abs=0.002)


def test_depth_noise_on_the_tops_is_taken_out_along_their_rays():
    """A 3x4 pack far off the optical axis whose top centres carry 10 mm of depth error each (a
    consumer RGB-D sensor's correlated noise): along its ray a centre also moves 2 mm sideways,
    so the edges between columns come out up to 7 mm off the spacing and the median cut breaks
    the pack. With
    centres_on_plane every centre takes the plane's depth and the pack is whole again, with the
    true spacing; a precise capture is left as it is."""
    discs = sb.pack(0.55, 0.0, 3, 4, BOTTLE_S, 0.015, 0.30)
    scene = sb.Scene(discs=discs)
    cap = sb.render(scene, CAM)
    regions = Regions.from_labels(sb.label_image(scene, CAM), cap)
    c = regions.centroid
    column = np.round((c[:, 0] - c[:, 0].min()) / BOTTLE_S).astype(int)
    errors = np.where(column % 2 == 0, 0.010, -0.010)  # neighbouring columns err in opposite ways
    noisy = regions.with_stats(centroid=c * (1.0 + errors / c[:, 2])[:, None])  # along each ray
    params = dict(neighbour_rule="lattice", median_by_direction=True, tolerance_rel=0.05)  # as default.yaml
    plain = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params)).group(cap, noisy, tuple(noisy.ids.tolist()))
    assert len(plain.debug["nodes_dropped"]) == 0 and len(plain.debug["edges_cut"]) > 0
    assert len(plain.groups) >= 2 and all(len(g.region_ids) < 12 for g in plain.groups)
    fixed = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params, centres_on_plane=True))
    out = fixed.group(cap, noisy, tuple(noisy.ids.tolist()))
    assert len(out.groups) == 1 and len(out.groups[0].region_ids) == 12
    assert out.groups[0].info["spacing_m"] == pytest.approx(BOTTLE_S, abs=0.0015)
    precise = fixed.group(cap, regions, tuple(regions.ids.tolist()))
    np.testing.assert_array_equal(precise.debug["nodes"], regions.centroid.astype(np.float64))


def _gap_pieces(x: float, y: float, rows: int, cols: int, spacing: float, radius: float, height: float):
    """Small discs in the diamond gaps of a rows x cols lattice (film between four cans), 8 mm lower."""
    return [sb.Disc(x + (j - (cols - 2) / 2) * spacing, y + (i - (rows - 2) / 2) * spacing, radius, height - 0.008)
            for i in range(rows - 1) for j in range(cols - 1)]


@pytest.mark.parametrize("min_area_rel", [0.0, 0.35])
def test_pieces_between_cans_are_dropped_and_caps_beside_cans_kept(min_area_rel):
    """A 3x4 pack of 66 mm cans with film seen in its six diamond gaps (12 mm discs), and a 2x3
    pack of 30 mm bottle caps beside it at the same height (a quarter of a can lid's area)."""
    cans = sb.pack(-0.1, 0.0, 3, 4, CAN_S, 0.030, 0.30)
    film = _gap_pieces(-0.1, 0.0, 3, 4, CAN_S, 0.012, 0.30)
    caps = sb.pack(0.17, 0.0, 2, 3, 0.075, 0.015, 0.30)  # 5 cm from the cans
    out, regions = run(cans + film + caps, tolerance_rel=0.05, neighbour_rule="lattice", median_by_direction=True,
                       drop_interlopers=True, min_area_rel=min_area_rel)
    sizes = sorted(len(g.region_ids) for g in out.groups if len(g.region_ids) > 1)
    if min_area_rel == 0.0:
        assert sizes != [6, 12]  # the film pieces break the can lattice
    else:
        assert sizes == [6, 12]
        film_ids = set(int(r) for r in regions.ids[regions.area_m2 < 6e-4])
        assert len(film_ids) == 6 and film_ids <= set(int(r) for r in out.debug["nodes_dropped"])


def _two_heights() -> tuple[np.ndarray, np.ndarray]:
    """Twelve tops (6 x 2, 70 mm apart) and, 13 cm beyond them, twelve more 3 cm lower: two item
    types side by side. Normals point at the camera with 0.6 deg of noise."""
    xs = np.arange(6) * 0.07
    upper = [(x, y, 2.84) for x in xs for y in (0.0, 0.07)]
    lower = [(x, y, 2.87) for x in xs for y in (0.20, 0.26)]
    centres = np.array(upper + lower, dtype=np.float64)
    rng = np.random.default_rng(1)
    normals = np.tile([0.0, 0.0, -1.0], (len(centres), 1)) + rng.normal(0.0, 0.01, (len(centres), 3))
    return centres, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def test_a_plane_tilted_across_two_heights_is_no_layer():
    """Beyond the paper: a plane tilted by 8 deg passes within 15 mm of both item types and wins
    on inlier count; with layer_tilt_se_k it is tilted against its tops' own normals by far more
    than their spread allows, and the layer is the upper type alone, level."""
    centres, normals = _two_heights()
    normal, _, mask = plane_ransac(centres, normals, 0.015, 20.0, 100, np.random.default_rng(0))
    assert mask.all() and np.degrees(np.arccos(abs(normal[2]))) > 7.0
    normal, _, mask = plane_ransac(centres, normals, 0.015, 20.0, 100, np.random.default_rng(0),
                                   tilt_se_k=3.0, min_tilt_deg=4.0)
    assert mask[:12].all() and not mask[12:].any()
    assert np.degrees(np.arccos(abs(normal[2]))) < 0.5
    # tops whose own normals scatter (a noisy sensor) widen the bound: the tilted plane stays
    noisy = normals + np.random.default_rng(2).normal(0.0, 0.3, normals.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    _, _, mask = plane_ransac(centres, noisy, 0.015, 20.0, 100, np.random.default_rng(0),
                              tilt_se_k=3.0, min_tilt_deg=4.0)
    assert mask.all()


def test_layers_judged_against_the_scene_up_ignore_scattered_top_normals():
    """Beyond the paper: with ``layer_normal: scene_up`` a layer plane is judged against the
    floor's normal, not against tops whose own normals scatter (film, core walls): two packs 3 cm
    apart in height are two level layers, where their scattered normals let a plane tilted across
    both heights stand."""
    upper = sb.pack(0.0, -0.035, 2, 6, 0.07, 0.015, 0.33)
    lower = sb.pack(0.0, 0.165, 2, 6, 0.07, 0.015, 0.30)  # 13 cm beyond: linked
    scene = sb.Scene(discs=upper + lower)
    cap = sb.render(scene, CAM)
    regions = Regions.from_labels(sb.label_image(scene, CAM), cap)
    noisy = regions.normal + np.random.default_rng(2).normal(0.0, 0.3, regions.normal.shape)
    regions.normal[:] = noisy / np.linalg.norm(noisy, axis=1, keepdims=True)
    ids = tuple(int(r) for r in regions.ids)

    def tilts(**params):
        grouper = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(layer_tilt_se_k=3.0, **params), seed=0)
        out = grouper.group(cap, regions, ids)
        assert sorted(len(g.region_ids) for g in out.groups) == [12, 12]
        return [np.degrees(np.arccos(abs(g.info["plane_normal"][2]))) for g in out.groups]

    assert min(tilts(layer_normal="tops")) > 5.0  # one plane tilted across both packs
    assert max(tilts(layer_normal="scene_up")) < 1.0


def test_scene_up_is_the_area_weighted_normal_of_level_surfaces():
    tilted = np.array([0.0, np.sin(np.radians(5.0)), -np.cos(np.radians(5.0))])
    normals = np.array([tilted, [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [np.nan] * 3])
    up = scene_up(normals, np.array([3.0, 1.0, 100.0, 5.0]), 20.0)
    expected = 3.0 * tilted + np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(up, expected / np.linalg.norm(expected), atol=1e-9)
    # nothing level: the view axis
    np.testing.assert_allclose(scene_up(normals[2:3], np.ones(1), 20.0), [0.0, 0.0, -1.0])
    np.testing.assert_allclose(scene_up(np.zeros((0, 3)), np.zeros(0), 20.0), [0.0, 0.0, -1.0])


def test_layer_splits_reuse_unchanged_components_when_linked_again():
    """The packs of a component whose nodes and candidate edges did not change are reused from the
    layer's memo (the layer is linked again after a top is set aside); a changed component is cut
    afresh, and both equal a run without the memo."""
    s = 0.066
    pack = [(x * s, y * s) for x in range(3) for y in range(2)]
    xy = np.array(pack + [(px + 0.5, py) for px, py in pack] + [(0.5 + 3 * s + 0.02, 0.0)])  # A, B, a top beside B
    centres = np.c_[xy, np.full(len(xy), 2.5)]
    params = SurfaceGraphGrouper.Params(neighbour_rule="lattice", median_by_direction=True, row_gap_split=True)
    grouper = SurfaceGraphGrouper(params)
    up = np.array([0.0, 0.0, -1.0])
    pairs, lengths = link_pairs(centres, 0.15)

    def packs(nodes, memo):
        lp, ll = grouper._candidate_edges(nodes, pairs, lengths, centres, up)
        out = grouper._layer_splits(nodes, lp, ll, centres, up, 1000.0, memo)
        return sorted((sp.nodes.tolist(), sorted(map(tuple, lp[sp.edges].tolist())),
                       None if np.isnan(sp.median_m) else sp.median_m) for sp in out)  # NaN: no edges

    memo: dict = {}
    everything = np.arange(len(xy))
    first = packs(everything, memo)
    assert [len(n) for n, _, _ in first] == [6, 6, 1]  # the top beside B: 20 mm too far, no edge
    assert len(memo) == 3
    assert packs(everything, memo) == first and len(memo) == 3  # every component reused
    without = everything[everything != 5]  # one of A's tops set aside: only A's component changes,
    again = packs(without, memo)  # and B's reused packs must point at B's edges, which now come earlier
    assert again == packs(without, None)
    assert [len(n) for n, _, _ in again] == [5, 6, 1] and len(memo) == 4


@pytest.mark.parametrize("witness_grid", [(3, 4), (2, 3)])
def test_a_film_cut_that_halves_a_pack_of_the_scenes_pack_size_is_undone(monkeypatch, witness_grid):
    """Beyond the paper: three 3x4 packs stand apart, two more packs of ``witness_grid`` too; a
    (faked) film valley cuts the first 3x4 pack into two 3x2 halves. With 3x4 shown by the other
    two 3x4 packs and 3x2 by none, ``film_cut_lattice_veto`` makes it whole again; where other
    packs do show the halves' 2x3 lattice, the cut stands."""
    import plugins.surface_graph as sg

    calls = []

    def halve_first_pack(xy, *args):
        calls.append(len(xy))
        parts = np.zeros(len(xy), np.int64)
        if len(calls) == 1:  # only the first pack the rule looks at
            parts[xy[:, 0] > np.median(xy[:, 0])] = 1
        return parts

    monkeypatch.setattr(sg, "film_valley_split", halve_first_pack)
    cam = sb.camera(640, 480, fx=450.0)
    discs = []
    for x, y in ((-0.42, -0.2), (0.0, -0.2), (0.42, -0.2)):
        discs += sb.pack(x, y, 3, 4, BOTTLE_S, 0.015, 0.30)
    for x in (-0.25, 0.25):
        discs += sb.pack(x, 0.25, *witness_grid, BOTTLE_S, 0.015, 0.30)
    scene = sb.Scene(discs=discs)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    ids = tuple(int(r) for r in regions.ids)
    base = dict(film_valley_split=True, film_valley_min_part=3)
    cut = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**base)).group(cap, regions, ids)
    assert calls[0] == 12 and sum(len(g.region_ids) == 6 for g in cut.groups) == 2 + 2 * (witness_grid == (2, 3))
    calls.clear()
    vetoed = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**base, film_cut_lattice_veto=True,
                                                            lattice_min_support=2)).group(cap, regions, ids)
    sizes = sorted(len(g.region_ids) for g in vetoed.groups)
    if witness_grid == (3, 4):
        assert sizes == [12] * 5  # the halves made whole: five complete 3x4 packs
        group_of = {r: k for k, g in enumerate(vetoed.groups) for r in g.region_ids}
        # ... and the debug edges show the whole pack's edges kept, none cut inside a pack
        assert all(group_of.get(int(a)) != group_of.get(int(b)) for a, b in vetoed.debug["edges_cut"])
        assert len(vetoed.debug["edges_kept"]) > len(cut.debug["edges_kept"])
        for g in vetoed.groups:
            c = np.asarray(g.info["centres_m"])
            assert np.ptp(c[:, 0]) == pytest.approx(3 * BOTTLE_S, abs=0.005)
            assert np.ptp(c[:, 1]) == pytest.approx(2 * BOTTLE_S, abs=0.005)
    else:
        assert sizes == [6, 6, 6, 6, 12, 12]  # 2x3 is a pack size here: the cut stands
