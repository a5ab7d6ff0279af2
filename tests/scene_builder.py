"""Small in-memory top-down scenes with known ground truth, for unit tests.

A camera looks straight down from ``camera_height_m`` above a floor. Items are flat-topped
prisms (box tops, rotated by a yaw about the vertical) and vertical discs (product tops: caps,
lids, rings); each is a height field, so the nearest top face along a pixel's ray wins and
side walls are not modelled. Everything is in the camera frame (x right, y down, z forward =
down), metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from framework.types import Camera, Capture, GroundTruthItem, Regions


@dataclass
class BoxTop:
    """A flat rectangular top ``height_m`` above the floor, centred at camera (x, y)."""

    x: float
    y: float
    size_x: float
    size_y: float
    height_m: float
    yaw_deg: float = 0.0
    albedo: float = 0.6
    stripes: bool = False
    """Print dark text-like stripes inside the face (luminance edges that are not boundaries)."""
    edge_radius_m: float = 0.0
    """Round the top face's edges with this radius (a quarter-circle fall-off towards each side),
    so two touching boxes show a groove ``edge_radius_m`` deep between them."""


@dataclass
class Disc:
    """A horizontal disc (or ring when ``inner_radius_m`` > 0) ``height_m`` above the floor."""

    x: float
    y: float
    radius_m: float
    height_m: float
    albedo: float = 0.5
    inner_radius_m: float = 0.0


@dataclass
class Scene:
    boxes: list[BoxTop] = field(default_factory=list)
    discs: list[Disc] = field(default_factory=list)
    camera_height_m: float = 2.8
    floor_albedo: float = 0.3


def camera(width: int = 320, height: int = 256, fx: float = 500.0) -> Camera:
    """A small pinhole camera; at 2.8 m and fx 500 a pixel spans 5.6 mm."""
    return Camera(width=width, height=height, fx=fx, fy=fx, cx=(width - 1) / 2, cy=(height - 1) / 2)


def pose_of_top(x: float, y: float, z: float, yaw_deg: float) -> np.ndarray:
    """camera_from_item for a horizontal top face at camera (x, y, z): +z up (camera -z)."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    ax = np.array([c, s, 0.0])
    az = np.array([0.0, 0.0, -1.0])
    ay = np.cross(az, ax)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = ax, ay, az, (x, y, z)
    return pose


