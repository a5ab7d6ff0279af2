"""Scenes for the benchmark: random scenes of the synthetic source, benchmark layouts (grids of
cartons and packs with a chosen item count) rendered at any resolution, or a dataset directory.

The synthetic source is reached through the stage registry (``scene_source`` / ``synthetic``)
and layouts are handed to it as layout YAML files (the source's public input), so this module
does not import the plugin. Resolutions other than the sensor's 1280x1024 keep its horizontal
field of view: the focal length scales with the image width (the source's rule), so a 4:3 image
sees about 6 % less vertically than a 5:4 one; the benchmark layouts fit inside either.
Metres, pallet frame of the layout format (origin on the floor below the pallet centre, +z up).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from framework.errors import DepalError
from framework.registry import StageRegistry
from framework.types import Capture, GroundTruthItem

GRID_AREA_M = (1.3, 0.9)
"""Area (x, y) a benchmark grid covers: the EUR pallet's 1.2 x 0.8 m deck plus a 5 cm overhang
on each side, so that the cartons of a 48-item grid are still larger than the default
classifier's smallest box top (0.016 m^2)."""
ITEM_GAP_M = 0.02
"""Clearance between neighbouring items of a benchmark grid (clearly separated items)."""
CAMERA_DISTANCE_M = 2.8
"""Camera height above the highest item top."""


@dataclass(frozen=True, eq=False)
class BenchScene:
    """One capture to time, with its ground truth (empty when none is known)."""

    name: str
    capture: Capture
    ground_truth: tuple[GroundTruthItem, ...]


def parse_resolution(text: str) -> tuple[int, int]:
    """``"WxH"`` -> (W, H); a :class:`DepalError` naming the value otherwise."""
    parts = text.lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise DepalError(f"--resolution: expected WIDTHxHEIGHT such as 1280x1024, got {text!r}") from None
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise DepalError(f"--resolution: width and height must be within 16..8192, got {text!r}")
    return w, h


