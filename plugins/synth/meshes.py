"""Triangle-mesh primitives for the synthetic scenes: boxes, surfaces of revolution and
height fields, each triangle tagged with a *part* (which face of an item it belongs to) and a
local material index. Lengths in metres, in whatever frame the caller builds in (usually an
item frame: origin at the top-face centre, +z up)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PART_NONE = 0
"""Not part of an item (floor, pallet)."""
PART_TOP = 1
"""The item's top face: what the ground-truth rectangle describes (for a pack: the products'
upper parts that make its outline seen from above)."""
PART_SIDE = 2
"""Side walls, product bodies and other surfaces below the top face."""
PART_FILM = 3
"""Shrink-wrap film."""


@dataclass(frozen=True)
class Mesh:
    """Triangles with per-triangle tags.

    Attributes
    ----------
    vertices : (N, 3) float64 metres.
    triangles : (M, 3) int64 vertex indices.
    part : (M,) uint8, one of the ``PART_*`` constants.
    material : (M,) int32 material index (local to whoever built the mesh).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    part: np.ndarray
    material: np.ndarray

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def transformed(self, T: np.ndarray) -> Mesh:
        """The mesh with vertices mapped by the 4x4 transform ``T``."""
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return Mesh(v, self.triangles, self.part, self.material)

    def with_material_offset(self, offset: int) -> Mesh:
        """The mesh with ``offset`` added to every material index."""
        return Mesh(self.vertices, self.triangles, self.part, self.material + offset)


def empty() -> Mesh:
    """A mesh without triangles."""
    return Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.uint8),
                np.zeros(0, dtype=np.int32))


def concat(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all triangles of ``meshes`` (vertex indices re-based)."""
    meshes = [m for m in meshes if m.n_triangles]
    if not meshes:
        return empty()
    offsets = np.cumsum([0] + [m.vertices.shape[0] for m in meshes[:-1]])
    return Mesh(np.concatenate([m.vertices for m in meshes]),
                np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]),
                np.concatenate([m.part for m in meshes]),
                np.concatenate([m.material for m in meshes]))


def box(size_x: float, size_y: float, size_z: float, top_z: float = 0.0, center_xy: tuple[float, float] = (0, 0),
        top_part: int = PART_TOP, side_part: int = PART_SIDE, material: int = 0,
        top_material: int | None = None) -> Mesh:
    """An axis-aligned box centred at ``center_xy`` whose top face lies at ``top_z``.

    Returns a 12-triangle mesh; the two top triangles carry ``top_part`` / ``top_material``,
    the rest ``side_part`` / ``material``.
    """
    hx, hy = size_x / 2.0, size_y / 2.0
    cx, cy = center_xy
    z0, z1 = top_z - size_z, top_z
    v = np.array([[cx - hx, cy - hy, z0], [cx + hx, cy - hy, z0], [cx + hx, cy + hy, z0], [cx - hx, cy + hy, z0],
                  [cx - hx, cy - hy, z1], [cx + hx, cy - hy, z1], [cx + hx, cy + hy, z1], [cx - hx, cy + hy, z1]])
    tri = np.array([[4, 5, 6], [4, 6, 7],                      # top
                    [0, 2, 1], [0, 3, 2],                      # bottom
                    [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
                    [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], dtype=np.int64)
    part = np.full(12, side_part, dtype=np.uint8)
    part[:2] = top_part
    mat = np.full(12, material, dtype=np.int32)
    mat[:2] = material if top_material is None else top_material
    return Mesh(v, tri, part, mat)


def lathe(radius: np.ndarray, z: np.ndarray, part: np.ndarray, material: np.ndarray, segments: int,
          center_xy: tuple[float, float] = (0.0, 0.0), phase: float = 0.0) -> Mesh:
    """A surface of revolution about the vertical axis through ``center_xy``.

    Parameters
    ----------
    radius, z : (K,) profile polyline in metres (radius >= 0).
    part, material : (K - 1,) tags of each profile segment.
    segments : number of facets around the axis.
    phase : rotation of the facets about the axis, radians.

    Returns
    -------
    Mesh with ``2 * segments * (K - 1)`` triangles (those touching the axis are degenerate on
    one side and harmless for ray casting).
    """
    radius = np.asarray(radius, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    k = radius.size
    theta = phase + np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    cx, cy = center_xy
    vx = cx + radius[:, None] * np.cos(theta)[None, :]
    vy = cy + radius[:, None] * np.sin(theta)[None, :]
    vz = np.broadcast_to(z[:, None], (k, segments))
    verts = np.stack([vx, vy, vz], axis=-1).reshape(-1, 3)
    ring = np.arange(k - 1)[:, None] * segments
    j = np.arange(segments)[None, :]
    j1 = (j + 1) % segments
    a, b = ring + j, ring + j1
    c, d = a + segments, b + segments
    t1 = np.stack([a, b, d], axis=-1)
    t2 = np.stack([a, d, c], axis=-1)
    tri = np.stack([t1, t2], axis=2).reshape(-1, 3).astype(np.int64)
    seg_part = np.repeat(np.asarray(part, dtype=np.uint8), 2 * segments)
    seg_mat = np.repeat(np.asarray(material, dtype=np.int32), 2 * segments)
    return Mesh(verts, tri, seg_part, seg_mat)


def heightfield(xs: np.ndarray, ys: np.ndarray, zz: np.ndarray, part: int, material: int) -> Mesh:
    """A height field z = zz[j, i] over the grid (xs[i], ys[j]).

    Parameters
    ----------
    xs : (NX,) and ys : (NY,) increasing grid coordinates, metres.
    zz : (NY, NX) heights, metres.
    """
    nx, ny = xs.size, ys.size
    gx, gy = np.meshgrid(xs, ys)
    verts = np.stack([gx, gy, zz], axis=-1).reshape(-1, 3).astype(np.float64)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tri = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)
    n = tri.shape[0]
    return Mesh(verts, tri, np.full(n, part, dtype=np.uint8), np.full(n, material, dtype=np.int32))
