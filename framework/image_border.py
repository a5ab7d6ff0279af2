"""Items cut by the edge of the view: a top face that reaches the image border is only partly
seen, so its size and centre are those of the visible part, not of the item (at close range
the pallet's deck boards and the loads beside it run out of the picture). Such an item is not
offered; it is reported with the reason."""

from __future__ import annotations

import numpy as np

from framework.types import Camera, Item


def border_overlap_px(item: Item, camera: Camera, margin_m: float) -> float | None:
    """How far (pixels) ``item``'s projected top face reaches into the band of ``margin_m`` at
    its corners' depth along the image border, or None when it stays clear of it.

    The band is ``margin_m`` converted to pixels at the nearest corner's depth (at least one
    pixel): a face fitted to pixels that end at the border always reaches into it.
    """
    corners = item.top_corners()
    z = corners[:, 2]
    if not (np.isfinite(corners).all() and (z > 0).all()):
        return None
    uv = camera.project(corners)
    f = float(np.sqrt(camera.fx * camera.fy))
    band = max(1.0, margin_m * f / float(z.min()))
    gap = min(float(uv[:, 0].min()), float(uv[:, 1].min()),
              camera.width - 1 - float(uv[:, 0].max()), camera.height - 1 - float(uv[:, 1].max()))
    return band - gap if gap < band else None