def grid_shape(n_items: int) -> tuple[int, int]:
    """(columns along x, rows along y) of a grid holding ``n_items`` on ``GRID_AREA_M``: the exact
    factorisation with the squarest cells (4 -> 2x2, 16 -> 4x4, 48 -> 8x6), else (for counts
    such as primes) a near-square grid with its last cells left empty."""
    if n_items < 1:
        raise DepalError(f"--items: need at least 1 item, got {n_items}")

    def skew(nx: int, ny: int) -> float:
        return abs(math.log((GRID_AREA_M[0] / nx) / (GRID_AREA_M[1] / ny)))

    exact = [(nx, n_items // nx) for nx in range(1, n_items + 1) if n_items % nx == 0]
    best = min(exact, key=lambda s: skew(*s))
    if skew(*best) <= math.log(2.0):
        return best
    ny = max(1, round(math.sqrt(n_items / (GRID_AREA_M[0] / GRID_AREA_M[1]))))
    return math.ceil(n_items / ny), ny


def _pack_spec(category: str, cell: tuple[float, float], rng: np.random.Generator) -> dict[str, Any]:
    """A cans or bottles pack filling a cell: 2-4 products per side, diameter to fit."""
    free = (cell[0] - ITEM_GAP_M, cell[1] - ITEM_GAP_M)
    gx, gy = (int(np.clip(math.floor(f / 0.07), 2, 4)) for f in free)
    d = round(min(free[0] / gx, free[1] / gy, 0.095) - 0.001, 4)
    if d <= 0.045:
        raise DepalError(f"--items: too many items for the pallet (pack cells of {cell[0]:.3f} m)")
    spec: dict[str, Any] = {"category": category, "grid": [gx, gy], "diameter_m": d, "gap_m": 0.001}
    if category == "bottles":
        spec.update(height_m=round(float(rng.uniform(0.22, 0.3)), 3), cap_diameter_m=round(min(0.03, 0.45 * d), 4))
    else:
        spec.update(height_m=round(float(rng.uniform(0.11, 0.17)), 3))
    return spec


def bench_layout(n_items: int, resolution: tuple[int, int], seed: int = 0) -> dict[str, Any]:
    """Layout data (the synthetic source's layout YAML schema) of ``n_items`` items in a grid on
    a EUR pallet: cartons and packs (cans, bottles) alternating like a checkerboard, each cell's
    item ``ITEM_GAP_M`` clear of its neighbours, heights and small yaws drawn from ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, n_items]))
    nx, ny = grid_shape(n_items)
    cell = (GRID_AREA_M[0] / nx, GRID_AREA_M[1] / ny)
    items: list[dict[str, Any]] = []
    for k in range(n_items):
        i, j = k % nx, k // nx
        pos = [round(-GRID_AREA_M[0] / 2 + (i + 0.5) * cell[0], 4), round(-GRID_AREA_M[1] / 2 + (j + 0.5) * cell[1], 4)]
        if (i + j) % 2 == 0:
            size = [round(cell[0] - ITEM_GAP_M, 4), round(cell[1] - ITEM_GAP_M, 4),
                    round(float(rng.uniform(0.2, 0.35)), 3)]
            spec = {"category": "box", "size_m": size, "yaw_deg": round(float(rng.uniform(-1.5, 1.5)), 2)}
        else:
            spec = _pack_spec("cylinders" if (k // 2) % 2 else "bottles", cell, rng)
        spec["position_m"] = pos
        spec["appearance_seed"] = int(rng.integers(0, 2**31 - 1))
        items.append(spec)
    return {"name": f"bench {n_items} items at {resolution[0]}x{resolution[1]}", "seed": int(seed),
            "camera": {"sensor": "structured_light", "resolution_px": list(resolution),
                       "distance_m": CAMERA_DISTANCE_M, "target_m": [0.0, 0.0], "tilt_deg": [1.0, -0.5]},
            "pallet": "eur", "items": items}


def _source_class(registry: StageRegistry) -> Any:
    return registry.get("scene_source", "synthetic").cls


def render_layout_data(registry: StageRegistry, layout: dict[str, Any], name: str, seed: int = 0) -> BenchScene:
    """Render layout data through the synthetic source (via a temporary layout YAML file)."""
    cls = _source_class(registry)
    with tempfile.TemporaryDirectory(prefix="depal-bench-") as tmp:
        path = Path(tmp) / "layout.yaml"
        path.write_text(yaml.safe_dump(layout, sort_keys=False), encoding="utf-8")
        scene = cls(cls.Params(layout_file=str(path)), seed=seed).generate(0)
    cap = scene.capture
    capture = Capture(intensity=cap.intensity, points=cap.points, camera=cap.camera, name=name, source="synthetic")
    return BenchScene(name=name, capture=capture, ground_truth=tuple(scene.ground_truth))


def random_scenes(registry: StageRegistry, count: int, seed: int = 0, mix: str = "table1",
                  scale: float = 1.0) -> list[BenchScene]:
    """``count`` random scenes of a synthetic mix (scene i of source seed ``seed``)."""
    from pydantic import ValidationError

    cls = _source_class(registry)
    try:
        params = cls.Params(mix=mix, scale=scale)
    except ValidationError as exc:
        raise DepalError(f"--mix/--scene-scale: {exc.errors()[0]['msg']}") from None
    source = cls(params, seed=seed)
    out = []
    for i in range(count):
        scene = source.generate(i)
        out.append(BenchScene(name=scene.capture.name, capture=scene.capture, ground_truth=tuple(scene.ground_truth)))
    return out


def dataset_scenes(dataset_dir: str | Path, count: int | None) -> list[BenchScene]:
    """The first ``count`` scenes (capture + gt.json) of a dataset directory, sorted by name."""
    from framework.evaluation import find_scenes
    from framework.io import load_capture

    scenes, _ = find_scenes(dataset_dir, limit=count)
    return [BenchScene(name=s.name, capture=load_capture(s.path), ground_truth=s.gt) for s in scenes]


def sweep_scenes(registry: StageRegistry, resolutions: Sequence[tuple[int, int]], items: Sequence[int],
                 base_resolution: tuple[int, int], base_items: int, seed: int = 0
                 ) -> tuple[list[BenchScene], list[BenchScene]]:
    """The size sweep (the ``base_items`` layout at every resolution) and the item sweep (every
    item count at ``base_resolution``)."""
    by_res = [render_layout_data(registry, bench_layout(base_items, r, seed), f"bench-{base_items}-{r[0]}x{r[1]}",
                                 seed) for r in resolutions]
    by_items = [render_layout_data(registry, bench_layout(n, base_resolution, seed),
                                   f"bench-{n}-{base_resolution[0]}x{base_resolution[1]}", seed) for n in items]
    return by_res, by_items
