"""A grouped bar chart of per-category recognition rates, drawn with OpenCV (pixels, BGR)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

PALETTE_BGR: tuple[tuple[int, int, int], ...] = (
    (180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140),
    (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23))
"""Bar colours, one per config (repeating)."""

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img: np.ndarray, text: str, x: int, y: int, scale: float = 0.45,
          color: tuple[int, int, int] = (40, 40, 40), center: bool = False) -> None:
    if center:
        (w, _), _ = cv2.getTextSize(text, _FONT, scale, 1)
        x -= w // 2
    cv2.putText(img, text, (x, y), _FONT, scale, color, 1, cv2.LINE_AA)


def rate_chart(categories: Sequence[str], series: Sequence[tuple[str, Sequence[float | None]]],
               plot_height_px: int = 300) -> np.ndarray:
    """Draw recognition rates as bars grouped by category.

    Parameters
    ----------
    categories : the K group labels, in order.
    series : per config, its name and K rates in [0, 1] (None: nothing scored, no bar).
    plot_height_px : height of the 0-100 % axis.

    Returns
    -------
    (H, W, 3) uint8 BGR image.
    """
    n = max(1, len(series))
    bar_w = 18
    label_w = max([cv2.getTextSize(c, _FONT, 0.45, 1)[0][0] for c in categories] + [10])
    group_w = max(n * bar_w + 16, label_w + 12)
    left, right, top, bottom = 56, 20, 40 + 18 * ((n + 3) // 4), 40
    width = left + right + group_w * max(1, len(categories))
    width = max(width, 420)
    height = top + plot_height_px + bottom
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    y0 = top + plot_height_px
    for pct in range(0, 101, 20):
        y = y0 - round(plot_height_px * pct / 100)
        cv2.line(img, (left, y), (width - right, y), (225, 225, 225), 1)
        _text(img, f"{pct}%", 8, y + 4, 0.4)
    cv2.line(img, (left, top), (left, y0), (60, 60, 60), 1)
    cv2.line(img, (left, y0), (width - right, y0), (60, 60, 60), 1)
    for k, cat in enumerate(categories):
        gx = left + k * group_w + (group_w - n * bar_w) // 2
        for j, (_, rates) in enumerate(series):
            rate = rates[k]
            if rate is None:
                continue
            x = gx + j * bar_w
            h = round(plot_height_px * float(np.clip(rate, 0.0, 1.0)))
            color = PALETTE_BGR[j % len(PALETTE_BGR)]
            cv2.rectangle(img, (x + 2, y0 - h), (x + bar_w - 2, y0 - 1), color, -1)
        _text(img, cat, left + k * group_w + group_w // 2, y0 + 18, center=True)
    _text(img, "recognition rate (IoU >= 0.5)", left, 18, 0.5)
    for j, (name, _) in enumerate(series):
        x = left + (j % 4) * 170
        y = 36 + 18 * (j // 4)
        color = PALETTE_BGR[j % len(PALETTE_BGR)]
        cv2.rectangle(img, (x, y - 10), (x + 12, y), color, -1)
        _text(img, name[:22], x + 18, y, 0.42)
    return img
