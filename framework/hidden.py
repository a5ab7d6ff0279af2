"""Items the camera could not have seen: an item whose top face, as the camera sees it, lies
mostly inside the top face of an item above it would be hidden by that face. What is detected
there is a lower part of the item above (the shoulders of bottles under their caps) or of
something it covers, not a pickable top."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from framework.geometry import convex_overlap_area
from framework.types import Camera, Item


def _image_polygon(item: Item, camera: Camera) -> np.ndarray | None:
    """(4, 2) float32 counter-clockwise image polygon of ``item``'s top face, or None when it
    does not lie in front of the camera or is degenerate."""
    corners = item.top_corners()
    if not (np.isfinite(corners).all() and (corners[:, 2] > 0).all()):
        return None
    poly = camera.project(corners).astype(np.float32)
    area = float(cv2.contourArea(poly, oriented=True))
    if area == 0.0 or not np.isfinite(area):
        return None
    return poly if area > 0 else poly[::-1].copy()


def find_hidden(items: Sequence[Item], camera: Camera, min_shared: float,
                above_m: float) -> dict[int, tuple[int, float]]:
    """Items to drop as hidden: index -> (index of the item above, shared fraction of its image).

    Item ``i`` is hidden by item ``k`` when at least ``min_shared`` of ``i``'s top face in the
    image lies inside ``k``'s and, along the camera ray through ``i``'s centre, that centre lies
    more than ``above_m`` beyond ``k``'s top-face plane (measured on the ray, so a tilted face is
    compared where it covers ``i``, not at its own centre). Items are visited nearest the camera
    first, and only items kept can hide others, so a chain of covers never drops everything.
    """
    n = len(items)
    if n < 2:
        return {}
    polys = [_image_polygon(it, camera) for it in items]
    centers = np.array([it.center for it in items], dtype=np.float64)
    normals = np.array([np.asarray(it.pose)[:3, 2] for it in items], dtype=np.float64)
    # depth_below[i, k]: how much farther along the ray through item i's centre that centre lies
    # than item k's top-face plane (where the camera would meet k's face first)
    dist = np.linalg.norm(centers, axis=1)
    rays = centers / np.maximum(dist, 1e-12)[:, None]
    along = rays @ normals.T  # [i, k]: cosine of ray i with normal k (negative: k faces the camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        hit = np.einsum("kd,kd->k", centers, normals)[None, :] / along
    depth_below = np.where(along < -1e-6, dist[:, None] - hit, -np.inf)
    kept: list[int] = []
    hidden: dict[int, tuple[int, float]] = {}
    for i in np.argsort(centers[:, 2], kind="stable").tolist():  # nearest the camera first
        pi = polys[i]
        if pi is not None:
            area = float(cv2.contourArea(pi))
            for k in kept:
                pk = polys[k]
                if pk is None or depth_below[i, k] <= above_m:
                    continue
                frac = convex_overlap_area(pi, pk) / area
                if frac >= min_shared:
                    hidden[i] = (k, frac)
                    break
        if i not in hidden:
            kept.append(i)
    return hidden
