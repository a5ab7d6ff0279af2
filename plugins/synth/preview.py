"""A preview image of a capture with its ground truth: the intensity image and a depth colour
map side by side, each with the projected top-face rectangles (green: scored, orange:
occluded, magenta: tight packs) and item numbers. Invalid depth is black."""

from __future__ import annotations

import cv2
import numpy as np

from framework.types import Capture, GroundTruthItem

SCORED, OCCLUDED, TIGHT = (60, 220, 60), (0, 150, 255), (230, 60, 230)
"""BGR outline colours."""


def depth_colormap(points: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR turbo colour map of z (2nd-98th percentile stretch), black = none."""
    z = points[..., 2]
    valid = np.isfinite(z)
    out = np.zeros((*z.shape, 3), dtype=np.uint8)
    if not valid.any():
        return out
    lo, hi = np.percentile(z[valid], [2, 98])
    norm = np.clip((np.where(valid, z, hi) - lo) / max(hi - lo, 1e-6), 0, 1)
    out = cv2.applyColorMap((255 * (1 - norm)).astype(np.uint8), cv2.COLORMAP_TURBO)
    out[~valid] = 0
    return out


def make_preview(capture: Capture, items: list[GroundTruthItem] | tuple[GroundTruthItem, ...],
                 max_panel_width_px: int = 800) -> np.ndarray:
    """(H', 2 W', 3) uint8 BGR preview; panels shrink to at most ``max_panel_width_px`` wide."""
    grey = cv2.cvtColor((np.clip(capture.intensity, 0, 1) * 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    depth = depth_colormap(capture.points)
    f = min(1.0, max_panel_width_px / capture.camera.width)
    size = (int(round(capture.camera.width * f)), int(round(capture.camera.height * f)))
    panels = [cv2.resize(p, size, interpolation=cv2.INTER_AREA) for p in (grey, depth)]
    for i, it in enumerate(items):
        uv = capture.camera.project(it.top_corners()) * f
        color = TIGHT if it.category.endswith("_tight") else (OCCLUDED if it.occluded else SCORED)
        pts = np.round(uv * 16).astype(np.int32).reshape(-1, 1, 2)
        for p in panels:
            cv2.polylines(p, [pts], True, color, 1, cv2.LINE_AA, shift=4)
            c = uv.mean(axis=0)
            cv2.putText(p, str(i), (int(c[0]) - 4, int(c[1]) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, color, 1,
                        cv2.LINE_AA)
    return np.concatenate(panels, axis=1)
