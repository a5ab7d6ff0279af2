"""The peer baseline: what a user would write with Open3D alone to find box-like items in one
top-down capture, run on the same captures as depal so both can be scored and timed side by side.

Steps: points of the organised map (valid pixels only) -> voxel downsample -> drop the dominant
plane (the floor) and everything less than ``min_height_m`` above it (pallet deck, clutter) ->
``cluster_dbscan`` -> per cluster ``segment_plane`` (the top face) -> a min-area rectangle in
that plane -> an :class:`~framework.types.Item` with the FORMATS.md pose (origin at the top-face
centre, +z the top face's normal towards the camera, +x along the longer side).

Metres and degrees; camera frame (OpenCV: x right, y down, z forward); seeded Open3D RANSAC.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, TypeVar

import cv2
import numpy as np
import open3d as o3d
from pydantic import Field

from framework.stages import StageParams
from framework.types import Capture, Item, Result

PEER_NAME = "open3d_baseline"
"""Name of the baseline in reports and in every item's ``stages``."""
PEER_TIMING_KEYS: tuple[str, ...] = ("cloud", "voxel", "floor", "cluster", "fit", "total")

T = TypeVar("T")


class PeerParams(StageParams):
    """Parameters a competent Open3D user would pick for a pallet seen from 2-3 m."""

    voxel_m: float = Field(default=0.008, gt=0.0, le=0.1)
    """Voxel size of the downsampling (8 mm: ~6 px at 2.8 m with fx 2030)."""
    floor_distance_m: float = Field(default=0.015, gt=0.0, le=0.2)
    """RANSAC inlier distance of the dominant (floor) plane."""
    floor_iterations: int = Field(default=1000, ge=10, le=100_000)
    """RANSAC iterations of the floor plane."""
    min_height_m: float = Field(default=0.18, ge=0.0, le=3.0)
    """Points lower than this above the floor are dropped (EUR pallet deck: 0.144 m)."""
    cluster_eps_m: float = Field(default=0.012, gt=0.0, le=0.5)
    """DBSCAN neighbourhood radius (1.5 voxels: gaps wider than ~12 mm split clusters; chosen
    with ``voxel_m`` and ``cluster_min_points`` on six table1 scenes of seed 0)."""
    cluster_min_points: int = Field(default=7, ge=1, le=10_000)
    """DBSCAN core-point neighbour count, self included (a flat surface's voxel lattice gives 9
    within 1.5 voxels, so every interior point of a clean surface is a core point)."""
    plane_distance_m: float = Field(default=0.008, gt=0.0, le=0.1)
    """RANSAC inlier distance of each cluster's top-face plane."""
    plane_iterations: int = Field(default=300, ge=10, le=100_000)
    """RANSAC iterations per cluster."""
    max_tilt_deg: float = Field(default=30.0, gt=0.0, le=90.0)
    """Top faces tilted more than this from the floor plane are rejected."""
    min_area_m2: float = Field(default=0.004, ge=0.0, le=1.0)
    """Rectangles smaller than this are rejected (fragments)."""
    min_side_m: float = Field(default=0.04, ge=0.0, le=1.0)
    """Rectangles with a side shorter than this are rejected (slivers)."""
    rectangle_from: Literal["cluster", "plane_inliers"] = "cluster"
    """Points whose footprint in the top plane gives the rectangle: the whole cluster (the outline
    seen from above, right for packs whose plane is only the caps) or only the plane's inliers."""
    box_inlier_share: float = Field(default=0.5, ge=0.0, le=1.0)
    """A cluster whose plane holds at least this share of its points is reported as a ``box``,
    otherwise as ``shrink_wrap``."""


@dataclass(frozen=True)
class Rectangle:
    """A rectangle in a plane: centre (3,), unit axes x (3,) (longer side) and z (3,) (normal
    towards the camera), extents ``size_x >= size_y`` in metres."""

    center: np.ndarray
    axis_x: np.ndarray
    normal: np.ndarray
    size_x: float
    size_y: float

    def pose(self) -> np.ndarray:
        """(4, 4) camera_from_item: columns x, y = z cross x, z, origin at the centre."""
        y = np.cross(self.normal, self.axis_x)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = self.axis_x, y, self.normal, self.center
        return pose


def valid_points(capture: Capture) -> np.ndarray:
    """(N, 3) float32 camera-frame points of the valid pixels of ``capture``."""
    pts = capture.points.reshape(-1, 3)
    return np.ascontiguousarray(pts[capture.valid.ravel()], dtype=np.float32)


