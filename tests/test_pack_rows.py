"""Row-gap split (beyond the paper): packs side by side with a gap inside the median tolerance."""

from __future__ import annotations

import numpy as np
import scene_builder as sb

from framework.types import Regions
from plugins.pack_rows import best_bridge_cut, best_row_cut, lattice_angle, row_gap_split, rows_along
from plugins.surface_graph import SurfaceGraphGrouper, link_pairs

CAN_S = 0.066


def grid(x0: float, rows: int, cols: int, s: float, y0: float = 0.0) -> np.ndarray:
    """(rows*cols, 3) centres of a pack at 2.8 m, columns along x starting at x0."""
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([x0 + j.ravel() * s, y0 + i.ravel() * s, np.full(rows * cols, 2.8)], axis=1)


def lattice_edges(c: np.ndarray, s: float) -> np.ndarray:
    return link_pairs(c, 1.2 * s)[0]


def jitter(c: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    out = c.copy()
    out[:, :2] += np.random.default_rng(seed).normal(0.0, sigma, (len(c), 2))
    return out


UP = np.array([0.0, 0.0, -1.0])


def test_helpers():
    assert rows_along(np.array([0.0, 0.07, 0.001, 0.14]), 0.07).tolist() == [0, 1, 0, 2]
    v = np.array([[0.07, 0.0], [0.0, 0.07], [-0.07, 0.0]])
    rot = np.radians(12.0)
    r = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    assert abs(np.degrees(lattice_angle(v @ r.T)) % 90 - 12.0) < 1e-6


def test_two_packs_with_a_3mm_gap_are_cut_between_the_rows():
    a = grid(0.0, 3, 4, CAN_S)
    b = grid(4 * CAN_S + 0.003, 3, 4, CAN_S)  # +3 mm: 4.5 % of the spacing, inside a 5 % / 4 mm cut
    c = jitter(np.concatenate([a, b]), 0.0004, seed=1)
    pairs = lattice_edges(c, CAN_S)
    parts = row_gap_split(c, UP, pairs, min_gap_m=0.0015, z=4.0)
    assert sorted(np.bincount(parts).tolist()) == [12, 12]
    assert len(set(parts[:12])) == 1 and len(set(parts[12:])) == 1 and parts[0] != parts[12]


def test_three_packs_in_a_row_come_apart_and_a_rotated_lattice_too():
    blocks = [grid(k * (3 * CAN_S + 0.0035), 2, 3, CAN_S) for k in range(3)]
    c = np.concatenate(blocks)
    th = np.radians(27.0)
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    c = jitter(c @ rot.T, 0.0003, seed=2)
    pairs = lattice_edges(c, CAN_S)
    parts = row_gap_split(c, UP, pairs, min_gap_m=0.0015, z=4.0)
    assert [len(set(parts[k * 6:(k + 1) * 6])) for k in range(3)] == [1, 1, 1]
    assert len(set(parts.tolist())) == 3


def test_one_pack_with_noise_is_never_cut():
    for seed in range(20):
        c = jitter(grid(0.0, 4, 6, CAN_S), 0.0008, seed=seed)
        pairs = lattice_edges(c, CAN_S)
        assert row_gap_split(c, UP, pairs, min_gap_m=0.0015, z=4.0).max() == 0, seed


def test_one_long_edge_or_a_gap_below_the_minimum_is_no_cut():
    c = grid(0.0, 3, 6, CAN_S)
    c[[3, 9], 0] += 0.004  # column 3 of rows 0 and 1 moved: two long, two short edges
    pairs = lattice_edges(c, CAN_S)
    assert best_row_cut(c[:, :2], pairs, 0.0015, 4.0, 2) is None
    near = np.concatenate([grid(0.0, 3, 3, CAN_S), grid(3 * CAN_S + 0.0025, 3, 3, CAN_S)])
    pairs = lattice_edges(near, CAN_S)
    assert best_row_cut(near[:, :2], pairs, 0.003, 4.0, 2) is None  # 2.5 mm < 3 mm
    side = best_row_cut(near[:, :2], pairs, 0.0015, 4.0, 2)
    assert side is not None and side.tolist() == [False] * 9 + [True] * 9


def test_two_packs_misaligned_by_10mm_are_cut_by_the_sideways_shift():
    a = grid(0.0, 3, 3, CAN_S)
    b = grid(3 * CAN_S, 3, 3, CAN_S, y0=0.010)  # no gap, shifted 10 mm along the boundary
    c = jitter(np.concatenate([a, b]), 0.0004, seed=3)
    pairs = lattice_edges(c, CAN_S)
    lengths = np.linalg.norm(c[pairs[:, 1]] - c[pairs[:, 0]], axis=1)
    assert lengths.max() - CAN_S < 0.004  # every edge passes the median cut's 4 mm floor
    assert best_row_cut(c[:, :2], pairs, 0.003, 4.0, 2, min_shift_m=0.012) is None
    side = best_row_cut(c[:, :2], pairs, 0.003, 4.0, 2, min_shift_m=0.005)
    assert side is not None and side.tolist() == [False] * 9 + [True] * 9



def test_two_packs_touching_through_one_pair_of_products_are_cut_at_the_bridge():
    """Pack b stands 1 mm beside pack a but 20 mm higher: only a's top-right and b's
    bottom-left product are neighbours (an edge 4 % longer, inside the median cut), rows do not
    run through both packs, and the one edge between them is turned 17 deg off the lattice."""
    a = grid(0.0, 2, 3, CAN_S)
    b = grid(3 * CAN_S + 0.001, 2, 3, CAN_S, y0=CAN_S + 0.020)
    c = jitter(np.concatenate([a, b]), 0.0004, seed=4)
    pairs = lattice_edges(c, CAN_S)
    across = [(i, j) for i, j in pairs.tolist() if (i < 6) != (j < 6)]
    assert len(across) == 1  # one bridge, inside the 4 mm floor of the median cut
    assert np.linalg.norm(c[across[0][1]] - c[across[0][0]]) - CAN_S < 0.004
    assert row_gap_split(c, UP, pairs, 0.003, 4.0, min_shift_m=0.005).max() == 0  # rows see nothing
    parts = row_gap_split(c, UP, pairs, 0.003, 4.0, min_shift_m=0.005, bridges=True)
    assert parts[:6].tolist() == [parts[0]] * 6 and parts[6:].tolist() == [parts[6]] * 6 and parts[0] != parts[6]
    # a part smaller than bridge_min_part is never cut off
    assert best_bridge_cut(c[:, :2], pairs, 0.003, 4.0, 7, 0.005) is None


def test_a_pack_missing_products_is_never_cut_at_its_bridges():
    """A 4 x 3 pack without three of its middle row's products is a tree (every edge a bridge,
    most with two or more products each side); centroid noise of 1 mm never makes a bridge look
    like a gap or a shift."""
    import networkx as nx

    for seed in range(20):
        c = jitter(np.delete(grid(0.0, 3, 4, CAN_S), [5, 6, 7], axis=0), 0.001, seed=seed)
        pairs = lattice_edges(c, CAN_S)
        assert len(list(nx.bridges(nx.Graph(pairs.tolist())))) == len(pairs) == 8
        assert best_bridge_cut(c[:, :2], pairs, 0.003, 4.0, 2, 0.005) is None, seed
        assert row_gap_split(c, UP, pairs, 0.003, 4.0, min_shift_m=0.005, bridges=True).max() == 0, seed

def test_surface_graph_splits_rendered_packs_only_with_the_rule():
    cam = sb.camera(480, 320, fx=500.0)
    a = sb.pack(-2 * CAN_S - 0.00175, 0.0, 3, 4, CAN_S, 0.015, 0.30)
    b = sb.pack(2 * CAN_S + 0.00175, 0.0, 3, 4, CAN_S, 0.015, 0.30)  # a 3.5 mm gap: < the 4 mm floor
    scene = sb.Scene(discs=a + b)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    ids = tuple(int(r) for r in regions.ids)
    params = {"tolerance_rel": 0.05, "neighbour_rule": "lattice", "median_by_direction": True}
    plain = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params)).group(cap, regions, ids)
    assert [len(g.region_ids) for g in plain.groups] == [24]  # the paper's failure
    rows = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params, row_gap_split=True)).group(cap, regions, ids)
    assert [g.region_ids for g in rows.groups] == [tuple(range(1, 13)), tuple(range(13, 25))]
    assert len(rows.debug["edges_cut"]) == 3  # the three edges across the gap


