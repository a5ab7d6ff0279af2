"""Ground truth of a rendered scene (FORMATS.md section 2): poses ``camera_from_item``, sizes,
the ``occluded`` flag computed from the rendering, and the ``_tight`` category suffix for
same-type packs that touch exactly aligned. Metres, camera frame (OpenCV)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from framework.types import Camera, GroundTruthItem, top_face_corners
from plugins.synth.assemble import PlacedItem, SceneGeometry
from plugins.synth.render import Render


def projected_polygon_mask(camera: Camera, corners_cam: np.ndarray) -> np.ndarray | None:
    """(H, W) bool mask of a camera-frame polygon's projection, or None when a corner is
    behind the camera."""
    if (corners_cam[:, 2] <= 1e-6).any():
        return None
    uv = camera.project(corners_cam)
    mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
    cv2.fillPoly(mask, [np.round(uv * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def occluded_fraction(item_index: int, placed: PlacedItem, geo: SceneGeometry, rendering: Render) -> float:
    """Share of the item's projected top-face rectangle hidden by another item in front of the
    top-face plane (more than 5 mm closer), or by the image border.

    Parameters
    ----------
    item_index : 0-based index of the item in ``geo.items``.
    """
    cam = geo.camera
    cfw = np.linalg.inv(geo.world_from_camera)
    sx, sy, _ = placed.size_m
    corners_w = top_face_corners(placed.world_from_gt, sx, sy)
    corners_c = corners_w @ cfw[:3, :3].T + cfw[:3, 3]
    uv = cam.project(corners_c)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
    if not inside.all():
        return 1.0
    mask = projected_polygon_mask(cam, corners_c)
    if mask is None or not mask.any():
        return 1.0
    n = placed.world_from_gt[:3, 2]
    p0 = placed.world_from_gt[:3, 3]
    d = rendering.dirs[mask]
    t_plane = (n @ (p0 - rendering.origin)) / (d @ n)
    other = rendering.item[mask]
    hidden = (other > 0) & (other != item_index + 1) & (rendering.t[mask] < t_plane - 0.005)
    return float(hidden.mean())


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def tight_pairs(geo: SceneGeometry, tolerance_m: float) -> set[int]:
    """Indices of shrink-wrapped items touching a same-type pack so that their product lattices
    continue into each other (gap and misalignment both below ``tolerance_m``, yaw within 0.5
    degrees modulo 90): the case where product spacing cannot tell the packs apart."""
    packs = [i for i, p in enumerate(geo.items) if p.model.kind == "shrink_wrap" and len(p.model.products)]
    tight: set[int] = set()
    for a_pos, ia in enumerate(packs):
        A = geo.items[ia]
        pa = np.asarray(A.model.pitch_m)
        for ib in packs[a_pos + 1:]:
            B = geo.items[ib]
            if B.spec.category != A.spec.category:
                continue
            dyaw = math.degrees(_yaw(B.world_from_build) - _yaw(A.world_from_build)) % 90.0
            if min(dyaw, 90.0 - dyaw) > 0.5:
                continue
            if abs(A.world_from_build[2, 3] - B.world_from_build[2, 3]) > tolerance_m:
                continue
            bfa = np.linalg.inv(A.world_from_build)
            prod_b = np.c_[B.model.products, np.zeros(len(B.model.products))] @ B.world_from_build[:3, :3].T \
                + B.world_from_build[:3, 3]
            q = (prod_b @ bfa[:3, :3].T + bfa[:3, 3])[:, :2]
            d2 = np.linalg.norm(q[:, None, :] - A.model.products[None, :, :], axis=2)
            nearest = d2.min()
            if abs(nearest - min(pa)) > tolerance_m and abs(nearest - max(pa)) > tolerance_m:
                continue
            k = q / pa
            k = k - A.model.products[0] / pa
            if np.abs(k - np.round(k)).max() * max(pa) <= tolerance_m:
                tight.update((ia, ib))
    return tight


def ground_truth(geo: SceneGeometry, rendering: Render, occlusion_min_fraction: float,
                 tight_tolerance_m: float) -> list[GroundTruthItem]:
    """The gt.json items of a rendered scene, in scene order (``item-0``, ``item-1``, ...)."""
    cfw = np.linalg.inv(geo.world_from_camera)
    tight = tight_pairs(geo, tight_tolerance_m)
    out = []
    for i, p in enumerate(geo.items):
        occ = occluded_fraction(i, p, geo, rendering) > occlusion_min_fraction
        cat = p.spec.category + ("_tight" if i in tight else "")
        out.append(GroundTruthItem(id=f"item-{i}", category=cat, kind=p.model.kind, pose=cfw @ p.world_from_gt,
                                   size=p.size_m, occluded=bool(occ)))
    return out