def voxel_down_sample(points: np.ndarray, voxel_m: float) -> o3d.t.geometry.PointCloud:
    """Voxel-grid downsampling of (N, 3) points (mean per occupied voxel) as a tensor cloud.

    The legacy implementation is used: on 1.3 M points it is ~3x faster than the tensor one.
    """
    legacy = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    down = np.asarray(legacy.voxel_down_sample(voxel_m).points, dtype=np.float32)
    return o3d.t.geometry.PointCloud(o3d.core.Tensor(down))


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) spanning the plane orthogonal to unit ``normal`` (3,)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def towards_camera(plane: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Unit normal (3,) of ``plane`` (a, b, c, d) oriented towards the camera at the origin from
    ``point`` (3,) on the plane."""
    n = np.asarray(plane[:3], dtype=np.float64)
    n /= np.linalg.norm(n)
    return -n if float(n @ point) > 0 else n


def min_area_rectangle(points: np.ndarray, normal: np.ndarray, on_plane: np.ndarray) -> Rectangle:
    """The min-area rectangle of ``points`` (N, 3) projected along ``normal`` (3,, unit) onto the
    plane through ``on_plane`` (3,).

    Returns a :class:`Rectangle` whose centre lies in that plane and whose x axis is the longer side.
    """
    e1, e2 = plane_basis(normal)
    rel = np.asarray(points, dtype=np.float64) - on_plane
    uv = np.stack([rel @ e1, rel @ e2], axis=1).astype(np.float32)
    (cu, cv), (w, h), angle = cv2.minAreaRect(uv)
    a = np.radians(angle)
    d1 = np.cos(a) * e1 + np.sin(a) * e2
    d2 = -np.sin(a) * e1 + np.cos(a) * e2
    axis, sx, sy = (d1, w, h) if w >= h else (d2, h, w)
    center = on_plane + cu * e1 + cv * e2
    return Rectangle(center=center, axis_x=axis / np.linalg.norm(axis), normal=normal, size_x=float(sx),
                     size_y=float(sy))


def _timed(timing: dict[str, float], key: str, fn: Callable[[], T]) -> T:
    t0 = time.perf_counter()
    out = fn()
    timing[key] = timing.get(key, 0.0) + (time.perf_counter() - t0) * 1000.0
    return out


class Open3DBaseline:
    """The Open3D-only pipeline described in the module docstring; ``run`` returns a Result."""

    name = PEER_NAME

    def __init__(self, params: PeerParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else PeerParams()
        self.seed = int(seed)

    def run(self, capture: Capture) -> Result:
        """Find the items of one capture; ``timing_ms`` has one entry per step and ``total``."""
        p = self.params
        timing: dict[str, float] = {}
        t0 = time.perf_counter()
        o3d.utility.random.seed(self.seed)
        pts = _timed(timing, "cloud", lambda: valid_points(capture))
        if pts.shape[0] < 3:
            timing["total"] = (time.perf_counter() - t0) * 1000.0
            return Result(items=(), timing_ms=timing, scene=capture.name)
        down = _timed(timing, "voxel", lambda: voxel_down_sample(pts, p.voxel_m))
        above, up = _timed(timing, "floor", lambda: self._above_floor(down))
        labels = _timed(timing, "cluster", lambda: self._clusters(above))
        items = _timed(timing, "fit", lambda: self._fit_all(above, labels, up))
        timing["total"] = (time.perf_counter() - t0) * 1000.0
        return Result(items=tuple(items), timing_ms=timing, scene=capture.name)

    def _above_floor(self, down: o3d.t.geometry.PointCloud) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) float64 points more than ``min_height_m`` above the dominant plane, and that
        plane's unit normal (3,) towards the camera ("up")."""
        p = self.params
        xyz = down.point.positions.numpy().astype(np.float64)
        if xyz.shape[0] < 3:
            return xyz, np.array([0.0, 0.0, -1.0])
        plane, _ = down.segment_plane(p.floor_distance_m, 3, p.floor_iterations)
        plane = plane.numpy().astype(np.float64)
        scale = np.linalg.norm(plane[:3])
        up = towards_camera(plane, xyz.mean(axis=0))
        height = xyz @ up + plane[3] / scale * float(np.sign(plane[:3] @ up))
        return xyz[height > max(p.min_height_m, p.floor_distance_m)], up

    def _clusters(self, xyz: np.ndarray) -> np.ndarray:
        """(M,) int cluster label per point (-1 = noise)."""
        if xyz.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(xyz.astype(np.float32)))
        return pcd.cluster_dbscan(self.params.cluster_eps_m, self.params.cluster_min_points, False).numpy()

    def _fit_all(self, xyz: np.ndarray, labels: np.ndarray, up: np.ndarray) -> list[Item]:
        items = []
        for k in range(int(labels.max()) + 1 if labels.size else 0):
            item = self._fit(xyz[labels == k], k, up)
            if item is not None:
                items.append(item)
        items.sort(key=lambda it: -float(it.center @ up))  # highest top face first
        return items

    def _fit(self, pts: np.ndarray, k: int, up: np.ndarray) -> Item | None:
        p = self.params
        if pts.shape[0] < max(3, p.cluster_min_points):
            return None
        pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts.astype(np.float32)))
        o3d.utility.random.seed(self.seed + k)
        plane, inl = pcd.segment_plane(p.plane_distance_m, 3, p.plane_iterations)
        inl = inl.numpy()
        if inl.size < 3:
            return None
        plane = plane.numpy().astype(np.float64)
        inliers = pts[inl]
        normal = towards_camera(plane, inliers.mean(axis=0))
        if np.degrees(np.arccos(np.clip(float(normal @ up), -1.0, 1.0))) > p.max_tilt_deg:
            return None
        on_plane = inliers.mean(axis=0)
        src = pts if p.rectangle_from == "cluster" else inliers
        rect = min_area_rectangle(src, normal, on_plane)
        if rect.size_y < p.min_side_m or rect.size_x * rect.size_y < p.min_area_m2:
            return None
        share = inl.size / pts.shape[0]
        kind = "box" if share >= p.box_inlier_share else "shrink_wrap"
        return Item(kind=kind, pose=rect.pose(), size=(rect.size_x, rect.size_y), score=float(share),
                    label=f"cluster-{k}", stages={"peer": PEER_NAME})