def _two_packs_3_5mm_apart(fx: float):
    cam = sb.camera(int(480 * fx / 500.0), int(320 * fx / 500.0), fx=fx)
    a = sb.pack(-2 * CAN_S - 0.00175, 0.0, 3, 4, CAN_S, 0.015, 0.30)
    b = sb.pack(2 * CAN_S + 0.00175, 0.0, 3, 4, CAN_S, 0.015, 0.30)
    scene = sb.Scene(discs=a + b)
    cap = sb.render(scene, cam)
    regions = Regions.from_labels(sb.label_image(scene, cam), cap)
    return cap, regions, tuple(int(r) for r in regions.ids)


def test_row_gap_floor_in_pixels_holds_a_sub_pixel_gap_at_coarse_pixels_only():
    """``row_gap_min_px: 2``: at 5 mm pixels (fx 500 at 2.5 m) a 3.5 mm gap is 0.7 px, no evidence
    against the row-sharing biases of centroids a few pixels across, so the packs are not cut; at
    1.25 mm pixels (fx 2000) the floor is 2.5 mm and the same gap is cut."""
    params = {"tolerance_rel": 0.05, "neighbour_rule": "lattice", "median_by_direction": True,
              "row_gap_split": True, "row_gap_min_px": 2.0}
    grouper = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(**params))
    coarse = grouper.group(*_two_packs_3_5mm_apart(500.0))
    assert [len(g.region_ids) for g in coarse.groups] == [24]
    fine = grouper.group(*_two_packs_3_5mm_apart(2000.0))
    assert sorted(len(g.region_ids) for g in fine.groups) == [12, 12]


