"""Procedural albedo maps and random fields for the synthetic scenes.

A :class:`Texture` is an image laid on an item's x-y plane (item frame, metres), centred on
the item origin, ``texel_m`` metres per texel. Values are albedo (reflectance in [0, 1]) or,
for patch fields, a 0/1 mask. Every random draw comes from the ``rng`` passed in.
"""

from __future__ import annotations

import string
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Texture:
    """An albedo map (or mask) on the item's x-y plane.

    Attributes
    ----------
    image : (H, W) float32; column index grows with +x, row index with -y, so prints read
        correctly seen from above.
    texel_m : texel size, metres.
    """

    image: np.ndarray
    texel_m: float

    def sample(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear lookup at item-frame points.

        Parameters
        ----------
        xy : (N, 2) item-frame x, y in metres.

        Returns
        -------
        (N,) float32; points beyond the map take the nearest border value.
        """
        if xy.shape[0] == 0:
            return np.zeros(0, dtype=np.float32)
        h, w = self.image.shape
        n = xy.shape[0]
        cols = 4096  # remap maps must stay below 32767 rows and columns
        rows = -(-n // cols)
        u = np.zeros(rows * cols, dtype=np.float32)
        v = np.zeros(rows * cols, dtype=np.float32)
        u[:n] = xy[:, 0] / self.texel_m + w / 2.0 - 0.5
        v[:n] = -xy[:, 1] / self.texel_m + h / 2.0 - 0.5
        out = cv2.remap(self.image, u.reshape(rows, cols), v.reshape(rows, cols), interpolation=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(-1)[:n]


def gaussian_field(rng: np.random.Generator, shape: tuple[int, int], corr_px: float) -> np.ndarray:
    """A smooth random field with zero mean and unit standard deviation.

    Parameters
    ----------
    shape : (H, W) output size in texels.
    corr_px : correlation length in texels (>= 1).

    Returns
    -------
    (H, W) float32.
    """
    h, w = shape
    corr = max(float(corr_px), 1.0)
    gh, gw = int(np.ceil(h / corr)) + 3, int(np.ceil(w / corr)) + 3
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(coarse, (int(round(gw * corr)), int(round(gh * corr))), interpolation=cv2.INTER_CUBIC)
    off = int(round(corr))
    field = big[off:off + h, off:off + w]
    if field.shape != (h, w):  # tiny corr rounding: pad by reflection
        field = cv2.copyMakeBorder(field, 0, h - field.shape[0], 0, w - field.shape[1], cv2.BORDER_REFLECT)
    std = float(field.std())
    return ((field - field.mean()) / (std if std > 0 else 1.0)).astype(np.float32)


def patch_mask(rng: np.random.Generator, shape: tuple[int, int], corr_px: float, density: float) -> np.ndarray:
    """Spatially correlated patches covering about ``density`` of the area, with the local
    density itself varying across the map.

    Returns
    -------
    (H, W) float32 in {0, 1}.
    """
    base = gaussian_field(rng, shape, corr_px)
    trend = gaussian_field(rng, shape, corr_px * 4.0)
    field = base + 0.6 * trend
    thr = np.quantile(field, 1.0 - float(np.clip(density, 0.0, 1.0)))
    return (field > thr).astype(np.float32)


def _canvas(size_x_m: float, size_y_m: float, texel_m: float) -> tuple[int, int]:
    return max(int(np.ceil(size_y_m / texel_m)), 4), max(int(np.ceil(size_x_m / texel_m)), 4)


def surface_noise(rng: np.random.Generator, shape: tuple[int, int], base: float, rel_amp: float,
                  corr_px: float) -> np.ndarray:
    """``base`` albedo with smooth and fine relative variation (paper fibre, plastic, concrete)."""
    smooth = gaussian_field(rng, shape, corr_px)
    fine = rng.standard_normal(shape).astype(np.float32)
    return (base * (1.0 + rel_amp * (0.7 * smooth + 0.3 * fine))).astype(np.float32)


def _draw_text_rows(rng: np.random.Generator, img: np.ndarray, texel_m: float, tone: float, rows: int) -> None:
    h, w = img.shape
    canvas = np.zeros((h, w), dtype=np.uint8)
    for _ in range(rows):
        letter_m = rng.uniform(0.006, 0.025)
        scale = max(letter_m / texel_m / 22.0, 0.15)
        n_chars = int(rng.integers(3, 14))
        text = "".join(rng.choice(list(string.ascii_uppercase + string.digits + "  "), n_chars))
        org = (int(rng.uniform(0.0, 0.6) * w), int(rng.uniform(0.1, 1.0) * h))
        thick = max(1, int(round(scale * 1.5)))
        cv2.putText(canvas, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, 255, thick, cv2.LINE_AA)
    alpha = canvas.astype(np.float32) / 255.0
    img[:] = img * (1.0 - alpha) + tone * alpha


def _draw_logos(rng: np.random.Generator, img: np.ndarray, texel_m: float, count: int) -> None:
    h, w = img.shape
    for _ in range(count):
        tone = float(rng.uniform(0.08, 0.9))
        cx, cy = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        ax = max(int(rng.uniform(0.02, 0.12) / texel_m), 2)
        ay = max(int(ax * rng.uniform(0.4, 1.0)), 2)
        if rng.random() < 0.5:
            cv2.ellipse(img, (cx, cy), (ax, ay), float(rng.uniform(0, 180)), 0, 360, tone, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(img, (cx - ax, cy - ay), (cx + ax, cy + ay), tone, -1, cv2.LINE_AA)
        if rng.random() < 0.5:  # outline ring or inner mark: another luminance edge
            cv2.ellipse(img, (cx, cy), (max(ax // 2, 1), max(ay // 2, 1)), 0.0, 0, 360,
                        float(rng.uniform(0.05, 0.95)), max(1, ax // 8), cv2.LINE_AA)


def carton_top(rng: np.random.Generator, size_x_m: float, size_y_m: float, texel_m: float,
               base: float) -> np.ndarray:
    """A printed corrugated-carton top: fibre noise, the flap seam along x, often tape over it,
    logos, text rows and sometimes a shipping label with a bar code.

    Returns
    -------
    (H, W) float32 albedo, texel ``texel_m``.
    """
    h, w = _canvas(size_x_m, size_y_m, texel_m)
    img = surface_noise(rng, (h, w), base, 0.05, 12.0)
    mid = h // 2
    seam_px = max(1, int(round(0.002 / texel_m)))
    img[mid - seam_px // 2: mid - seam_px // 2 + seam_px, :] *= 0.35
    _draw_logos(rng, img, texel_m, int(rng.integers(0, 4)))
    _draw_text_rows(rng, img, texel_m, float(rng.uniform(0.05, 0.25)), int(rng.integers(0, 6)))
    if rng.random() < 0.75:
        tape_px = max(2, int(round(rng.uniform(0.045, 0.075) / texel_m)))
        clear = rng.random() < 0.4
        t0, t1 = max(mid - tape_px // 2, 0), min(mid + tape_px - tape_px // 2, h)
        if clear:
            img[t0:t1, :] = np.clip(img[t0:t1, :] * 1.12, 0.0, 1.0)
        else:
            img[t0:t1, :] = surface_noise(rng, (t1 - t0, w), float(rng.uniform(0.25, 0.5)), 0.03, 8.0)
    if rng.random() < 0.35:
        lw, lh = int(0.1 / texel_m), int(0.15 / texel_m)
        x0, y0 = int(rng.uniform(0, max(w - lw, 1))), int(rng.uniform(0, max(h - lh, 1)))
        img[y0:y0 + lh, x0:x0 + lw] = 0.88
        bars = rng.random(max(lw - 4, 1)) < 0.5
        img[y0 + 2:y0 + lh // 3, x0 + 2:x0 + 2 + bars.size][:, bars] = 0.08
    return np.clip(img, 0.01, 0.98).astype(np.float32)


def printed_top(rng: np.random.Generator, size_x_m: float, size_y_m: float, texel_m: float,
                base: float, logos: int, text_rows: int) -> np.ndarray:
    """A printed surface (sack, product top) of albedo ``base`` with logos and text rows."""
    h, w = _canvas(size_x_m, size_y_m, texel_m)
    img = surface_noise(rng, (h, w), base, 0.04, 10.0)
    _draw_logos(rng, img, texel_m, logos)
    _draw_text_rows(rng, img, texel_m, float(rng.uniform(0.05, 0.3)), text_rows)
    return np.clip(img, 0.01, 0.98).astype(np.float32)


def wood_grain(rng: np.random.Generator, size_x_m: float, size_y_m: float, texel_m: float,
               base: float) -> np.ndarray:
    """Wood boards: grain streaks along x."""
    h, w = _canvas(size_x_m, size_y_m, texel_m)
    streak = gaussian_field(rng, (h, max(w // 16, 4)), 1.5)
    streak = cv2.resize(streak, (w, h), interpolation=cv2.INTER_LINEAR)
    img = base * (1.0 + 0.12 * streak + 0.04 * rng.standard_normal((h, w)).astype(np.float32))
    return np.clip(img, 0.02, 0.95).astype(np.float32)
