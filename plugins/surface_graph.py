"""Grouper ``surface_graph``: product tops -> shrink-wrapped packs (seed paper, section 3.1).

Units: metres; frame: the camera frame (OpenCV: x right, y down, z forward). A node is one
product top (a region labelled e.g. ``product_top``) at its 3D centroid ``regions.centroid``.

Steps, per call:

1. **Link graph.** Nodes closer than ``link_distance_m`` (centre to centre) are joined.
2. **Layers (film noise).** Per connected component, a seeded RANSAC plane through the node
   centres; hypotheses are random triples plus, for every node, the plane through its centre
   with its own region normal (so 1- and 2-node components and single rows still get a plane).
   A hypothesis counts only when its normal agrees within ``max_layer_tilt_deg`` with the mean
   region normal of its inliers (product tops are flat and face the plane they lie in). Nodes
   farther than ``plane_tolerance_m`` from the best plane are set aside; among them, a further
   plane (a pack on another level within link distance) is accepted when it holds at least
   ``min_layer_products`` tops, the rest are dropped as film noise. The first layer of every
   component is always kept, so a lone product stays a candidate item.
3. **Near-neighbour edges (diagonals, mixed products).** Inside a layer, an edge is a candidate
   only when its length is at most ``neighbour_factor`` times the nearest-neighbour distance of
   *both* endpoints: on a square grid the diagonals (sqrt(2) = 1.41 x spacing) drop out and only
   the 4-neighbours remain; on a staggered (hexagonal) layout all 6 neighbours stay. Products of
   different spacing keep only their own neighbours, and a gap between packs wider than
   ``(neighbour_factor - 1)`` x spacing already separates them here. Beyond the paper,
   ``neighbour_rule: lattice`` first drops the edges a third top shortcuts (diagonals) and
   applies the nearest-neighbour rule per edge direction, so rectangular products (two spacings)
   keep both sides.
4. **Median cut (the paper's edge homogeneity).** Per connected component of the candidate
   graph (not globally, so cans at 66 mm and bottles at 80 mm in one scene each keep their own
   spacing), edges whose length differs from the component's median by more than
   ``max(tolerance_floor_m, tolerance_rel x median)`` are cut. When a cut disconnects the
   component, each part is cut again around its own median, until stable
   (:meth:`SurfaceGraphGrouper.split_component` is the hook for further splitting rules,
   e.g. packs pressed together exactly aligned, which this method cannot separate). With
   ``median_by_direction``, a direction whose edges have another median spacing than the
   component (rectangular products) is cut around its own median.
5. **Packs.** The remaining components with at least ``min_pack_products`` tops.

Beyond the paper (each a param, see ``depal plugins``): ``centres_on_plane`` moves each top
centre along its camera ray to its layer's plane after step 2, when the layer's tops scatter
about the plane by more than ``centres_noise_m`` (a noisy sensor); ``fragment_max_rel`` merges, per layer,
tops much closer than the spacing into one product (pieces of a speckled lid), before step 3;
``row_gap_split`` cuts a pack between lattice rows whose crossing edges are all longer or all
shifted sideways (:mod:`plugins.pack_rows`), after step 4, and with ``bridge_split`` also at a
lone bridge edge shifted or lengthened the same way; ``drop_interlopers`` sets aside a top the
median cut left alone among candidate edges to two or more tops and links the layer again;
``film_valley_split`` then cuts a pack along a lattice line where the film seen between its
products dips (two packs pressed together, :mod:`plugins.film_valleys`); ``layer_normal:
scene_up`` judges the layer planes of step 2 against the floor's normal; ``lattice_prior`` splits
a pack whose lattice is a whole multiple of the lattice other packs show, last (with
``lattice_outnumbered`` also a pack size other packs show, where more packs show the smaller
lattice and the film confirms the joint).

Each :class:`Group` carries ``info``: ``spacing_m`` (median centre spacing of its kept edges;
for a pack without edges, the median spacing of its layer, else the top's equivalent
diameter from its pixel footprint), ``spacing_source`` (``edges`` | ``layer`` | ``top_diameter``), ``centres_m``
(K, 3) node centres in ``region_ids`` order, ``product_index`` (K,) the product each region
is part of (0..P-1; several regions share one with ``fragment_max_rel``), ``plane_normal``
(3,) of its layer (towards the camera). ``Grouping.debug`` holds ``nodes`` (N, 3) and
``node_ids`` (N,) of every input top,
``nodes_dropped`` (region ids set aside as off-plane), ``edges_kept`` / ``edges_cut`` /
``edges_pruned`` ((E, 2) region-id pairs: final pack edges, edges cut by the median rule,
link edges that were never candidates), and ``median_m`` / ``tolerance_m`` ((G,) per group,
the median and tolerance of the last cut that produced it; NaN for a group without edges).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import networkx as nx
import numpy as np
from pydantic import Field

from framework.geometry import scene_up
from framework.hookspecs import hookimpl
from framework.registry import StageRegistry
from framework.robust import MAD_TO_SIGMA, sigma_about_zero
from framework.stages import GROUPER, Stage, StageParams
from framework.types import Capture, Group, Grouping, Regions
from plugins.film_valleys import MIN_BINS, film_valley_split, joint_drops, off_products
from plugins.pack_rows import MIN_EDGE_SIGMA_M, edge_noise, plane_axes, row_gap_split

_MAJOR_FAMILY = 0.2
"""A direction family needs this fraction of a component's edges for its own median;
a few odd-direction edges (e.g. one diagonal link between misaligned packs) use the common one."""
_MIN_FAMILY_EDGES = 2
"""... and at least this many edges (a 2 x 2 pack of rectangular products has two per direction;
with fewer than three, they must not share a top)."""
_MAX_INTERLOPERS = 8
"""Most tops ``drop_interlopers`` sets aside in one layer (each costs one more linking pass)."""
_POOL_MIN_EDGES = 6
"""Fewest edges over a component's packs for their pooled noise to count (``row_gap_pooled_noise``)."""