def test_edge_noise_is_zero_on_a_lattice_and_measures_jitter():
    from framework.robust import MAD_TO_SIGMA
    from plugins.pack_rows import edge_noise

    c = grid(0.0, 3, 4, CAN_S)
    assert np.allclose(edge_noise(c, UP, lattice_edges(c, CAN_S)), 0.0, atol=1e-12)
    devs = [edge_noise(j, UP, lattice_edges(j, CAN_S))
            for j in (jitter(grid(0.0, 6, 8, CAN_S), 0.003, seed) for seed in range(4))]
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(np.concatenate(devs))))
    assert 0.003 * np.sqrt(2) * 0.8 < sigma < 0.003 * np.sqrt(2) * 1.2  # an edge: two centres' jitter


def test_a_small_pack_whose_few_edges_agree_by_chance_is_cut_only_with_its_own_noise():
    """A 2 x 4 pack under 3 mm centre jitter: its three 'other' edges happen to agree to a
    millimetre while the two crossing the middle are shifted 6 mm sideways, which its own
    noise (MAD of three values) calls a misalignment of two packs. With the noise floor of all
    the packs linked with it pooled (4 mm per edge) it stays one pack."""
    c = grid(0.0, 2, 4, CAN_S)
    c[[2, 3, 6, 7], 1] += 0.006  # the right half shifted 6 mm along the boundary
    pairs = lattice_edges(c, CAN_S)
    assert row_gap_split(c, UP, pairs, 0.005, 4.0, min_shift_m=0.005).max() == 1  # cut, fixed floor
    assert row_gap_split(c, UP, pairs, 0.005, 4.0, min_shift_m=0.005, min_sigma_m=0.004).max() == 0


def test_split_rows_pools_the_noise_of_the_packs_it_is_given():
    """The small pack of the test above beside three large 6 x 8 packs with the same 3 mm jitter, as
    the median cut leaves one component's packs: pooled, their edges set the floor and the small
    pack is not cut; without pooling it is."""
    from plugins.surface_graph import PackSplit

    small = grid(0.0, 2, 4, CAN_S)
    small[[2, 3, 6, 7], 1] += 0.006
    big = [jitter(grid(1.0 + 0.6 * k, 6, 8, CAN_S), 0.003, seed=k) for k in range(3)]
    centres = np.concatenate([small, *big])
    pairs = lattice_edges(centres, CAN_S)
    comp = np.concatenate([[0] * 8] + [[k + 1] * 48 for k in range(3)])
    splits = [PackSplit(np.flatnonzero(comp == k), np.flatnonzero(comp[pairs[:, 0]] == k), CAN_S, 0.004)
              for k in range(4)]

    def parts(pooled: bool) -> int:
        g = SurfaceGraphGrouper(SurfaceGraphGrouper.Params(row_gap_split=True, row_gap_min_m=0.005,
                                                           row_shift_min_m=0.005, row_gap_pooled_noise=pooled))
        out = g.split_rows(splits, centres, pairs, UP)
        return sum(1 for s in out if set(s.nodes.tolist()) <= set(range(8)))

    assert parts(False) == 2 and parts(True) == 1
