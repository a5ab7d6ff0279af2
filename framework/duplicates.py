"""Items that claim the same top face: two solid items cannot share one surface at one height,
so an item whose top face lies mostly inside another's, at the same level, is a duplicate (e.g.
two merged product tops taken for a carton inside the pack the other tops formed)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from framework.geometry import convex_overlap_area
from framework.types import Item


def _in_plane(item: Item, corners: np.ndarray) -> np.ndarray:
    """(4, 2) float32: camera-frame ``corners`` in ``item``'s top-face frame (x, y)."""
    pose = np.asarray(item.pose, dtype=np.float64)
    local = (corners - pose[:3, 3]) @ pose[:3, :3]
    return local[:, :2].astype(np.float32)


def shared_fraction(inner: Item, outer: Item) -> float:
    """Fraction of ``inner``'s top face, projected into ``outer``'s top-face plane, that lies
    inside ``outer``'s top-face rectangle (0 when either face is degenerate)."""
    a = _in_plane(outer, inner.top_corners())
    area = abs(float(cv2.contourArea(a)))
    if not area > 0.0:
        return 0.0
    hx, hy = outer.size[0] / 2.0, outer.size[1] / 2.0
    b = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]], dtype=np.float64)
    return convex_overlap_area(a, b) / area


def find_duplicates(items: Sequence[Item], min_shared: float, same_level_m: float) -> dict[int, tuple[int, float]]:
    """Items to drop as duplicates: index -> (index of the item kept in its place, shared fraction).

    An item is a duplicate of another when at least ``min_shared`` of its top face lies inside
    the other's top face and the two faces are within ``same_level_m`` along the other's normal.
    The larger face is kept, unless each face lies that much inside the other (the same surface
    found twice): then the higher score is kept. Items are visited largest first, and only kept
    items can displace others, so a chain of containments never drops everything.
    """
    n = len(items)
    if n < 2:
        return {}
    centers = np.array([it.center for it in items], dtype=np.float64)
    normals = np.array([np.asarray(it.pose)[:3, 2] for it in items], dtype=np.float64)
    sizes = np.array([it.size[:2] for it in items], dtype=np.float64)
    radius = 0.5 * np.hypot(sizes[:, 0], sizes[:, 1])
    area = sizes[:, 0] * sizes[:, 1]
    offset = centers[None, :, :] - centers[:, None, :]  # [i, j] = c_j - c_i
    near = np.linalg.norm(offset, axis=2) < radius[:, None] + radius[None, :]
    level = np.abs(np.einsum("ijk,ik->ij", offset, normals)) <= same_level_m  # along i's normal
    candidate = near & level & level.T
    np.fill_diagonal(candidate, False)
    if not candidate.any():
        return {}
    scores = np.array([it.score for it in items], dtype=np.float64)
    order = sorted(range(n), key=lambda i: (-area[i], -scores[i], i))
    kept: list[int] = []
    dropped: dict[int, tuple[int, float]] = {}
    for i in order:
        for k in kept:
            if not candidate[i, k]:
                continue
            inside = shared_fraction(items[i], items[k])
            if inside < min_shared:
                continue
            back = shared_fraction(items[k], items[i])
            if back >= min_shared and scores[i] > scores[k]:
                dropped[k] = (i, back)  # the same face found twice: the better fit wins
                kept.remove(k)
                for j, (by, frac) in list(dropped.items()):
                    if by == k and j != k:
                        dropped[j] = (i, frac)
                break
            dropped[i] = (k, inside)
            break
        if i not in dropped:
            kept.append(i)
    return dropped