# -- numeric helpers ---------------------------------------------------------------------------
def link_pairs(centres: np.ndarray, max_length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """All node pairs closer than ``max_length_m``.

    Parameters
    ----------
    centres : (N, 3) float64 node centres, metres.
    max_length_m : link distance, metres.

    Returns
    -------
    pairs : (E, 2) int64 node indices with ``i < j``, sorted.
    lengths : (E,) float64 centre-to-centre distances, metres.
    """
    n = len(centres)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    diff = centres[:, None, :] - centres[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    i, j = np.triu_indices(n, k=1)
    keep = dist[i, j] <= max_length_m
    pairs = np.stack([i[keep], j[keep]], axis=1).astype(np.int64)
    return pairs, dist[i, j][keep]


def plane_ransac(centres: np.ndarray, normals: np.ndarray, tolerance_m: float, max_tilt_deg: float,
                 iterations: int, rng: np.random.Generator, tilt_se_k: float = 0.0,
                 min_tilt_deg: float = 0.0) -> tuple[np.ndarray, float, np.ndarray]:
    """Best plane through node centres by inlier count.

    Hypotheses: ``iterations`` random non-collinear triples, plus one plane per node through
    its centre with its own normal. A hypothesis is valid only when its normal is within
    ``max_tilt_deg`` of the mean normal of its inliers (sign ignored; nodes with NaN normals
    do not vote) and, with ``tilt_se_k`` > 0, within ``min_tilt_deg`` or ``tilt_se_k`` standard
    errors of that mean direction (the inliers' angular spread over the square root of their
    number): a plane running across tops at two heights is tilted against all of them. Ties on
    the count go to the smaller summed residual, then the plane nearer
    the camera. The winner is refined by least squares on its inliers when they span a plane.

    Parameters
    ----------
    centres : (N, 3) float64, metres. N >= 1.
    normals : (N, 3) float64 unit region normals (NaN allowed).
    tolerance_m : inlier distance, metres.
    max_tilt_deg : allowed angle between plane normal and the inliers' mean normal, degrees.
    iterations : number of random triples.
    rng : seeded generator.

    Returns
    -------
    normal : (3,) unit normal towards the camera (``normal . centre < 0``).
    offset : plane offset ``d`` in ``normal . x + d = 0``, metres.
    inliers : (N,) bool.
    """
    n = len(centres)
    finite = np.isfinite(normals).all(axis=1)
    hyp_n = [normals[finite]]
    hyp_p = [centres[finite]]
    if n >= 3 and iterations > 0:
        tri = np.argpartition(rng.random((iterations, n)), 2, axis=1)[:, :3]
        a, b, c = centres[tri[:, 0]], centres[tri[:, 1]], centres[tri[:, 2]]
        cr = np.cross(b - a, c - a)
        norm = np.linalg.norm(cr, axis=1)
        ok = norm > 1e-9
        hyp_n.append(cr[ok] / norm[ok, None])
        hyp_p.append(a[ok])
    hn = np.concatenate(hyp_n)
    hp = np.concatenate(hyp_p)
    if len(hn) == 0:  # no normals, no triples (1-2 nodes without normals): the view direction
        hn = np.array([[0.0, 0.0, -1.0]])
        hp = centres[:1]
    hd = -np.einsum("hk,hk->h", hn, hp)
    resid = np.abs(hn @ centres.T + hd[:, None])  # (H, N)
    inl = resid <= tolerance_m
    nrm = np.where(finite[:, None], normals, 0.0)
    mean_n = inl.astype(np.float64) @ nrm  # (H, 3) summed inlier normals
    mlen = np.linalg.norm(mean_n, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(np.einsum("hk,hk->h", hn, mean_n)) / mlen
    tilt_ok = (mlen == 0) | (cos >= np.cos(np.radians(max_tilt_deg)))
    if tilt_se_k > 0:
        voters = (inl & finite[None, :]).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            resultant = np.clip(mlen / np.maximum(voters, 1), 1e-12, 1.0)  # mean resultant length
            se = np.sqrt(-2.0 * np.log(resultant)) / np.sqrt(np.maximum(voters, 1))  # radians
            tilt = np.arccos(np.clip(cos, -1.0, 1.0))
        tilt_ok &= (mlen == 0) | (tilt <= np.maximum(np.radians(min_tilt_deg), tilt_se_k * se))
    count = np.where(tilt_ok, inl.sum(axis=1), -1)
    cost = np.where(inl, resid, 0.0).sum(axis=1)
    # nearer the camera: smaller mean depth of the inliers along the view axis
    depth = np.where(inl, centres[None, :, 2], 0.0).sum(axis=1) / np.maximum(inl.sum(axis=1), 1)
    best = np.lexsort((depth, cost, -count))[0]
    normal, offset, mask = hn[best], float(hd[best]), inl[best]
    if mask.sum() >= 3:
        pts = centres[mask]
        mu = pts.mean(axis=0)
        _, s, vt = np.linalg.svd(pts - mu, full_matrices=False)
        if s.size == 3 and s[1] > 10 * max(s[2], tolerance_m * 1e-3):
            normal = vt[2]
            offset = float(-normal @ mu)
            mask = np.abs(centres @ normal + offset) <= tolerance_m
    if normal @ centres[mask].mean(axis=0) > 0:
        normal, offset = -normal, -offset
    return normal, offset, mask


def near_neighbour_mask(n_nodes: int, pairs: np.ndarray, lengths: np.ndarray, factor: float) -> np.ndarray:
    """Edges no longer than ``factor`` x the nearest-neighbour distance of both endpoints.

    Parameters
    ----------
    n_nodes : number of nodes N.
    pairs : (E, 2) node indices.
    lengths : (E,) edge lengths, metres.
    factor : >= 1.

    Returns
    -------
    (E,) bool.
    """
    if len(pairs) == 0:
        return np.zeros(0, dtype=bool)
    nn = nearest_distances(n_nodes, pairs, lengths)
    return lengths <= factor * np.minimum(nn[pairs[:, 0]], nn[pairs[:, 1]])


def nearest_distances(n_nodes: int, pairs: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(N,) each node's shortest edge length (inf for a node without edges), metres."""
    nn = np.full(n_nodes, np.inf)
    np.minimum.at(nn, pairs[:, 0], lengths)
    np.minimum.at(nn, pairs[:, 1], lengths)
    return nn


def lattice_neighbour_mask(centres: np.ndarray, pairs: np.ndarray, lengths: np.ndarray, beta: float) -> np.ndarray:
    """Edges that no third node shortcuts: edge ``ij`` is dropped when some node ``k`` is closer
    than ``|ij| / beta`` to both ``i`` and ``j`` (a relative-neighbourhood graph with a margin).

    On a lattice this drops the diagonals (a corner node is 1/sqrt(2) of a square's diagonal
    from both ends) and keeps both sides of rectangular products (aspect below ~1.7 at
    ``beta`` 1.15), which a nearest-neighbour rule would prune; the sides of a hexagonal
    layout stay, since noise seldom makes one side ``beta`` times longer than the others.

    Parameters
    ----------
    centres : (N, 3) node centres, metres.
    pairs : (E, 2) node indices.
    lengths : (E,) edge lengths, metres.
    beta : >= 1 margin.

    Returns
    -------
    (E,) bool.
    """
    if len(pairs) == 0:
        return np.zeros(0, dtype=bool)
    nodes = np.unique(pairs)
    local = np.searchsorted(nodes, pairs)
    c = centres[nodes]
    diff = c[:, None, :] - c[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    far = np.maximum(dist[local[:, 0]], dist[local[:, 1]])  # (E, n): max distance of k to the ends
    far[np.arange(len(pairs)), local[:, 0]] = np.inf
    far[np.arange(len(pairs)), local[:, 1]] = np.inf
    return ~(far < (lengths / beta)[:, None]).any(axis=1)


def direction_families(vectors: np.ndarray, normal: np.ndarray, tol_deg: float) -> np.ndarray:
    """Label edges by direction in their layer's plane (modulo 180 deg): directions within
    ``tol_deg`` of their neighbours in angle order share a family (a lattice has 2 or 3).

    Parameters
    ----------
    vectors : (E, 3) edge vectors, metres.
    normal : (3,) unit plane normal.
    tol_deg : largest angular gap inside a family.

    Returns
    -------
    (E,) int64 family index per edge.
    """
    e = len(vectors)
    if e == 0:
        return np.zeros(0, dtype=np.int64)
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ax = np.cross(normal, ref)
    ax /= np.linalg.norm(ax)
    ay = np.cross(normal, ax)
    ang = np.degrees(np.arctan2(vectors @ ay, vectors @ ax)) % 180.0
    order = np.argsort(ang)
    sorted_ang = ang[order]
    gaps = np.diff(np.concatenate([sorted_ang, [sorted_ang[0] + 180.0]]))
    if not (gaps > tol_deg).any():
        return np.zeros(e, dtype=np.int64)
    start = int(np.argmax(gaps > tol_deg)) + 1  # the first direction after a wide gap
    rolled = np.roll(np.arange(e), -start)
    fam_sorted = np.concatenate([[0], np.cumsum(gaps[rolled[:-1]] > tol_deg)])
    families = np.empty(e, dtype=np.int64)
    families[order[rolled]] = fam_sorted
    return families


def components(nodes: np.ndarray, pairs: np.ndarray) -> list[np.ndarray]:
    """Connected components of the graph (nodes, pairs), each a sorted array, ordered by
    their smallest node."""
    g = nx.Graph()
    g.add_nodes_from(nodes.tolist())
    g.add_edges_from(pairs.tolist())
    comps = [np.array(sorted(c), dtype=np.int64) for c in nx.connected_components(g)]
    return sorted(comps, key=lambda c: int(c[0]))


@dataclass(frozen=True)
class PackSplit:
    """One component after the median cut: its nodes, kept edge indices (into the layer's
    candidate edges), and the median and tolerance of the cut that produced it."""

    nodes: np.ndarray
    edges: np.ndarray
    median_m: float
    tolerance_m: float


def local_pairs(split: PackSplit, n_nodes: int, pairs: np.ndarray) -> np.ndarray:
    """(E, 2) ``split``'s kept edges (``pairs[split.edges]``, of a layer with ``n_nodes`` nodes)
    as indices into ``split.nodes``."""
    local = np.full(n_nodes, -1, dtype=np.int64)
    local[split.nodes] = np.arange(len(split.nodes))
    return local[pairs[split.edges]]


def split_by_parts(split: PackSplit, parts: np.ndarray, edge_nodes: np.ndarray) -> list[PackSplit]:
    """``split`` cut into its parts: ``parts`` (K,) part label 0..P-1 per node of ``split.nodes``,
    ``edge_nodes`` (E, 2) the local node indices of ``split.edges``; an edge is kept by the part
    holding both its ends. Unchanged (``[split]``) when every node is in part 0."""
    if parts.max() == 0:
        return [split]
    e_part = parts[edge_nodes]
    out = []
    for k in range(int(parts.max()) + 1):
        keep = (e_part[:, 0] == k) & (e_part[:, 1] == k)
        out.append(PackSplit(split.nodes[parts == k], split.edges[keep], split.median_m, split.tolerance_m))
    return out


class SurfaceGraphGrouper(Stage):
    """Surface graph of product tops; packs = components of homogeneous centre spacing."""

    kind = GROUPER
    name = "surface_graph"

    class Params(StageParams):
        link_distance_m: float = Field(default=0.15, gt=0.0, le=2.0)
        """Tops closer than this (centre to centre) are linked; above the largest product spacing."""
        plane_tolerance_m: float = Field(default=0.015, gt=0.0, le=0.5)
        """Tops farther than this from their layer's plane are set aside as film noise."""
        max_layer_tilt_deg: float = Field(default=20.0, gt=0.0, le=90.0)
        """A layer plane must agree with its tops' own mean normal within this angle."""
        layer_tilt_se_k: float = Field(default=0.0, ge=0.0, le=100.0)
        """Beyond the paper, 0 = off: ... and within ``layer_tilt_min_deg`` or this many standard
        errors of that mean normal (its tops' angular spread over the square root of their number),
        so a plane laid across two item types at different heights, tilted against all their tops,
        is no layer; a noisy sensor's spread widens the bound."""
        layer_tilt_min_deg: float = Field(default=4.0, ge=0.0, le=90.0)
        """``layer_tilt_se_k``: the bound is never below this angle."""
        film_valley_split: bool = False
        """Beyond the paper: cut a pack along a lattice line where the film seen between its products
        lies lower than along the lines beside it (film wraps down into the joint of two packs
        pressed together; :mod:`plugins.film_valleys`), ``lattice_min_side`` rows each side."""
        film_valley_min_drop_m: float = Field(default=0.0035, gt=0.0, le=0.1)
        """``film_valley_split``: median depth of the valley below the mean of the lines beside it."""
        film_valley_noise_k: float = Field(default=3.0, ge=0.0, le=100.0)
        """``film_valley_split``: ... and at least this many times the tops' own depth noise about
        their plane (robust sigma), so a noisy sensor's scatter is no valley."""
        film_valley_min_part: int = Field(default=6, ge=1)
        """``film_valley_split``: products each part needs (a valley in the middle of one small pack,
        where its film sags, cuts nothing)."""
        film_max_depth_m: float = Field(default=0.08, gt=0.0, le=1.0)
        """``film_valley_split``: points more than this below the tops are no film (the floor)."""
        film_min_depth_m: float = Field(default=0.003, ge=0.0, le=0.1)
        """``film_valley_split``: points less than this below the tops are product tops, not film."""
        layer_normal: Literal["tops", "scene_up"] = "tops"
        """What a layer plane is judged against: ``tops`` (the paper) each top's own region normal;
        beyond the paper, ``scene_up`` the scene's up direction (the area-weighted normal of all
        level regions, :func:`framework.geometry.scene_up`) for every top, so a layer must lie
        level with the floor (within ``layer_tilt_min_deg`` when ``layer_tilt_se_k`` > 0) however
        much film and core walls scatter the tops' own normals."""
        up_max_tilt_deg: float = Field(default=20.0, gt=0.0, le=90.0)
        """``scene_up``: regions within this angle of the view axis vote for the up direction."""
        min_layer_products: int = Field(default=4, ge=1)
        """Tops needed for a second plane (another level) inside one linked component."""
        ransac_iterations: int = Field(default=100, ge=0, le=100000)
        """Random triples tried per layer (plus one hypothesis per top from its own normal)."""
        neighbour_factor: float = Field(default=1.2, ge=1.0, le=3.0)
        """Candidate edge: at most this times both endpoints' nearest-neighbour distance
        (below sqrt(2), so grid diagonals are not edges)."""
        neighbour_rule: Literal["nearest", "lattice"] = "nearest"
        """Candidate edges: ``nearest`` keeps edges within ``neighbour_factor`` of both ends'
        nearest-neighbour distance; ``lattice`` (beyond the paper) drops edges that a third top
        shortcuts (:func:`lattice_neighbour_mask`), so rectangular products keep both sides."""
        lattice_beta: float = Field(default=1.15, ge=1.0, le=2.0)
        """Margin of the ``lattice`` rule: ``k`` shortcuts ``ij`` when closer than ``|ij| / beta`` to both."""
        median_by_direction: bool = False
        """Beyond the paper: when the edges of one direction have a median spacing that differs
        from the component's by more than the tolerance (rectangular products have two
        spacings), the median cut compares each edge with its own direction's median."""
        direction_tol_deg: float = Field(default=20.0, gt=0.0, le=60.0)
        """Edge directions closer than this (in the layer plane) form one family."""
        tolerance_rel: float = Field(default=0.1, ge=0.0, le=1.0)
        """Median cut: allowed deviation from the component's median spacing, as a fraction."""
        tolerance_floor_m: float = Field(default=0.004, ge=0.0, le=0.5)
        """Median cut: the allowed deviation is never below this (centroid measurement noise)."""
        min_pack_products: int = Field(default=1, ge=1)
        """Packs with fewer tops are dropped; 1 keeps a lone product as a pickable item."""
        lattice_prior: bool = False
        """Beyond the paper: same-type packs in one scene share a lattice (e.g. 3 x 2). A pack
        whose complete lattice is a whole multiple of the lattice that the other packs of its
        spacing show (e.g. 3 x 4 = two 3 x 2) is split into those packs: packs pressed together
        without a gap, which the centre spacing alone cannot tell apart."""
        lattice_outnumbered: bool = False
        """Beyond the paper: ... and also a pack whose lattice other packs show (a pack size, else)
        when a lattice that tiles it is shown by more packs still (two of the common 3 x 2 packs
        pressed together twice in one layer show a 6 x 2 twice), if the film confirms the joints:
        seen along them (in two bins of a joint at least) and, in the median over the joints,
        ``lattice_outnumbered_drop_m`` or more (and no less than the tops' own depth noise) below
        the lines one row to either side."""
        lattice_outnumbered_drop_m: float = Field(default=0.0015, ge=0.0, le=0.1)
        """Film drop along the joints that ``lattice_outnumbered`` asks for, metres: the lattice
        names the lines, so less than the ``film_valley_min_drop_m`` that finds a joint alone."""
        lattice_partial: bool = False
        """Beyond the paper: a pack whose lattice has empty sites (tops hidden under an item
        standing on it or missed, packs merged in an L) is cut into blocks of a lattice that
        other packs show (more often than its own extent, if any shows that), tiled from its
        corner, where the film confirms the blocks' joints as for ``lattice_outnumbered``: each
        complete block becomes a pack, the tops of the incomplete blocks stay one group (which
        the pose stage refuses as covered where an item stands on it)."""
        lattice_film_veto: bool = False
        """Beyond the paper: ... but not where the film seen between the products along the
        joints the split proposes lies, in the median, no lower than along the lines one row to
        either side (two packs' films wrap down into their joint; one pack's taut film is highest
        over its middle). Where no film is seen along the joints the prior stands."""
        centres_on_plane: bool = False
        """Beyond the paper: after a layer's plane is fitted, each top's centre keeps its camera
        ray but takes the plane's depth, so depth noise (1% of the range on consumer RGB-D) does
        not lengthen or shorten the edges the median cut compares."""
        centres_noise_m: float = Field(default=0.003, ge=0.0, le=0.1)
        """... only in a layer whose top heights scatter about its plane by more than this (robust
        standard deviation, metres): a precise sensor's real height steps (a can's lid inside its
        rim) stay, a noisy sensor's depth errors go."""
        film_cut_lattice_veto: bool = False
        """Beyond the paper: a film-valley cut (``film_valley_split``) is undone when the pack it
        cut has a complete lattice that ``lattice_min_support`` other packs of its spacing show,
        while no other pack shows the lattice of any of its parts: the cut halved a pack of the
        scene's pack size along a crease of its own film, as the lattice prior would see it."""
        lattice_min_support: int = Field(default=1, ge=1)
        """Packs that must show a lattice before it is used to split others (``lattice_prior``)."""
        lattice_min_side: int = Field(default=1, ge=1, le=10)
        """Products along the shorter side of a lattice before it is used to split others
        (``lattice_prior``): 2 keeps a single row (a pack seen only in part, a fragment) from
        cutting complete packs into rows."""
        fragment_max_rel: float = Field(default=0.0, ge=0.0, lt=1.0)
        """Beyond the paper, 0 = off: tops of one layer closer than this fraction of the layer's
        median nearest-neighbour spacing are pieces of one product top (a speckled lid segmented
        in parts; two products cannot overlap): they become one node at their area-weighted
        centre, and the pack keeps all their regions."""
        row_gap_split: bool = False
        """Beyond the paper: cut a pack between two lattice rows whose crossing edges are all
        longer than its other edges, or all shifted sideways (packs side by side with a gap of a
        few millimetres or misaligned, both inside the median cut's tolerance); see
        :mod:`plugins.pack_rows`."""
        row_gap_min_m: float = Field(default=0.003, ge=0.0, le=0.05)
        """``row_gap_split``: smallest median excess length of the edges across a row gap, metres."""
        row_gap_min_px: float = Field(default=0.0, ge=0.0, le=20.0)
        """``row_gap_split``: the smallest gap is also at least this many pixels at the pack's depth
        (0 = off): the centres of tops a few pixels across carry sub-pixel biases that a whole row
        shares, so at coarse pixels a gap of a pixel or two is no evidence."""
        row_shift_min_m: float = Field(default=0.005, ge=0.0, le=0.05)
        """``row_gap_split``: smallest median sideways shift of the edges across a row boundary
        (two packs misaligned by that much), metres; above the ~4 mm by which the centres of one
        column of shiny lids can be biased together."""
        min_area_rel: float = Field(default=0.0, ge=0.0, lt=1.0)
        """Beyond the paper, 0 = off: a top (with the pieces merged into it) smaller than this
        fraction of each of its ``_AREA_NEIGHBOURS`` nearest tops in its layer is not a product
        but what lies between products (the film or gap between four cans, which a fine sensor
        resolves): it is dropped from the layer before edges are drawn."""
        drop_interlopers: bool = False
        """Beyond the paper: a top that the median cut leaves alone although it had candidate edges
        to two or more tops (a piece of film or of the gap between rolls, between the products) is
        set aside and the layer linked again without it, so its neighbours' edges are no longer
        shortcuts of it; repeated for the next such top (at most 8 per layer)."""
        bridge_split: bool = False
        """``row_gap_split`` also cuts a pack at a bridge (the one edge between two parts of at least
        ``min_pack_products`` tops) that is shifted sideways or lengthened like a row gap: two packs
        misaligned so that only one pair of their products touch (:func:`plugins.pack_rows.best_bridge_cut`)."""
        row_gap_z: float = Field(default=4.0, ge=0.0, le=100.0)
        """``row_gap_split``: required excess in standard errors of the pack's own edge noise."""
        row_gap_pooled_noise: bool = False
        """``row_gap_split``: a pack's edge noise is at least that of the packs the median cut made of its
        component (the packs linked with it) pooled
        (a small pack's few edges understate a noisy sensor's centre noise; :func:`plugins.pack_rows.edge_noise`)."""

    params: Params

    def group(self, capture: Capture, regions: Regions, region_ids: tuple[int, ...]) -> Grouping:
        """Packs of the given product tops; see the module docstring."""
        p = self.params
        rng = np.random.default_rng(self.seed)
        ids = np.array([int(r) for r in region_ids], dtype=np.int64)
        pos = np.array([regions.index_of[int(r)] for r in ids], dtype=np.int64)
        centres = regions.centroid[pos].astype(np.float64).reshape(-1, 3)
        normals = regions.normal[pos].astype(np.float64).reshape(-1, 3)
        if p.layer_normal == "scene_up":
            up = scene_up(regions.normal, regions.area_m2, p.up_max_tilt_deg, capture.outside_ground)
            normals = np.broadcast_to(up, normals.shape).copy()
        # footprint from the pixel count (region normals of small tops are unreliable at their
        # rims, which inflates regions.area_m2); the layer's tilt is applied in _make_group
        cam = capture.camera
        focal_px = float(np.sqrt(cam.fx * cam.fy))
        areas = regions.pixel_count[pos] * centres[:, 2] ** 2 / (cam.fx * cam.fy)
        n = len(ids)
        all_nodes = np.arange(n)

        pairs, lengths = link_pairs(centres, p.link_distance_m)
        layers: list[tuple[np.ndarray, np.ndarray]] = []
        dropped: list[np.ndarray] = []
        for comp in components(all_nodes, pairs):
            found, rest = self.split_layers(comp, centres, normals, pairs, rng)
            layers.extend(found)
            dropped.append(rest)

        if p.centres_on_plane and layers:
            # depth noise moves a top's mean point along and across its ray: keep its ray, take
            # the depth of the layer's plane (the median top height along the plane normal)
            for nodes, plane_n in layers:
                along = centres[nodes] @ plane_n
                level = float(np.median(along))
                if MAD_TO_SIGMA * float(np.median(np.abs(along - level))) > p.centres_noise_m:
                    centres[nodes] *= (level / along)[:, None]
            lengths = np.linalg.norm(centres[pairs[:, 1]] - centres[pairs[:, 0]], axis=1)
        members: dict[int, np.ndarray] = {}
        if p.fragment_max_rel > 0:
            layers = [(self.merge_fragments(nodes, centres, areas, pairs, lengths, members), plane_n)
                      for nodes, plane_n in layers]
            if members:
                lengths = np.linalg.norm(centres[pairs[:, 1]] - centres[pairs[:, 0]], axis=1)

        if p.min_area_rel > 0:
            kept_layers = []
            for nodes, plane_n in layers:
                small = small_tops(nodes, centres, areas, members, p.min_area_rel)
                dropped.append(small)
                kept_layers.append((nodes[~np.isin(nodes, small)], plane_n))
            layers = kept_layers

        groups: list[Group] = []
        medians: list[float] = []
        tolerances: list[float] = []
        kept_edges: list[np.ndarray] = []
        cut_edges: list[np.ndarray] = []
        packs: list[tuple[PackSplit, float, np.ndarray]] = []
        group_of: dict[int, int] = {}  # id() of a pack's split -> its position in groups
        film_cuts: list[tuple[PackSplit, list[PackSplit], tuple[np.ndarray, np.ndarray, float, np.ndarray]]] = []
        for nodes, plane_n in layers:
            lp, ll = self._candidate_edges(nodes, pairs, lengths, centres, plane_n)
            memo: dict[tuple[bytes, ...], list[tuple[np.ndarray, np.ndarray, float, float]]] = {}
            splits = self._layer_splits(nodes, lp, ll, centres, plane_n, focal_px, memo)
            set_aside: list[int] = []
            while p.drop_interlopers and len(set_aside) < _MAX_INTERLOPERS:
                # a top left alone by the median cut with candidate edges to two or more tops sits
                # between products (film, the gap between rolls): it made their own edges look
                # like shortcuts or beyond their nearest-neighbour distance. The one with the most
                # such edges is set aside (it stays a product of its own) and the layer is linked
                # again without it, until no such top is left
                lone = np.array([s.nodes[0] for s in splits if len(s.nodes) == 1], dtype=np.int64)
                degree = np.bincount(lp.ravel(), minlength=len(centres))[lone]  # candidate edges per top
                if not lone.size or degree.max() < 2:
                    break
                hub = int(lone[int(np.argmax(degree))])
                cut_edges.append(lp[(lp == hub).any(axis=1)])
                set_aside.append(hub)
                nodes = nodes[nodes != hub]
                lp, ll = self._candidate_edges(nodes, pairs, lengths, centres, plane_n)
                splits = self._layer_splits(nodes, lp, ll, centres, plane_n, focal_px, memo)
            layer_cuts: list[tuple[PackSplit, list[PackSplit]]] = []
            if p.film_valley_split:
                splits = self.split_film_valleys(splits, centres, lp, plane_n, capture, regions, ids, focal_px,
                                                 layer_cuts)
            nan = float("nan")
            splits += [PackSplit(np.array([k]), np.zeros(0, dtype=np.int64), nan, nan) for k in set_aside]
            layer_spacing = float(np.median(ll)) if len(ll) else float("nan")
            kept = np.zeros(len(lp), dtype=bool)
            for split in splits:
                kept[split.edges] = True
                if len(split.nodes) < p.min_pack_products:
                    continue
                group_of[id(split)] = len(groups)
                packs.append((split, layer_spacing, plane_n))
                groups.append(self._make_group(split, ids, centres, areas, lp, ll, layer_spacing, plane_n,
                                               members))
                medians.append(split.median_m)
                tolerances.append(split.tolerance_m)
            kept_edges.append(lp[kept])
            cut_edges.append(lp[~kept])
            film_cuts.extend((parent, parts, (lp, ll, layer_spacing, plane_n)) for parent, parts in layer_cuts)
        rejoined: list[np.ndarray] = []
        if p.film_cut_lattice_veto and film_cuts and len(groups) > 1:
            groups, medians, tolerances, packs, rejoined = self.undo_film_cuts(
                film_cuts, group_of, groups, medians, tolerances, packs, ids, centres, areas, members)
            kept_edges.extend(rejoined)  # (the undone cuts' edges are kept after all)
        if p.lattice_prior and len(groups) > 1:
            groups, medians, tolerances = self.split_by_lattice(groups, medians, tolerances, packs, centres,
                                                                capture, regions, ids, focal_px)

        order = np.argsort([min(g.region_ids) for g in groups], kind="stable")
        groups = [groups[i] for i in order]
        medians = [medians[i] for i in order]
        tolerances = [tolerances[i] for i in order]
        kept_p = _stack_pairs(kept_edges)
        cut_p = _stack_pairs(cut_edges)
        if rejoined and len(cut_p):
            kept_set = {tuple(e) for e in kept_p.tolist()}
            cut_p = cut_p[[tuple(e) not in kept_set for e in cut_p.tolist()]].reshape(-1, 2)
        seen = {tuple(e) for e in np.concatenate([kept_p, cut_p]).tolist()}
        pruned = np.array([e for e in pairs.tolist() if tuple(e) not in seen], dtype=np.int64).reshape(-1, 2)
        debug = {
            "nodes": centres, "node_ids": ids,
            "nodes_dropped": ids[np.concatenate(dropped)] if dropped else np.zeros(0, dtype=np.int64),
            "edges_kept": ids[kept_p], "edges_cut": ids[cut_p], "edges_pruned": ids[pruned],
            "median_m": np.array(medians, dtype=np.float64),
            "tolerance_m": np.array(tolerances, dtype=np.float64),
        }
        return Grouping(groups=tuple(groups), debug=debug)

    # -- steps, overridable ------------------------------------------------------------------
    def _candidate_edges(self, nodes: np.ndarray, pairs: np.ndarray, lengths: np.ndarray, centres: np.ndarray,
                         plane_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Candidate edges (pairs, lengths) among ``nodes`` of one layer (step 3)."""
        p = self.params
        n = len(centres)
        lp, ll = _sub_edges(nodes, pairs, lengths)
        if p.neighbour_rule == "lattice":
            cand = lattice_neighbour_mask(centres, lp, ll, p.lattice_beta)
            lp, ll = lp[cand], ll[cand]
            fam = direction_families(centres[lp[:, 1]] - centres[lp[:, 0]], plane_n, p.direction_tol_deg)
            cand = np.zeros(len(lp), dtype=bool)
            for f in np.unique(fam):  # the nearest-neighbour rule within each direction
                sel = fam == f
                cand[sel] = near_neighbour_mask(n, lp[sel], ll[sel], p.neighbour_factor)
        else:
            cand = near_neighbour_mask(n, lp, ll, p.neighbour_factor)
        return lp[cand], ll[cand]

    def _layer_splits(self, nodes: np.ndarray, lp: np.ndarray, ll: np.ndarray, centres: np.ndarray,
                      plane_n: np.ndarray, focal_px: float | None = None,
                      memo: dict[tuple[bytes, ...], list[tuple[np.ndarray, np.ndarray, float, float]]] | None = None,
                      ) -> list[PackSplit]:
        """Packs of one layer's candidate graph: median cut, then row splits (steps 4-5).

        ``memo`` (one dict per layer, kept while the layer is linked again without a top it set
        aside) reuses the packs of a component whose nodes, candidate edges, their lengths and
        their direction families' order are all as before: the cuts depend on nothing else."""
        fam = (direction_families(centres[lp[:, 1]] - centres[lp[:, 0]], plane_n, self.params.direction_tol_deg)
               if self.params.median_by_direction else np.zeros(len(lp), dtype=np.int64))
        out: list[PackSplit] = []
        for comp in components(nodes, lp):
            key: tuple[bytes, ...] = ()
            eidx = np.zeros(0, dtype=np.int64)
            if memo is not None:
                eidx = np.flatnonzero(np.isin(lp[:, 0], comp) & np.isin(lp[:, 1], comp))
                rank = np.unique(fam[eidx], return_inverse=True)[1].astype(np.int64)
                key = tuple(a.tobytes() for a in (comp, lp[eidx], ll[eidx], rank))
                hit = memo.get(key)
                if hit is not None:  # local edge positions back to this linking's edge indices
                    out.extend(PackSplit(n.copy(), eidx[e], med, tol) for n, e, med, tol in hit)
                    continue
            splits = self.split_rows(self.split_component(comp, lp, ll, fam), centres, lp, plane_n, focal_px)
            if memo is not None:
                memo[key] = [(sp.nodes.copy(), np.searchsorted(eidx, sp.edges), sp.median_m, sp.tolerance_m)
                             for sp in splits]
            out.extend(splits)
        return out

    def split_layers(self, comp: np.ndarray, centres: np.ndarray, normals: np.ndarray, pairs: np.ndarray,
                     rng: np.random.Generator) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
        """Planes of one linked component: ([(layer nodes, plane normal), ...], dropped nodes).

        The first plane is always kept; further planes need ``min_layer_products`` tops."""
        p = self.params
        layers: list[tuple[np.ndarray, np.ndarray]] = []
        dropped: list[np.ndarray] = []
        todo = [comp]
        first = True
        while todo:
            nodes = todo.pop(0)
            if not first and len(nodes) < p.min_layer_products:
                dropped.append(nodes)
                continue
            normal, _, mask = plane_ransac(centres[nodes], normals[nodes], p.plane_tolerance_m,
                                           p.max_layer_tilt_deg, p.ransac_iterations, rng,
                                           p.layer_tilt_se_k, p.layer_tilt_min_deg)
            if not first and mask.sum() < p.min_layer_products:
                dropped.append(nodes)
                continue
            first = False
            layers.append((nodes[mask], normal))
            rest = nodes[~mask]
            if len(rest):
                sub_pairs, _ = _sub_edges(rest, pairs, np.zeros(len(pairs)))
                todo.extend(components(rest, sub_pairs))
        out = np.concatenate(dropped) if dropped else np.zeros(0, dtype=np.int64)
        return layers, out

    def split_component(self, comp: np.ndarray, pairs: np.ndarray, lengths: np.ndarray,
                        families: np.ndarray | None = None) -> list[PackSplit]:
        """Median cut of one candidate-graph component, repeated on the parts it disconnects.

        ``pairs``/``lengths`` are the layer's candidate edges, ``families`` their direction
        family (each edge is compared with its family's median; None: one family); returns the
        packs with indices of their kept edges (median and tolerance of the largest family).
        Override to add splitting rules (e.g. aligned packs pressed together)."""
        p = self.params
        out: list[PackSplit] = []
        todo = [comp]
        while todo:
            nodes = todo.pop(0)
            inside = np.isin(pairs[:, 0], nodes) & np.isin(pairs[:, 1], nodes)
            eidx = np.nonzero(inside)[0]
            if eidx.size == 0:
                out.append(PackSplit(nodes, eidx, float("nan"), float("nan")))
                continue
            fam = np.zeros(eidx.size, dtype=np.int64) if families is None else families[eidx]
            common = float(np.median(lengths[eidx]))
            sizes = np.bincount(fam)
            major = sizes >= max(_MIN_FAMILY_EDGES, _MAJOR_FAMILY * eidx.size)
            for f in np.nonzero(major & (sizes < 3))[0]:
                # two edges make a direction only as two parallel sides (a 2 x 2 pack), not as a
                # path through one top (the two halves of a diagonal through a top between products)
                major[f] = np.unique(pairs[eidx[fam == f]]).size == 2 * sizes[f]
            fam = np.where(major[fam], fam, -1)  # minor: common median
            fam_med = np.array([np.median(lengths[eidx[fam == f]]) for f in np.unique(fam) if f >= 0])
            if np.all(np.abs(fam_med - common) <= max(p.tolerance_floor_m, p.tolerance_rel * common)):
                fam = np.zeros(eidx.size, dtype=np.int64)  # one spacing in every direction
            keep = np.zeros(eidx.size, dtype=bool)
            med, tol, biggest = float("nan"), float("nan"), 0
            for f in np.unique(fam):
                sel = fam == f
                f_med = common if f < 0 else float(np.median(lengths[eidx[sel]]))
                f_tol = max(p.tolerance_floor_m, p.tolerance_rel * f_med)
                keep[sel] = np.abs(lengths[eidx[sel]] - f_med) <= f_tol
                if sel.sum() > biggest:
                    med, tol, biggest = f_med, f_tol, int(sel.sum())
            parts = components(nodes, pairs[eidx[keep]])
            if len(parts) == 1:
                out.append(PackSplit(nodes, eidx[keep], med, tol))
            else:
                todo.extend(parts)
        return out

    def split_rows(self, splits: list[PackSplit], centres: np.ndarray, pairs: np.ndarray,
                   plane_n: np.ndarray, focal_px: float | None = None) -> list[PackSplit]:
        """Each pack cut at its row gaps (``row_gap_split``; unchanged when off). ``focal_px``
        (the camera's focal length) sets the gap floor in pixels (``row_gap_min_px``)."""
        p = self.params
        if not p.row_gap_split:
            return splits
        out: list[PackSplit] = []
        local_edges = [local_pairs(split, len(centres), pairs) for split in splits]
        min_sigma = self._pooled_edge_noise(splits, local_edges, centres, plane_n)
        for split, edges in zip(splits, local_edges, strict=True):
            if split.edges.size < 3:
                out.append(split)
                continue
            min_gap = p.row_gap_min_m
            if p.row_gap_min_px > 0 and focal_px:
                min_gap = max(min_gap, p.row_gap_min_px * float(np.median(centres[split.nodes, 2])) / focal_px)
            parts = row_gap_split(centres[split.nodes], plane_n, edges, min_gap,
                                  p.row_gap_z, min_shift_m=p.row_shift_min_m, bridges=p.bridge_split,
                                  bridge_min_part=max(2, p.min_pack_products), min_sigma_m=min_sigma)
            out.extend(split_by_parts(split, parts, edges))
        return out

    def _pooled_edge_noise(self, splits: list[PackSplit], local_edges: list[np.ndarray], centres: np.ndarray,
                           plane_n: np.ndarray) -> float:
        """The floor of a pack's edge noise for its row-gap test (``row_gap_pooled_noise``): the
        robust spread of the edge deviations from their pack's lattice (:func:`edge_noise`),
        pooled over ``splits`` (the packs the median cut made of one component; ``local_edges``
        their edges by :func:`local_pairs`), once there are ``_POOL_MIN_EDGES`` edges; else the
        fixed floor. Pooled over the whole layer instead (measured on every set): 2 items fewer
        and 4 more false positives on 12-bit, one more false positive on ideal, one item more on
        mixed."""
        if not self.params.row_gap_pooled_noise:
            return MIN_EDGE_SIGMA_M
        devs = [edge_noise(centres[split.nodes], plane_n, edges)
                for split, edges in zip(splits, local_edges, strict=True) if split.edges.size >= 3]
        dev = np.concatenate(devs) if devs else np.zeros(0)
        if dev.size < 2 * _POOL_MIN_EDGES:
            return MIN_EDGE_SIGMA_M
        return max(sigma_about_zero(dev), MIN_EDGE_SIGMA_M)

    def split_film_valleys(self, splits: list[PackSplit], centres: np.ndarray, pairs: np.ndarray,
                           plane_n: np.ndarray, capture: Capture, regions: Regions, ids: np.ndarray,
                           focal_px: float, cuts: list[tuple[PackSplit, list[PackSplit]]] | None = None
                           ) -> list[PackSplit]:
        """Each pack cut along its film valleys (``film_valley_split``): the measured points of its
        image box that lie on no product top and between ``film_min_depth_m`` and
        ``film_max_depth_m`` below its tops are the film between its products. Each cut made is
        appended to ``cuts`` as ``(pack, its parts)``."""
        p = self.params
        out: list[PackSplit] = []
        top_ids = np.asarray(ids, dtype=np.int64)
        cache: dict[str, np.ndarray] = {}
        for split in splits:
            if split.edges.size < 3 or len(split.nodes) < 2 * p.film_valley_min_part:
                out.append(split)
                continue
            c = centres[split.nodes]
            pos = np.array([regions.index_of[int(r)] for r in top_ids[split.nodes]], dtype=np.int64)
            spacing_m = float(np.median(np.linalg.norm(centres[pairs[split.edges, 1]] - centres[pairs[split.edges, 0]],
                                                       axis=1)))
            pts, height = self.film_points(c, pos, spacing_m, plane_n, capture, regions, top_ids, focal_px, cache)
            e1, e2 = plane_axes(plane_n)
            origin = c.mean(axis=0)
            basis = np.stack([e1, e2], axis=1)
            edges = local_pairs(split, len(centres), pairs)
            min_drop = max(p.film_valley_min_drop_m, p.film_valley_noise_k * tops_depth_noise(regions, pos, plane_n))
            parts = film_valley_split((c - origin) @ basis, edges, (pts - origin) @ basis,
                                      height, min_drop, p.lattice_min_side,
                                      p.film_valley_min_part)
            pieces = split_by_parts(split, parts, edges)
            if cuts is not None and len(pieces) > 1:
                cuts.append((split, pieces))
            out.extend(pieces)
        return out

    def film_points(self, c: np.ndarray, pos: np.ndarray, spacing_m: float, plane_n: np.ndarray,
                    capture: Capture, regions: Regions, top_ids: np.ndarray, focal_px: float,
                    cache: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``(points (M, 3), heights (M,))`` of the film around one pack: the measured points of
        its tops' image box, padded by one spacing, that lie on no product top (``top_ids``) and
        between ``film_min_depth_m`` and ``film_max_depth_m`` below the tops' median level along
        ``plane_n`` (heights negative). ``c``: the pack's top centres; ``pos``: their region
        positions; ``cache`` keeps a label -> top lookup table between calls."""
        p = self.params
        box = regions.bbox[pos]
        pad = int(np.ceil(spacing_m * focal_px / float(np.median(c[:, 2]))))
        h, w = regions.labels.shape
        u0, v0 = max(0, int(box[:, 0].min()) - pad), max(0, int(box[:, 1].min()) - pad)
        u1, v1 = min(w, int(box[:, 2].max()) + pad + 1), min(h, int(box[:, 3].max()) + pad + 1)
        win = (slice(v0, v1), slice(u0, u1))
        lab = regions.labels[win]
        top_label = int(lab.max(initial=0))
        is_top = cache.get("is_top")  # label -> product top (a lookup table, not np.isin per window)
        if is_top is None or is_top.size <= top_label:
            is_top = np.zeros(max(top_label, int(top_ids.max(initial=0))) + 1, dtype=bool)
            is_top[top_ids] = True
            cache["is_top"] = is_top
        free = capture.valid[win] & ~is_top[lab]
        pts = capture.points[win][free].astype(np.float64)
        height = pts @ plane_n - float(np.median(c @ plane_n))  # negative: below the tops
        film = (height <= -p.film_min_depth_m) & (height >= -p.film_max_depth_m)
        return pts[film], height[film]

    def undo_film_cuts(self, film_cuts: list[tuple[PackSplit, list[PackSplit],
                                                   tuple[np.ndarray, np.ndarray, float, np.ndarray]]],
                       group_of: dict[int, int], groups: list[Group], medians: list[float],
                       tolerances: list[float], packs: list[tuple[PackSplit, float, np.ndarray]],
                       ids: np.ndarray, centres: np.ndarray, areas: np.ndarray, members: dict[int, np.ndarray]
                       ) -> tuple[list[Group], list[float], list[float], list[tuple[PackSplit, float, np.ndarray]],
                                  list[np.ndarray]]:
        """The packs with the film-valley cuts that ``film_cut_lattice_veto`` undoes made whole
        again (each in place of its first part), and the (E, 2) node pairs of each whole pack's
        edges; the lattices compared are those of the packs as cut, so one cut's parts never count
        as each other's witnesses."""
        p = self.params
        sites = [lattice_sites(centres[split.nodes], g.info["spacing_m"], plane_n)
                 for g, (split, _, plane_n) in zip(groups, packs, strict=True)]
        dims = [None if d is None else tuple(sorted(d)) for d in complete_dims(sites, [sp for sp, _, _ in packs])]
        spacing = np.array([g.info["spacing_m"] for g in groups])
        undone: dict[int, tuple[Group, tuple[PackSplit, float, np.ndarray]]] = {}  # first part -> whole pack
        dropped: set[int] = set()
        rejoined: list[np.ndarray] = []
        for parent, parts, (lp, ll, layer_spacing, plane_n) in film_cuts:
            at = [group_of.get(id(part)) for part in parts]
            if any(k is None for k in at):
                continue  # a part too small to be a pack: the cut stands
            whole = self._make_group(parent, ids, centres, areas, lp, ll, layer_spacing, plane_n, members)
            whole_dims = complete_dims([lattice_sites(centres[parent.nodes], whole.info["spacing_m"], plane_n)],
                                       [parent])[0]
            if whole_dims is None:
                continue  # the whole is no complete lattice: nothing to compare
            others = [j for j in range(len(groups)) if j not in at and dims[j] is not None
                      and self._same_spacing(spacing[j], whole.info["spacing_m"])]
            shown = sum(dims[j] == tuple(sorted(whole_dims)) for j in others)
            parts_shown = sum(dims[j] == dims[k] for k in at for j in others)
            if shown >= p.lattice_min_support and parts_shown == 0 and all(dims[k] is not None for k in at):
                undone[at[0]] = (whole, (parent, layer_spacing, plane_n))
                dropped.update(at[1:])
                rejoined.append(lp[parent.edges])
        if not undone:
            return groups, medians, tolerances, packs, rejoined
        out_g, out_m, out_t, out_p = [], [], [], []
        for k, (g, m, t, pk) in enumerate(zip(groups, medians, tolerances, packs, strict=True)):
            if k in dropped:
                continue
            if k in undone:
                g, pk = undone[k]
                m, t = pk[0].median_m, pk[0].tolerance_m
            out_g.append(g)
            out_m.append(m)
            out_t.append(t)
            out_p.append(pk)
        return out_g, out_m, out_t, out_p, rejoined

    def split_by_lattice(self, groups: list[Group], medians: list[float], tolerances: list[float],
                         packs: list[tuple[PackSplit, float, np.ndarray]], centres: np.ndarray,
                         capture: Capture | None = None, regions: Regions | None = None,
                         ids: np.ndarray | None = None, focal_px: float = 0.0,
                         ) -> tuple[list[Group], list[float], list[float]]:
        """Split packs whose complete lattice is a whole multiple of the lattice most other packs
        of the same spacing show (see ``lattice_prior``); with ``lattice_film_veto`` (and the
        capture, its regions, the input top ids and the focal length given) not where the film
        seen along a proposed joint lies level with or above the lines beside it; with
        ``lattice_outnumbered`` (and the same inputs) also packs of a lattice other packs show,
        where the film confirms the joints; then, with ``lattice_partial``, packs whose lattice
        has empty sites, by the lattices the packs show after those splits."""
        p = self.params
        cache: dict[str, np.ndarray] = {}
        film = (capture, regions, ids) if capture is not None and regions is not None \
            and ids is not None and focal_px > 0 else None  # what the film tests read
        sites = [lattice_sites(centres[split.nodes], g.info["spacing_m"], plane_n)
                 for g, (split, _, plane_n) in zip(groups, packs, strict=True)]
        dims = complete_dims(sites, [split for split, _, _ in packs])
        spacing = np.array([g.info["spacing_m"] for g in groups])
        # (group, median, tolerance, complete lattice dims, lattice with empty sites, plane normal)
        out: list[tuple[Group, float, float, tuple[int, int] | None, tuple | None, np.ndarray]] = []
        for i, g in enumerate(groups):
            plane_n = packs[i][2]
            parts = None
            if dims[i] is not None:
                # a lattice that another pack shows is a pack size, not packs pressed together,
                # unless (lattice_outnumbered) a lattice that tiles it is shown more often
                shown = self._shapes(i, dims, spacing).count(tuple(sorted(dims[i])))
                if shown == 0 or (p.lattice_outnumbered and film is not None):
                    for cand in lattice_splits(dims[i], sites[i][1], self._units(i, dims, spacing, shown)):
                        if film is None or not (shown or p.lattice_film_veto) \
                                or self.film_allows(g, plane_n, sites[i][1], cand, shown > 0, film, focal_px, cache):
                            parts = cand
                            break
            if parts is None:
                out.append((g, medians[i], tolerances[i], dims[i], None if dims[i] else sites[i], plane_n))
                continue
            for part, sel in self._parts(g, parts):
                idx = sites[i][1][sel]
                out.append((part, medians[i], tolerances[i], tuple(int(v) for v in np.ptp(idx, axis=0) + 1), None,
                            plane_n))
        if p.lattice_partial and film is not None:
            done = list(out)
            out = []
            part_dims = [e[3] for e in done]
            part_spacing = np.array([e[0].info["spacing_m"] for e in done])
            for i, (g, med, tol, d, partial, plane_n) in enumerate(done):
                parts = None
                if partial is not None:  # its extent, where other packs show it, is a pack size as above
                    shown = self._shapes(i, part_dims, part_spacing).count(tuple(sorted(partial[0])))
                    parts = self.partial_split(g, plane_n, partial, self._units(i, part_dims, part_spacing, shown),
                                               film, focal_px, cache)
                if parts is None:
                    out.append((g, med, tol, d, partial, plane_n))
                else:
                    out.extend((part, med, tol, None, None, plane_n) for part, _ in self._parts(g, parts))
        return [e[0] for e in out], [e[1] for e in out], [e[2] for e in out]

    @staticmethod
    def _parts(g: Group, parts: np.ndarray) -> list[tuple[Group, np.ndarray]]:
        """Group ``g`` split by ``parts`` (a part index per product): each part's group and a
        mask of its products."""
        rid = np.array(g.region_ids)
        cen = np.asarray(g.info["centres_m"])
        part_of_region = parts[g.info["product_index"]]
        out = []
        for k in np.unique(parts):
            sel = part_of_region == k
            info = dict(g.info)
            info["centres_m"] = cen[sel].copy()
            info["product_index"] = np.unique(g.info["product_index"][sel], return_inverse=True)[1]
            info["split_by"] = "lattice_prior"
            out.append((Group(region_ids=tuple(int(r) for r in rid[sel]), info=info), parts == k))
        return out

    def _shapes(self, i: int, dims: list[tuple[int, int] | None], spacing: np.ndarray) -> list[tuple[int, int]]:
        """Sorted complete lattice ``dims`` of the other packs of pack ``i``'s spacing."""
        return [tuple(sorted(d)) for j, d in enumerate(dims)
                if j != i and d is not None and self._same_spacing(spacing[j], spacing[i])]

    def _same_spacing(self, a: float, b: float) -> bool:
        """Whether spacing ``a`` is ``b``'s within the median cut's tolerance at ``b``."""
        p = self.params
        return abs(a - b) <= max(p.tolerance_floor_m, p.tolerance_rel * b)

    def _units(self, i: int, dims: list[tuple[int, int] | None], spacing: np.ndarray, shown: int
               ) -> list[tuple[int, int]]:
        """Pack lattices that may split pack ``i`` (largest first): shown by ``lattice_min_support``
        other packs of its spacing and more often than ``shown``, ``lattice_min_side`` wide."""
        p = self.params
        shapes = self._shapes(i, dims, spacing)
        return sorted({u for u in shapes if u[0] * u[1] >= 2 and u[0] >= p.lattice_min_side
                       and shapes.count(u) >= p.lattice_min_support and shapes.count(u) > shown},
                      key=lambda d: -(d[0] * d[1]))

    def partial_split(self, g: Group, plane_n: np.ndarray, sites: tuple[tuple[int, int], np.ndarray],
                      units: list[tuple[int, int]], film: tuple[Capture, Regions, np.ndarray], focal_px: float,
                      cache: dict[str, np.ndarray]) -> np.ndarray | None:
        """Part per product of a pack whose lattice has empty sites (``lattice_partial``): the
        first tiling into ``units`` blocks (:func:`block_tilings`) that leaves a complete block
        and whose joints, along both axes, the film confirms (:meth:`film_confirms`, the empty
        sites' surroundings left out: a product whose top was missed may stand there, and its
        lid, below the tops, is no film); each complete block is a part, the incomplete blocks
        one more. None when none qualifies."""
        (na, nb), idx = sites
        product = np.asarray(g.info["product_index"])
        c = np.asarray(g.info["centres_m"])[np.unique(product, return_index=True)[1]]
        lines = None
        for block, (ua, ub) in block_tilings((na, nb), idx, units):
            full = np.bincount(block, minlength=(na // ua) * (nb // ub)) == ua * ub
            if not full.any():
                continue
            if lines is None:
                lines = self.line_film_drops(g, plane_n, [idx[:, 0], idx[:, 1]], film, focal_px, cache,
                                             empty_site_centres(c, idx, (na, nb)), lattice_vectors(c, idx))
            joints = [(np.arange(len(d)) + 1) % u == 0 for (d, _), u in zip(lines, (ua, ub), strict=True)]
            drop = np.concatenate([d[j] for (d, _), j in zip(lines, joints, strict=True)])
            bins = np.concatenate([b[j] for (_, b), j in zip(lines, joints, strict=True)])
            if self.film_confirms(g, plane_n, film[1], drop, bins):
                rank = np.cumsum(full) - 1
                return np.where(full[block], rank[block], int(full.sum()))
        return None

    def film_allows(self, g: Group, plane_n: np.ndarray, idx: np.ndarray, parts: np.ndarray, confirm: bool,
                    film: tuple[Capture, Regions, np.ndarray], focal_px: float, cache: dict[str, np.ndarray]) -> bool:
        """Whether the film lets a lattice-prior split (``parts`` per product, lattice indices
        ``idx``) stand: with ``confirm`` (:meth:`film_confirms`) the film must show its joints;
        else (``lattice_film_veto``) it must not lie, in the median over the joints seen, level
        with or above the lines beside them (:meth:`line_film_drops`)."""
        axis = 0 if len(np.unique(parts[idx[:, 1] == idx[0, 1]])) > 1 else 1  # the axis the parts follow
        rows = idx[:, axis]
        order = np.argsort(rows, kind="stable")
        part_of_row = parts[order][np.unique(rows[order], return_index=True)[1]]
        joints = np.flatnonzero(np.diff(part_of_row) != 0)  # line k lies between rows k and k + 1
        drop, bins = self.line_film_drops(g, plane_n, [rows], film, focal_px, cache)[0]
        if confirm:
            return self.film_confirms(g, plane_n, film[1], drop[joints], bins[joints])
        seen = bins[joints] > 0
        return not (seen.any() and np.median(drop[joints][seen]) <= 0)

    def film_confirms(self, g: Group, plane_n: np.ndarray, regions: Regions, drop: np.ndarray,
                      bins: np.ndarray) -> bool:
        """Whether the film shows the joints of a split of ``g`` (their ``drop`` and ``bins`` from
        :meth:`line_film_drops`): seen along them, in ``MIN_BINS`` bins of a joint at least, and
        in the median over those ``lattice_outnumbered_drop_m`` or more below the lines beside,
        and no less than the tops' own depth noise (robust sigma of their heights along
        ``plane_n``: a noisy sensor's film scatters as much)."""
        seen = bins >= MIN_BINS
        if not seen.any():
            return False
        pos = np.array([regions.index_of[int(r)] for r in g.region_ids], dtype=np.int64)
        noise = tops_depth_noise(regions, pos, plane_n)
        return bool(np.median(drop[seen]) >= max(self.params.lattice_outnumbered_drop_m, noise))

    def line_film_drops(self, g: Group, plane_n: np.ndarray, rows: list[np.ndarray],
                        film: tuple[Capture, Regions, np.ndarray], focal_px: float,
                        cache: dict[str, np.ndarray], empty_sites: np.ndarray | None = None,
                        axes: list[np.ndarray] | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(drop, bins)`` per line between consecutive rows of a pack, for each ``rows`` (a row
        index per product along one lattice axis): how far the film seen along the line lies
        below the lines one row to either side, the median over its bins
        (:func:`plugins.film_valleys.joint_drops`; NaN with no bin), and how many bins that is.
        The films of two packs pressed together wrap down into their joint; one taut film is
        highest over a pack's middle. ``film``: the capture, its regions and the input top ids;
        points within half a spacing of an ``empty_sites`` position ((M, 3): a lattice site
        without a top, whose product may stand there with its top missed) are no film either;
        ``axes`` ((3,) each, one per ``rows``) the lattice direction across those rows, where the
        rows are not all complete."""
        capture, regions, ids = film
        product = np.asarray(g.info["product_index"])
        first = np.unique(product, return_index=True)[1]
        c = np.asarray(g.info["centres_m"])[first]
        pos = np.array([regions.index_of[int(r)] for r in g.region_ids], dtype=np.int64)
        pts, height = self.film_points(c, pos, float(g.info["spacing_m"]), plane_n, capture, regions,
                                       np.asarray(ids, dtype=np.int64), focal_px, cache)
        e1, e2 = plane_axes(plane_n)
        basis = np.stack([e1, e2], axis=1)
        xy, gap_xy = (c - c.mean(axis=0)) @ basis, (pts - c.mean(axis=0)) @ basis
        sites_xy = xy if empty_sites is None else np.vstack([xy, (empty_sites - c.mean(axis=0)) @ basis])
        off = off_products(gap_xy, sites_xy, 0.5 * float(g.info["spacing_m"]))
        if axes is None:
            return [joint_drops(xy, r, gap_xy[off], height[off]) for r in rows]
        return [joint_drops(xy, r, gap_xy[off], height[off], v @ basis) for r, v in zip(rows, axes, strict=True)]

    def merge_fragments(self, nodes: np.ndarray, centres: np.ndarray, areas: np.ndarray, pairs: np.ndarray,
                        lengths: np.ndarray, members: dict[int, np.ndarray]) -> np.ndarray:
        """Nodes of one layer after merging pieces of one top (``fragment_max_rel``): each
        cluster of tops closer than that fraction of the median nearest-neighbour spacing keeps
        its largest node, moved (in ``centres``, in place) to the cluster's area-weighted centre;
        ``members`` maps it to the other nodes. Returns the layer's remaining nodes."""
        if len(nodes) < 3:
            return nodes
        lp, ll = _sub_edges(nodes, pairs, lengths)
        if len(lp) == 0:
            return nodes
        nn = nearest_distances(len(centres), lp, ll)
        spacing = float(np.median(nn[nodes][np.isfinite(nn[nodes])]))
        short = lp[ll < self.params.fragment_max_rel * spacing]
        if len(short) == 0:
            return nodes
        drop: list[np.ndarray] = []
        for comp in components(np.unique(short), short):
            if len(comp) < 2:
                continue
            w = areas[comp] / areas[comp].sum()
            rep = int(comp[np.argmax(areas[comp])])
            centres[rep] = w @ centres[comp]
            rest = comp[comp != rep]
            members[rep] = rest
            drop.append(rest)
        return nodes[~np.isin(nodes, np.concatenate(drop))] if drop else nodes

    def _make_group(self, split: PackSplit, ids: np.ndarray, centres: np.ndarray, areas: np.ndarray,
                    pairs: np.ndarray, lengths: np.ndarray, layer_spacing: float,
                    plane_n: np.ndarray, members: dict[int, np.ndarray] | None = None) -> Group:
        nodes = split.nodes
        if split.edges.size:
            spacing, source = float(np.median(lengths[split.edges])), "edges"
        elif np.isfinite(layer_spacing):
            spacing, source = layer_spacing, "layer"
        else:
            c = centres[nodes]
            cos = np.abs(c @ plane_n) / np.linalg.norm(c, axis=1)
            area = float((areas[nodes] / np.clip(cos, 0.25, 1.0)).mean())
            spacing, source = float(2.0 * np.sqrt(area / np.pi)), "top_diameter"
        region_nodes, product = nodes, np.arange(len(nodes))
        extra = [(members[int(k)], j) for j, k in enumerate(nodes) if members and int(k) in members]
        if extra:  # the pieces of a merged top: its regions, at the merged top's centre
            region_nodes = np.concatenate([nodes] + [m for m, _ in extra])
            product = np.concatenate([product] + [np.full(len(m), j) for m, j in extra])
        info = {"spacing_m": spacing, "spacing_source": source, "centres_m": centres[nodes][product],
                "product_index": product,
                "plane_normal": np.asarray(plane_n, dtype=np.float64), "median_m": split.median_m,
                "tolerance_m": split.tolerance_m}
        return Group(region_ids=tuple(int(r) for r in ids[region_nodes]), info=info)


_AREA_NEIGHBOURS = 3
"""``min_area_rel`` compares a top with this many nearest tops of its layer."""


def small_tops(nodes: np.ndarray, centres: np.ndarray, areas: np.ndarray, members: dict[int, np.ndarray],
               min_rel: float) -> np.ndarray:
    """Nodes of one layer whose area (with their merged pieces, ``members``) is below ``min_rel``
    times the area of each of their ``_AREA_NEIGHBOURS`` nearest nodes (3D centre distance);
    layers of fewer than ``_AREA_NEIGHBOURS + 1`` nodes keep all."""
    k = _AREA_NEIGHBOURS
    if len(nodes) <= k:
        return np.zeros(0, dtype=np.int64)
    area = np.array([areas[n] + (areas[members[n]].sum() if n in members else 0.0) for n in nodes.tolist()])
    c = centres[nodes]
    d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    near = np.argpartition(d, k - 1, axis=1)[:, :k]  # each node's k nearest
    return nodes[area < min_rel * area[near].min(axis=1)]


def lattice_sites(centres: np.ndarray, spacing: float, plane_n: np.ndarray
                  ) -> tuple[tuple[int, int], np.ndarray] | None:
    """Lattice of a pack's product centres: ``((n_a, n_b), (K, 2) int indices)`` along the axes
    of their minimum-area rectangle in the pack's plane, or None unless every centre sits on a
    site of its own (within a quarter spacing); sites may be empty (tops hidden or missed).

    Parameters
    ----------
    centres : (K, 3) product-top centres, metres.
    spacing : centre spacing, metres.
    plane_n : (3,) pack plane normal.
    """
    import cv2

    k = len(centres)
    if k < 2 or not np.isfinite(spacing) or spacing <= 0:
        return None
    e1, e2 = plane_axes(plane_n)
    xy = np.stack([(centres - centres.mean(0)) @ e1, (centres - centres.mean(0)) @ e2], axis=1)
    (_, _), (_, _), ang = cv2.minAreaRect(xy.astype(np.float32))
    th = np.radians(ang)
    a = xy @ np.array([np.cos(th), np.sin(th)])
    b = xy @ np.array([-np.sin(th), np.cos(th)])
    ia = np.round((a - a.min()) / spacing).astype(np.int64)
    ib = np.round((b - b.min()) / spacing).astype(np.int64)
    if np.abs((a - a.min()) / spacing - ia).max() > 0.25 or np.abs((b - b.min()) / spacing - ib).max() > 0.25:
        return None
    if len(set(zip(ia.tolist(), ib.tolist(), strict=True))) != k:
        return None
    return (int(ia.max()) + 1, int(ib.max()) + 1), np.stack([ia, ib], axis=1)


def complete_dims(sites: list[tuple[tuple[int, int], np.ndarray] | None], splits: list[PackSplit]
                  ) -> list[tuple[int, int] | None]:
    """Per pack, the dims of its :func:`lattice_sites` when every site holds a product (a complete
    lattice), else None."""
    return [s[0] if s is not None and s[0][0] * s[0][1] == len(split.nodes) else None
            for s, split in zip(sites, splits, strict=True)]


def tops_depth_noise(regions: Regions, pos: np.ndarray, plane_n: np.ndarray) -> float:
    """Robust sigma (1.4826 x MAD) of the heights along ``plane_n`` of the regions at positions
    ``pos``, their centroids as measured: the tops' own depth noise (``centres_on_plane`` moves
    the graph's centres, not these)."""
    along = regions.centroid[pos].astype(np.float64) @ plane_n
    return MAD_TO_SIGMA * float(np.median(np.abs(along - np.median(along))))


def _lattice_fit(centres: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(3, 3) least-squares lattice through product ``centres`` at sites ``idx``: rows o, v_a,
    v_b with centre = o + i_a v_a + i_b v_b."""
    design = np.c_[np.ones(len(idx)), idx].astype(np.float64)
    return np.linalg.lstsq(design, centres, rcond=None)[0]


def lattice_vectors(centres: np.ndarray, idx: np.ndarray) -> list[np.ndarray]:
    """Unit (3,) directions of a lattice's two index axes (:func:`_lattice_fit`), which rows
    of unequal extent do not tilt."""
    coef = _lattice_fit(centres, idx)
    return [v / max(float(np.linalg.norm(v)), 1e-12) for v in coef[1:]]


def empty_site_centres(centres: np.ndarray, idx: np.ndarray, dims: tuple[int, int]) -> np.ndarray:
    """(M, 3) positions of the empty sites of a lattice (``idx`` the (K, 2) sites of the
    products at ``centres``, ``dims`` its extent), from the least-squares lattice through the
    products' centres."""
    filled = np.zeros(dims, dtype=bool)
    filled[idx[:, 0], idx[:, 1]] = True
    empty = np.argwhere(~filled)
    if not len(empty):
        return np.zeros((0, 3))
    return np.c_[np.ones(len(empty)), empty].astype(np.float64) @ _lattice_fit(centres, idx)


def block_tilings(dims: tuple[int, int], idx: np.ndarray, units: list[tuple[int, int]]
                  ) -> list[tuple[np.ndarray, tuple[int, int]]]:
    """Each way a ``dims`` lattice with empty sites tiles into blocks of one of the ``units``
    (sorted dims, largest first) from its corner, at least two blocks: ``(block index per
    product, (u_a, u_b))``, in that order."""
    na, nb = dims
    out: list[tuple[np.ndarray, tuple[int, int]]] = []
    for u in units:
        for ua, ub in sorted({u, u[::-1]}):
            if na % ua or nb % ub or (na // ua) * (nb // ub) < 2:
                continue
            out.append(((idx[:, 0] // ua) * (nb // ub) + idx[:, 1] // ub, (ua, ub)))
    return out


def lattice_splits(dims: tuple[int, int], idx: np.ndarray, units: list[tuple[int, int]]) -> list[np.ndarray]:
    """Part index per product for each way a ``dims`` lattice is a whole multiple (>= 2) of one
    of the ``units`` (sorted dims, largest first) along one axis, in that order (a square
    lattice, e.g. 4 x 4 of 2 x 4, can be cut along either axis); empty when none fits.

    Parameters
    ----------
    dims : (n_a, n_b) of the pack.
    idx : (K, 2) lattice indices of its products.
    units : candidate pack lattices as sorted (small, large) pairs.
    """
    na, nb = dims
    out: list[np.ndarray] = []
    seen: set[tuple[int, int]] = set()  # (axis, unit length along it)
    for u in units:
        for ua, ub in sorted({u, u[::-1]}):
            for axis, n, m, along, across in ((0, na, nb, ua, ub), (1, nb, na, ub, ua)):
                if m == across and n % along == 0 and n // along >= 2 and (axis, along) not in seen:
                    seen.add((axis, along))
                    out.append(idx[:, axis] // along)
    return out


def _sub_edges(nodes: np.ndarray, pairs: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges with both endpoints in ``nodes``."""
    if len(pairs) == 0:
        return pairs, lengths
    inside = np.isin(pairs[:, 0], nodes) & np.isin(pairs[:, 1], nodes)
    return pairs[inside], lengths[inside]


def _stack_pairs(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts).reshape(-1, 2).astype(np.int64) if parts else np.zeros((0, 2), dtype=np.int64)


@hookimpl
def depal_register_stages(registry: StageRegistry) -> None:
    registry.add(SurfaceGraphGrouper)
