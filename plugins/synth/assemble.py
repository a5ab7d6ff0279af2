"""Turns a :class:`~plugins.synth.layouts.Layout` into world geometry: the floor, the EUR pallet
(deck boards with gaps, cross boards, blocks), every item placed and stacked, the shrink films,
and the camera pose. World frame = pallet frame (floor z = 0, +z up, metres)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from framework.types import Camera
from plugins.synth import meshes, textures
from plugins.synth.items import ItemModel, Material, build_item
from plugins.synth.layouts import EUR_PALLET_M, ItemSpec, Layout, outline_m, rect_corners, rects_overlap
from plugins.synth.meshes import PART_NONE, Mesh
from plugins.synth.sensor import SENSOR_PROFILES, SensorProfile, camera_for
from plugins.synth.textures import Texture


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 from a 3x3 rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


@dataclass(frozen=True)
class PlacedItem:
    """An item in the world.

    Attributes
    ----------
    spec : the (expanded) layout entry.
    model : geometry in the build frame.
    world_from_build : 4x4.
    world_from_gt : 4x4 ground-truth frame (x along the longer top-face side).
    size_m : (x, y, height) ground-truth size, x >= y.
    """

    spec: ItemSpec
    model: ItemModel
    world_from_build: np.ndarray
    world_from_gt: np.ndarray
    size_m: tuple[float, float, float]


@dataclass(frozen=True)
class SceneGeometry:
    """Everything the renderer and the ground truth need.

    Attributes
    ----------
    opaque : world mesh, global material indices; ``tri_item`` (M,) is 0 for background and
        i + 1 for ``items[i]``.
    film : world mesh of all films; ``film_item`` (F,) likewise.
    materials : global material table; ``material_frame[m]`` maps world points into the frame
        the material's texture lives in.
    film_returns : per item index, its film-return map (or None).
    """

    layout: Layout
    profile: SensorProfile
    camera: Camera
    world_from_camera: np.ndarray
    opaque: Mesh
    tri_item: np.ndarray
    film: Mesh
    film_item: np.ndarray
    materials: tuple[Material, ...]
    material_frame: tuple[np.ndarray, ...]
    film_returns: tuple[Texture | None, ...]
    items: tuple[PlacedItem, ...]


def expand(items: list[ItemSpec], rng: np.random.Generator) -> list[ItemSpec]:
    """Layout entries with every ``boxes`` grid replaced by its single cartons (identical
    print, shared appearance seed)."""
    out: list[ItemSpec] = []
    for spec in items:
        if spec.category != "boxes" or spec.grid is None:
            out.append(spec)
            continue
        nx, ny = spec.grid
        sx, sy, _ = spec.size_m
        seed = spec.appearance_seed if spec.appearance_seed is not None else int(rng.integers(0, 2**31 - 1))
        yaw = math.radians(spec.yaw_deg)
        R = rot_z(yaw)[:2, :2]
        for i in range(nx):
            for j in range(ny):
                local = np.array([(i - (nx - 1) / 2) * (sx + spec.gap_m), (j - (ny - 1) / 2) * (sy + spec.gap_m)])
                c = np.asarray(spec.position_m) + R @ local
                out.append(spec.model_copy(update={"grid": None, "position_m": (float(c[0]), float(c[1])),
                                                   "appearance_seed": seed}))
    return out


def pallet_mesh(material: int) -> Mesh:
    """An EUR pallet on the floor: 5 top deck boards along x with gaps, 3 cross boards,
    9 blocks, 3 bottom boards."""
    L, W, _ = EUR_PALLET_M
    parts = []
    widths = [0.145, 0.1, 0.145, 0.1, 0.145]
    gap = (W - sum(widths)) / 4
    y = -W / 2
    for w in widths:
        parts.append(meshes.box(L, w, 0.022, 0.144, (0.0, y + w / 2), PART_NONE, PART_NONE, material))
        y += w + gap
    for x in (-L / 2 + 0.0725, 0.0, L / 2 - 0.0725):
        parts.append(meshes.box(0.145, W, 0.022, 0.122, (x, 0.0), PART_NONE, PART_NONE, material))
        for yb in (-W / 2 + 0.05, 0.0, W / 2 - 0.05):
            parts.append(meshes.box(0.145, 0.1, 0.078, 0.1, (x, yb), PART_NONE, PART_NONE, material))
    for yb in (-W / 2 + 0.05, 0.0, W / 2 - 0.05):
        parts.append(meshes.box(L, 0.1, 0.022, 0.022, (0.0, yb), PART_NONE, PART_NONE, material))
    return meshes.concat(parts)


def floor_mesh(material: int, half_m: float = 20.0) -> Mesh:
    """A large floor quad at z = 0."""
    v = np.array([[-half_m, -half_m, 0.0], [half_m, -half_m, 0.0], [half_m, half_m, 0.0], [-half_m, half_m, 0.0]])
    return Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), np.zeros(2, np.uint8), np.full(2, material, np.int32))


def camera_pose(layout: Layout, top_z: float) -> np.ndarray:
    """world_from_camera: looking down, optical axis through ``target_m`` at height ``top_z``,
    camera centre ``distance_m`` above ``top_z``."""
    cam = layout.camera
    R = rot_z(math.radians(cam.yaw_deg)) @ np.diag([1.0, -1.0, -1.0]) @ rot_x(math.radians(cam.tilt_deg[0])) \
        @ rot_y(math.radians(cam.tilt_deg[1]))
    axis = R[:, 2]
    target = np.array([cam.target_m[0], cam.target_m[1], top_z])
    centre = target - axis * (cam.distance_m / -axis[2])
    return transform(R, centre)


def _place(spec: ItemSpec, model: ItemModel, support_z: float) -> tuple[np.ndarray, np.ndarray, tuple]:
    tx, ty = (math.radians(a) for a in spec.tilt_deg)
    ox, oy = model.outline_m
    lift = abs(math.sin(tx)) * oy / 2 + abs(math.sin(ty)) * ox / 2
    top = support_z + model.height_m + lift
    R = rot_z(math.radians(spec.yaw_deg)) @ rot_x(tx) @ rot_y(ty)
    wfb = transform(R, np.array([spec.position_m[0], spec.position_m[1], top]))
    if oy > ox:
        return wfb, wfb @ transform(rot_z(math.pi / 2), np.zeros(3)), (oy, ox, model.height_m)
    return wfb, wfb, (ox, oy, model.height_m)


def assemble(layout: Layout, rng: np.random.Generator, scale: float = 1.0,
             sensor: str | None = None) -> SceneGeometry:
    """Build the scene of ``layout``; appearance draws come from ``rng``.

    ``sensor`` overrides the layout's sensor profile; ``scale`` resizes the image.
    """
    if sensor is not None and sensor != layout.camera.sensor:
        layout = layout.model_copy(update={"camera": layout.camera.model_copy(
            update={"sensor": sensor, "resolution_px": None})})
    profile = SENSOR_PROFILES[layout.camera.sensor]
    res = layout.camera.resolution_px or profile.resolutions_px[0]
    camera = camera_for(profile, res, scale)

    floor_tex = textures.surface_noise(rng, (500, 500), float(rng.uniform(0.25, 0.45)), 0.15, 20.0)
    wood_tex = textures.wood_grain(rng, EUR_PALLET_M[0] + 0.02, EUR_PALLET_M[1] + 0.02, 0.002,
                                   float(rng.uniform(0.4, 0.6)))
    materials: list[Material] = [Material(0.35, 1.0, 0.05, Texture(floor_tex, 0.01)),
                                 Material(0.5, 1.0, 0.0, Texture(wood_tex, 0.002))]
    frames: list[np.ndarray] = [np.eye(4), np.eye(4)]
    opaque: list[Mesh] = [floor_mesh(0)]
    tri_item: list[np.ndarray] = [np.zeros(2, np.int32)]
    pallet_rect = None
    if layout.pallet == "eur":
        pm = pallet_mesh(1)
        opaque.append(pm)
        tri_item.append(np.zeros(pm.n_triangles, np.int32))
        pallet_rect = rect_corners(np.zeros(2), 0.0, EUR_PALLET_M[:2])

    films: list[Mesh] = []
    film_item: list[np.ndarray] = []
    film_returns: list[Texture | None] = []
    placed: list[PlacedItem] = []
    footprints: list[tuple[np.ndarray, float]] = []
    for spec in expand(list(layout.items), rng):
        model = build_item(spec, rng)
        corners = rect_corners(np.asarray(spec.position_m), math.radians(spec.yaw_deg), outline_m(spec))
        if spec.base_z_m is not None:
            support = spec.base_z_m
        else:
            support = EUR_PALLET_M[2] if pallet_rect is not None and rects_overlap(corners, pallet_rect, 1e-3) else 0.0
            for fp, top in footprints:
                if rects_overlap(corners, fp, 1e-3):
                    support = max(support, top)
        wfb, wfg, size = _place(spec, model, support)
        footprints.append((corners, float(wfb[2, 3])))
        idx = len(placed) + 1
        offset = len(materials)
        materials.extend(model.materials)
        bfw = np.linalg.inv(wfb)
        frames.extend([bfw] * len(model.materials))
        opaque.append(model.mesh.with_material_offset(offset).transformed(wfb))
        tri_item.append(np.full(model.mesh.n_triangles, idx, np.int32))
        if model.film is not None:
            films.append(model.film.with_material_offset(offset).transformed(wfb))
            film_item.append(np.full(model.film.n_triangles, idx, np.int32))
        film_returns.append(model.film_returns)
        placed.append(PlacedItem(spec, model, wfb, wfg, size))

    top_z = max([float(p.world_from_build[2, 3]) for p in placed], default=EUR_PALLET_M[2])
    return SceneGeometry(
        layout=layout, profile=profile, camera=camera, world_from_camera=camera_pose(layout, top_z),
        opaque=meshes.concat(opaque), tri_item=np.concatenate(tri_item),
        film=meshes.concat(films), film_item=np.concatenate(film_item) if film_item else np.zeros(0, np.int32),
        materials=tuple(materials), material_frame=tuple(frames), film_returns=tuple(film_returns),
        items=tuple(placed))