def pack(x: float, y: float, rows: int, cols: int, spacing_m: float, cap_radius_m: float,
         height_m: float, yaw_deg: float = 0.0) -> list[Disc]:
    """A rows x cols grid of caps centred at (x, y), rotated by ``yaw_deg``."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    discs = []
    for i in range(rows):
        for j in range(cols):
            lx = (j - (cols - 1) / 2) * spacing_m
            ly = (i - (rows - 1) / 2) * spacing_m
            discs.append(Disc(x + c * lx - s * ly, y + s * lx + c * ly, cap_radius_m, height_m))
    return discs


def pack_gt(item_id: str, x: float, y: float, rows: int, cols: int, spacing_m: float, height_m: float,
            camera_height_m: float, yaw_deg: float = 0.0, category: str = "bottles") -> GroundTruthItem:
    """Ground truth of :func:`pack`: the rectangle bounding the product outlines (rows x cols x
    spacing), +x along the longer side."""
    sx, sy = cols * spacing_m, rows * spacing_m
    yaw = yaw_deg
    if sy > sx:
        sx, sy, yaw = sy, sx, yaw_deg + 90.0
    return GroundTruthItem(id=item_id, category=category, kind="shrink_wrap",
                           pose=pose_of_top(x, y, camera_height_m - height_m, yaw),
                           size=(sx, sy, height_m))


def box_gt(item_id: str, box: BoxTop, camera_height_m: float, category: str = "box") -> GroundTruthItem:
    sx, sy, yaw = box.size_x, box.size_y, box.yaw_deg
    if sy > sx:
        sx, sy, yaw = sy, sx, yaw + 90.0
    return GroundTruthItem(id=item_id, category=category, kind="box",
                           pose=pose_of_top(box.x, box.y, camera_height_m - box.height_m, yaw),
                           size=(sx, sy, box.height_m))


def _ray_cast(scene: Scene, cam: Camera):
    """The height-field ray cast shared by :func:`render` and :func:`label_image`.

    Returns
    -------
    du, dv : (H, W) ray directions x/z, y/z; depth : (H, W) z of the nearest top (floor = camera
    height); label : (H, W) int32, box k -> k + 1, disc k -> len(boxes) + k + 1, floor 0;
    albedo : (H, W) surface albedo (printed stripes included).
    """
    h, w = cam.height, cam.width
    du, dv = np.meshgrid((np.arange(w) - cam.cx) / cam.fx, (np.arange(h) - cam.cy) / cam.fy)
    H = scene.camera_height_m
    depth = np.full((h, w), H)
    label = np.zeros((h, w), dtype=np.int32)
    albedo = np.full((h, w), scene.floor_albedo)
    for k, b in enumerate(scene.boxes):
        z = H - b.height_m
        px, py = du * z - b.x, dv * z - b.y
        c, s = np.cos(np.radians(b.yaw_deg)), np.sin(np.radians(b.yaw_deg))
        lx, ly = c * px + s * py, -s * px + c * py
        zz = np.full((h, w), z)
        if b.edge_radius_m > 0:
            r = b.edge_radius_m
            d = np.clip(np.minimum(b.size_x / 2 - np.abs(lx), b.size_y / 2 - np.abs(ly)), 0, r)
            zz = z + r - np.sqrt(r * r - (r - d) ** 2)
        hit = (np.abs(lx) <= b.size_x / 2) & (np.abs(ly) <= b.size_y / 2) & (zz < depth)
        depth[hit] = zz[hit]
        label[hit] = k + 1
        tex = np.full((h, w), b.albedo)
        if b.stripes:
            band = (np.floor((ly + b.size_y / 2) / 0.02) % 3 == 0) & (np.abs(lx) < b.size_x * 0.35)
            tex[band] = b.albedo * 0.25
        albedo[hit] = tex[hit]
    for k, d in enumerate(scene.discs):
        z = H - d.height_m
        r2 = (du * z - d.x) ** 2 + (dv * z - d.y) ** 2
        hit = (r2 <= d.radius_m ** 2) & (r2 >= d.inner_radius_m ** 2) & (z < depth)
        depth[hit] = z
        label[hit] = len(scene.boxes) + k + 1
        albedo[hit] = d.albedo
    return du, dv, depth, label, albedo


def render(scene: Scene, cam: Camera | None = None, depth_noise_m: float = 0.0005,
           intensity_noise: float = 0.01, seed: int = 0) -> Capture:
    """Ray-cast the height-field scene into a Capture (float32 intensity in [0, 1], points)."""
    cam = cam or camera()
    rng = np.random.default_rng(seed)
    du, dv, depth, _, albedo = _ray_cast(scene, cam)
    depth = depth + rng.normal(0.0, depth_noise_m, depth.shape)
    points = np.stack([du * depth, dv * depth, depth], axis=2).astype(np.float32)
    intensity = np.clip(albedo + rng.normal(0.0, intensity_noise, albedo.shape), 0, 1).astype(np.float32)
    return Capture(intensity=intensity, points=points, camera=cam, name="test-scene")


def label_image(scene: Scene, cam: Camera | None = None) -> np.ndarray:
    """(H, W) int32 ground-truth labels of :func:`render`'s top faces (same hit logic): box
    ``k`` is label ``k + 1``, disc ``k`` is ``len(scene.boxes) + k + 1``, the floor 0."""
    return _ray_cast(scene, cam or camera())[3]


def lids_and_a_carton(noise_m: float, corr_px: float, seed: int, slope_deg: float = 0.0
                      ) -> tuple[Capture, Regions, list[int]]:
    """A 0.3 x 0.25 m carton and a 2 x 3 pack of 33 mm lids 1.5 m below the camera, depth noise
    ``noise_m`` correlated over ``corr_px`` pixels (a consumer stereo camera); with
    ``slope_deg`` the lids slope like shoulders instead. Returns the capture, its ground-truth
    regions (the floor one region too) and the lids' region ids."""
    cam = camera(400, 300, 500.0)
    lids = pack(0.15, 0.0, 2, 3, 0.075, 0.033, 0.3)
    scene = Scene(boxes=[BoxTop(-0.2, 0.0, 0.3, 0.25, 0.3)], discs=lids, camera_height_m=1.8)
    cap = render(scene, cam, depth_noise_m=0.0, seed=seed)
    truth = label_image(scene, cam)
    depth = cap.points[..., 2].astype(np.float64)
    if slope_deg:
        for k, d in enumerate(lids):
            on = truth == k + 2
            depth[on] += np.tan(np.radians(slope_deg)) * (cap.points[..., 1][on] - d.y)
    noise = cv2.GaussianBlur(np.random.default_rng(seed).normal(size=depth.shape), (0, 0), max(corr_px, 1e-3))
    depth += noise_m * noise / noise.std()
    rays = cap.points / cap.points[..., 2:3]
    cap = Capture(intensity=cap.intensity, points=(rays * depth[..., None]).astype(np.float32), camera=cam)
    labels = np.where(truth == 0, 99, truth).astype(np.int32)  # the floor: one region too
    return cap, Regions.from_labels(labels, cap), list(range(2, 2 + len(lids)))
