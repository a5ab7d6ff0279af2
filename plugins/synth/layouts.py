"""Scene layouts: the exact description of one synthetic scene (camera, pallet, items), read
from hand-written YAML files or sampled at random from a named *mix*.

Pallet frame: origin on the floor below the pallet centre, +z up, +x along the pallet's
1.2 m side; metres and degrees. An item's ``position_m`` is the centre of its footprint
(the bounding rectangle of its outline seen from above), ``yaw_deg`` the angle of its longer
side from +x. Items are placed in list order; an item without ``base_z_m`` rests on the
highest pallet board or earlier item under its footprint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from framework.config import describe_validation_error, format_loc, parse_yaml
from framework.errors import ConfigError
from framework.registry import did_you_mean
from plugins.synth.sensor import SENSOR_PROFILES, camera_for

CATEGORY_KIND: dict[str, str] = {
    "case": "box", "box": "box", "boxes": "box", "grains": "box",
    "packs": "shrink_wrap", "paper_rolls": "shrink_wrap", "cylinders": "shrink_wrap", "bottles": "shrink_wrap",
    "lying_cylinders": "box",
}
"""Every category and the physical kind (FORMATS.md) its items have."""
CATEGORIES: tuple[str, ...] = tuple(CATEGORY_KIND)
Category = Literal["case", "box", "boxes", "grains", "packs", "paper_rolls", "cylinders", "bottles",
                   "lying_cylinders"]
ROUND_PRODUCTS = ("paper_rolls", "cylinders", "bottles")
LYING_STYLES = ("keg", "drum", "paper_roll", "film_roll")
"""Kinds of cylinder lying on its side (category ``lying_cylinders``)."""
PRODUCT_MAX_DIAMETER_M = 0.3
"""Largest diameter of a product in a pack (paper_rolls, cylinders, bottles)."""

EUR_PALLET_M = (1.2, 0.8, 0.144)
"""EUR pallet length, width and height."""


class LayoutError(ConfigError):
    """A layout file is invalid; the message names the file, the field and its line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class CameraSpec(_Strict):
    """Where the sensor is and which sensor it is."""

    sensor: str = "structured_light"
    """Sensor profile (see ``depal synth --help``)."""
    resolution_px: tuple[int, int] | None = None
    """Image [width, height]; default: the profile's first resolution."""
    distance_m: float = Field(default=2.8, ge=0.3, le=6.0)
    """Height of the camera centre above the highest item top."""
    target_m: tuple[float, float] = (0.0, 0.0)
    """Pallet-frame x, y the optical axis points at (at the height of the highest item top)."""
    tilt_deg: tuple[float, float] = (0.0, 0.0)
    """Rotation of the camera about its own x and y axes away from straight down."""
    yaw_deg: float = Field(default=0.0, ge=-360.0, le=360.0)
    """Rotation of the image x axis from the pallet +x axis, about the vertical."""

    @model_validator(mode="after")
    def _check(self) -> CameraSpec:
        if self.sensor not in SENSOR_PROFILES:
            names = list(SENSOR_PROFILES)
            raise ValueError(f"unknown sensor {self.sensor!r}{did_you_mean(self.sensor, names)}; "
                             f"available: {', '.join(names)}")
        if any(abs(t) > 10.0 for t in self.tilt_deg):
            raise ValueError("tilt_deg: each tilt must be within +-10 degrees")
        if self.resolution_px is not None and min(self.resolution_px) < 16:
            raise ValueError("resolution_px: width and height must be >= 16")
        return self


class ItemSpec(_Strict):
    """One item (or, for ``boxes`` with a ``grid``, a block of identical cartons)."""

    category: Category
    """What the item is; its kind follows (case, box, boxes, grains: box; the rest: shrink_wrap)."""
    position_m: tuple[float, float]
    """Pallet-frame x, y of the footprint centre."""
    yaw_deg: float = Field(default=0.0, ge=-360.0, le=360.0)
    """Angle of the item's longer side from the pallet +x axis."""
    tilt_deg: tuple[float, float] = (0.0, 0.0)
    """Small tilt of the item about its own x and y axes (e.g. resting unevenly), each <= 5."""
    base_z_m: float | None = Field(default=None, ge=0.0, le=3.0)
    """Height of the item's bottom above the floor; default: rests on what is below it."""
    size_m: tuple[float, float, float] | None = None
    """case, box, grains: [x, y, height]; boxes: one carton's [x, y, height]."""
    grid: tuple[int, int] | None = None
    """Products along x and y in a pack (packs, paper_rolls, cylinders, bottles); cartons for boxes."""
    product_m: tuple[float, float, float] | None = None
    """packs: one carton product's [x, y, height]."""
    diameter_m: float | None = Field(default=None, gt=0.02, le=1.0)
    """paper_rolls, cylinders, bottles: product diameter (at most 0.3); lying_cylinders: the
    cylinder's diameter (its height lying on its side)."""
    length_m: float | None = Field(default=None, gt=0.05, le=2.0)
    """lying_cylinders: length along the axis (the axis lies along the item's x)."""
    style: Literal["keg", "drum", "paper_roll", "film_roll"] | None = None
    """lying_cylinders: a stainless keg (rolling rings, chimes), a steel drum (rolling hoops,
    rolled ends; the default), a paper roll or a stretch-film roll (on a cardboard core)."""
    height_m: float | None = Field(default=None, gt=0.03, le=0.6)
    """paper_rolls, cylinders, bottles: product height (bottles: bottom to cap top)."""
    cap_diameter_m: float = Field(default=0.03, ge=0.02, le=0.05)
    """bottles: cap diameter."""
    core_diameter_m: float = Field(default=0.045, ge=0.02, le=0.08)
    """paper_rolls: diameter of the cardboard core (the hole in the ring)."""
    gap_m: float = Field(default=0.0, ge=0.0, le=0.05)
    """Gap between neighbouring products of a pack, or between the cartons of a boxes grid."""
    albedo: float | None = Field(default=None, ge=0.02, le=0.95)
    """Reflectance of the main surface (carton, lid, cap, sack); default: drawn from the seed."""
    film_density: float | None = Field(default=None, ge=0.0, le=1.0)
    """Shrink-wrap: fraction of the film that returns a measurement; default: drawn."""
    appearance_seed: int | None = Field(default=None, ge=0)
    """Seed of the print, colours and film patches; same-type products share it."""

    @model_validator(mode="after")
    def _check(self) -> ItemSpec:
        need: dict[str, tuple[str, ...]] = {
            "case": ("size_m",), "box": ("size_m",), "grains": ("size_m",), "boxes": ("size_m",),
            "packs": ("grid", "product_m"), "paper_rolls": ("grid", "diameter_m", "height_m"),
            "cylinders": ("grid", "diameter_m", "height_m"), "bottles": ("grid", "diameter_m", "height_m"),
            "lying_cylinders": ("diameter_m", "length_m"),
        }
        missing = [f for f in need[self.category] if getattr(self, f) is None]
        if missing:
            raise ValueError(f"category {self.category!r} needs {', '.join(missing)}")
        for name in ("size_m", "product_m"):
            vals = getattr(self, name)
            if vals is not None and not all(0.01 <= v <= 2.0 for v in vals):
                raise ValueError(f"{name}: every extent must be within 0.01..2.0 m, got {list(vals)}")
        for name in ("length_m", "style"):
            if getattr(self, name) is not None and self.category != "lying_cylinders":
                raise ValueError(f"{name} is for lying_cylinders only, not {self.category!r}")
        if self.category in ROUND_PRODUCTS and self.diameter_m is not None and \
                self.diameter_m > PRODUCT_MAX_DIAMETER_M:
            raise ValueError(f"diameter_m: a {self.category} product is at most {PRODUCT_MAX_DIAMETER_M} m wide, "
                             f"got {self.diameter_m}")
        if self.grid is not None and not all(1 <= g <= 12 for g in self.grid):
            raise ValueError(f"grid: counts must be within 1..12, got {list(self.grid)}")
        if any(abs(t) > 5.0 for t in self.tilt_deg):
            raise ValueError("tilt_deg: each tilt must be within +-5 degrees")
        if self.category == "bottles" and self.diameter_m is not None and self.cap_diameter_m >= self.diameter_m:
            raise ValueError("cap_diameter_m must be smaller than diameter_m")
        if self.category == "paper_rolls" and self.diameter_m is not None and \
                self.core_diameter_m >= self.diameter_m - 0.01:
            raise ValueError("core_diameter_m must be at least 10 mm smaller than diameter_m")
        return self


class Layout(_Strict):
    """One exact scene."""

    name: str = ""
    """Free text."""
    seed: int = Field(default=0, ge=0)
    """Seed of the appearance draws not fixed in the items, and of the sensor noise."""
    camera: CameraSpec = Field(default_factory=CameraSpec)
    """The sensor and its pose."""
    pallet: Literal["eur", "none"] = "eur"
    """EUR pallet (1.2 x 0.8 x 0.144 m, deck boards with gaps) on the floor, or items on the floor."""
    items: list[ItemSpec] = Field(default_factory=list)
    """The items, placed in order (later ones may rest on earlier ones)."""


# -- geometry of specs ---------------------------------------------------------------------------
def outline_m(spec: ItemSpec) -> tuple[float, float]:
    """Extents (along the spec's own x, y before yaw) of the footprint's bounding rectangle."""
    if spec.category in ("case", "box", "grains") or (spec.category == "boxes" and spec.grid is None):
        return spec.size_m[0], spec.size_m[1]
    if spec.category == "lying_cylinders":
        return spec.length_m, spec.diameter_m
    nx, ny = spec.grid
    if spec.category == "boxes":
        return nx * spec.size_m[0] + (nx - 1) * spec.gap_m, ny * spec.size_m[1] + (ny - 1) * spec.gap_m
    px, py = (spec.product_m[0], spec.product_m[1]) if spec.category == "packs" else (spec.diameter_m,) * 2
    return nx * px + (nx - 1) * spec.gap_m, ny * py + (ny - 1) * spec.gap_m


def height_of(spec: ItemSpec) -> float:
    """Height of the item from its bottom to its top face."""
    if spec.category == "packs":
        return spec.product_m[2]
    if spec.category in ROUND_PRODUCTS:
        return spec.height_m
    if spec.category == "lying_cylinders":
        return spec.diameter_m
    return spec.size_m[2]


def rect_corners(center: np.ndarray, yaw_rad: float, ext: tuple[float, float]) -> np.ndarray:
    """(4, 2) corners of an oriented rectangle with full extents ``ext``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    hx, hy = ext[0] / 2.0, ext[1] / 2.0
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center, dtype=np.float64)


def rects_overlap(a: np.ndarray, b: np.ndarray, tol_m: float = 1e-6) -> bool:
    """Whether two convex quads (4, 2) interpenetrate by more than ``tol_m`` (separating axes).

    Touching counts as not overlapping; a negative ``tol_m`` demands that much clearance."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        sep = np.maximum(pb.min(0) - pa.max(0), pa.min(0) - pb.max(0))
        if (sep > -tol_m).any():
            return False
    return True


# -- YAML files ----------------------------------------------------------------------------------
def _line_of(text: str, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the YAML node at a pydantic location, or None."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    line = None
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            nxt = next(((k, v) for k, v in node.value if k.value == str(key)), None)
            if nxt is None:
                break
            line = nxt[0].start_mark.line + 1
            node = nxt[1]
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            node = node.value[key]
            line = node.start_mark.line + 1
        else:
            break
    return line


def _fields_of(loc: tuple[Any, ...]) -> list[str]:
    model: type[BaseModel] = Layout
    for key in loc:
        if isinstance(key, int):
            continue
        info = model.model_fields.get(str(key))
        if info is None:
            return []
        ann = info.annotation
        inner = getattr(ann, "__args__", ())
        nxt = next((a for a in (ann, *inner) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if nxt is None:
            return []
        model = nxt
    return list(model.model_fields)


def layout_from_data(data: Any, path: str, text: str = "") -> Layout:
    """Validate layout data; errors name ``path``, the dotted field and its line."""
    try:
        return Layout.model_validate(data)
    except ValidationError as exc:
        loc, msg = describe_validation_error(exc, _fields_of, noun="field")
        line = _line_of(text, loc) if text else None
        where = format_loc(loc) + (f" (line {line})" if line else "")
        raise LayoutError(msg, path, where) from None


def load_layout(path: str | Path) -> Layout:
    """Read and validate a layout YAML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LayoutError("layout file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LayoutError(f"cannot read: {exc}", path) from None
    try:
        data = parse_yaml(text, str(path))
    except ConfigError as exc:
        raise LayoutError(exc.detail, path, exc.location) from None
    return layout_from_data(data, str(path), text)


def layout_to_yaml(layout: Layout) -> str:
    """The layout as YAML that :func:`load_layout` reads back to an equal layout."""
    data = layout.model_dump(mode="json", exclude_defaults=False)
    data["items"] = [{k: v for k, v in it.items() if v is not None} for it in data["items"]]
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110)


# -- mixes ---------------------------------------------------------------------------------------
TABLE1_ITEMS: dict[str, int] = {"case": 33, "box": 243, "boxes": 328, "grains": 213, "packs": 328,
                                "paper_rolls": 154, "cylinders": 418, "bottles": 435}
"""Scored items per category over the paper's 175 scenes (its Table 1)."""


@dataclass(frozen=True)
class Mix:
    """A named recipe for random scenes."""

    name: str
    description: str
    scenes: int
    """Default number of scenes."""
    weights: dict[str, float]
    """Target share of items per category."""
    sensors: dict[str, float] = field(default_factory=lambda: {"structured_light": 1.0})
    """Probability of each sensor profile per scene."""
    two_layer_prob: float = 0.5
    """Chance of a partial second layer on top of the first."""
    tight_prob: float = 0.08
    """Chance that a block of same-type packs touches exactly aligned (the paper's failure case)."""
    partial_prob: float = 0.2
    """Chance that the first layer is partly unloaded already (items removed)."""
    area_scale: float = 1.0
    """Fraction of the pallet area the first layer may use."""


def _norm(w: dict[str, float]) -> dict[str, float]:
    total = sum(w.values())
    return {k: v / total for k, v in w.items()}


MIXES: dict[str, Mix] = {m.name: m for m in (
    Mix("table1", "the default benchmark: the paper's category mix (Table 1), structured light 2.4-3.2 m",
        175, _norm({k: float(v) for k, v in TABLE1_ITEMS.items()})),
    Mix("tight", "same-type packs touching exactly aligned (category suffix _tight), structured light",
        50, _norm({"packs": 1, "paper_rolls": 1, "cylinders": 1.5, "bottles": 2, "box": 0.5}),
        two_layer_prob=0.1, tight_prob=1.0, partial_prob=0.1),
    Mix("mixed", "the table1 category mix, each scene from either sensor profile",
        100, _norm({k: float(v) for k, v in TABLE1_ITEMS.items()}),
        sensors={"structured_light": 0.5, "rgbd_consumer": 0.5}),
    Mix("shrink", "shrink-wrapped packs only (packs, paper rolls, cans, bottles), random gaps",
        50, _norm({"packs": 1, "paper_rolls": 1, "cylinders": 1, "bottles": 1.5}), tight_prob=0.1),
    Mix("cartons", "boxed items only (cases, cartons, carton blocks, sacks)",
        50, _norm({"case": 0.5, "box": 1.5, "boxes": 2, "grains": 1})),
    Mix("rgbd", "the table1 category mix seen by an RGB-D camera at 0.7-2 m",
        50, _norm({k: float(v) for k, v in TABLE1_ITEMS.items()}), sensors={"rgbd_consumer": 1.0}),
    Mix("lying", "kegs, drums and big paper/film rolls lying on their side, a few cartons; structured light",
        40, _norm({"lying_cylinders": 8.0, "box": 1.0}), two_layer_prob=0.2, tight_prob=0.0),
)}
"""Every mix ``depal synth --mix`` knows, in one place."""


def mixes_help() -> str:
    """One line per mix, for ``--help``."""
    return "\n".join(f"  {m.name:<8} {m.description} (default {m.scenes} scenes)" for m in MIXES.values())


# -- random item specs ---------------------------------------------------------------------------
def _r(x: float) -> float:
    return round(float(x), 4)


def sample_unit(category: str, rng: np.random.Generator) -> ItemSpec:
    """A random realistic item of ``category`` at the origin (position set by the caller)."""
    seed = int(rng.integers(0, 2**31 - 1))
    if category == "case":
        x, y = [(0.6, 0.4), (0.4, 0.3), (0.3, 0.2), (0.5, 0.3)][int(rng.integers(0, 4))]
        return ItemSpec(category="case", position_m=(0, 0), size_m=(x, y, _r(rng.uniform(0.12, 0.32))),
                        appearance_seed=seed)
    if category in ("box", "boxes"):
        x = rng.uniform(0.2, 0.6 if category == "box" else 0.45)
        y = rng.uniform(0.15, min(x, 0.45))
        h = rng.uniform(0.1, 0.4 if category == "box" else 0.35)
        return ItemSpec(category=category, position_m=(0, 0), size_m=(_r(x), _r(y), _r(h)), appearance_seed=seed)
    if category == "grains":
        return ItemSpec(category="grains", position_m=(0, 0),
                        size_m=(_r(rng.uniform(0.5, 0.75)), _r(rng.uniform(0.32, 0.48)), _r(rng.uniform(0.09, 0.18))),
                        appearance_seed=seed)
    if category == "packs":
        product, grids = [((0.095, 0.064, 0.167), [(2, 3), (3, 2), (2, 2), (3, 4)]),
                          ((0.072, 0.072, 0.195), [(2, 3), (2, 2), (3, 3)]),
                          ((0.063, 0.04, 0.105), [(3, 4), (4, 6), (2, 5)]),
                          ((0.062, 0.062, 0.125), [(2, 3), (3, 4)])][int(rng.integers(0, 4))]
        grid = grids[int(rng.integers(0, len(grids)))]
        return ItemSpec(category="packs", position_m=(0, 0), grid=grid, product_m=product,
                        gap_m=_r(rng.uniform(0.0, 0.002)), appearance_seed=seed)
    if category == "paper_rolls":
        if rng.random() < 0.5:
            d, h, grids = rng.uniform(0.1, 0.12), rng.uniform(0.095, 0.11), [(3, 3), (2, 4), (3, 4), (4, 4)]
        else:
            d, h, grids = rng.uniform(0.11, 0.14), rng.uniform(0.2, 0.28), [(2, 2), (2, 3), (2, 4)]
        grid = grids[int(rng.integers(0, len(grids)))]
        return ItemSpec(category="paper_rolls", position_m=(0, 0), grid=grid, diameter_m=_r(d), height_m=_r(h),
                        core_diameter_m=_r(rng.uniform(0.04, 0.05)), gap_m=_r(rng.uniform(0, 0.002)),
                        appearance_seed=seed)
    if category == "cylinders":
        d, h = [(0.066, 0.115), (0.066, 0.168), (0.053, 0.134), (0.066, 0.122)][int(rng.integers(0, 4))]
        grid = [(2, 3), (3, 4), (4, 6), (2, 4)][int(rng.integers(0, 4))]
        return ItemSpec(category="cylinders", position_m=(0, 0), grid=grid, diameter_m=d, height_m=h,
                        gap_m=_r(rng.uniform(0, 0.0015)), appearance_seed=seed)
    if category == "bottles":
        d = rng.uniform(0.065, 0.095)
        h = 0.21 + (d - 0.065) / 0.03 * 0.11 + rng.uniform(-0.01, 0.02)
        grids = [(2, 3), (3, 4)] + ([(4, 6)] if d < 0.072 else [])
        grid = grids[int(rng.integers(0, len(grids)))]
        return ItemSpec(category="bottles", position_m=(0, 0), grid=grid, diameter_m=_r(d), height_m=_r(h),
                        cap_diameter_m=_r(rng.uniform(0.028, 0.038)), gap_m=_r(rng.uniform(0, 0.002)),
                        appearance_seed=seed)
    if category == "lying_cylinders":
        return sample_lying_cylinder(rng)
    raise ValueError(f"unknown category {category!r}")


LYING_STYLE_WEIGHTS = {"keg": 0.3, "drum": 0.3, "paper_roll": 0.25, "film_roll": 0.15}
"""Share of each style among random lying cylinders."""


def sample_lying_cylinder(rng: np.random.Generator) -> ItemSpec:
    """A random keg (r 0.2 m, L 0.5-0.6 m), drum (r 0.28-0.3 m, L 0.85-0.9 m) or big paper / film
    roll (r 0.1-0.2 m, L 0.6-1.2 m) lying on its side, at the origin."""
    seed = int(rng.integers(0, 2**31 - 1))
    style = _choose(rng, LYING_STYLE_WEIGHTS)
    if style == "keg":
        r, length = 0.2, rng.uniform(0.5, 0.6)
    elif style == "drum":
        r, length = rng.uniform(0.28, 0.3), rng.uniform(0.85, 0.9)
    else:
        r, length = rng.uniform(0.1, 0.2), rng.uniform(0.6, 1.2)
    return ItemSpec(category="lying_cylinders", position_m=(0, 0), diameter_m=_r(2 * r), length_m=_r(length),
                    style=style, appearance_seed=seed)


# -- random layouts ------------------------------------------------------------------------------
@dataclass
class _Placed:
    spec: ItemSpec
    corners: np.ndarray
    top_z: float


def _with(spec: ItemSpec, **kw: Any) -> ItemSpec:
    return spec.model_copy(update=kw)


def _jitter_for(category: str, tight: bool) -> tuple[tuple[float, float], float, float]:
    """(gap range m, misalignment m, rotation deg) between neighbouring units of a block."""
    if tight:
        return (0.0, 0.0), 0.0, 0.0
    if category == "boxes":
        return (0.0, 0.008), 0.003, 0.5
    if CATEGORY_KIND[category] == "shrink_wrap":
        return (0.004, 0.04), 0.025, 3.0
    return (0.005, 0.05), 0.02, 4.0


def _support_z(corners: np.ndarray, placed: list[_Placed], floor_z: float) -> float:
    z = floor_z
    for p in placed:
        if rects_overlap(corners, p.corners, tol_m=1e-3):
            z = max(z, p.top_z)
    return z


Rect = tuple[float, float, float, float]


def _fits(unit: ItemSpec, rect: Rect) -> list[tuple[float, float, float]]:
    """Orientations (yaw, footprint x, footprint y) in which one unit fits ``rect``."""
    ux, uy = outline_m(unit)
    w, h = rect[2] - rect[0], rect[3] - rect[1]
    return [(yaw, fx, fy) for yaw, fx, fy in ((0.0, ux, uy), (90.0, uy, ux)) if fx <= w and fy <= h]


def _place_block(rng: np.random.Generator, rect: Rect, unit: ItemSpec, tight: bool,
                 placed: list[_Placed], floor_z: float) -> tuple[float, float] | None:
    """Fill a corner of ``rect`` with a block of identical units; returns the block's extents."""
    category = unit.category
    gap_rng, mis, rot = _jitter_for(category, tight)
    options = _fits(unit, rect)
    if not options:
        return None
    w, h = rect[2] - rect[0], rect[3] - rect[1]
    yaw, fx, fy = options[int(rng.integers(0, len(options)))]
    gx_all = rng.uniform(*gap_rng, size=12)
    gy_all = rng.uniform(*gap_rng, size=12)
    nx_max = int(np.searchsorted(np.cumsum(fx + np.r_[0.0, gx_all[:11]]), w + 1e-9, side="right"))
    ny_max = int(np.searchsorted(np.cumsum(fy + np.r_[0.0, gy_all[:11]]), h + 1e-9, side="right"))
    nx = nx_max if rng.random() < 0.7 else int(rng.integers(1, nx_max + 1))
    ny = ny_max if rng.random() < 0.7 else int(rng.integers(1, ny_max + 1))
    gx, gy = gx_all[:nx - 1], gy_all[:ny - 1]
    bw, bh = nx * fx + gx.sum(), ny * fy + gy.sum()
    left, bottom = rng.random() < 0.5, rng.random() < 0.5
    x0 = rect[0] if left else rect[2] - bw
    y0 = rect[1] if bottom else rect[3] - bh
    xs = x0 + fx / 2 + np.concatenate([[0.0], np.cumsum(fx + gx)])
    ys = y0 + fy / 2 + np.concatenate([[0.0], np.cumsum(fy + gy)])
    for cx in xs:
        for cy in ys:
            for attempt in range(2):
                j = 0.0 if attempt else 1.0
                c = np.array([cx, cy]) + j * rng.uniform(-mis, mis, size=2)
                yaw_i = yaw + j * rng.uniform(-rot, rot)
                corners = rect_corners(c, math.radians(yaw_i), outline_m(unit))
                inside = (corners.min(0) >= np.array([x0, y0]) - 1e-6).all() and \
                    (corners.max(0) <= np.array([x0 + bw, y0 + bh]) + 1e-6).all()
                if (inside or not j) and not any(rects_overlap(corners, p.corners, tol_m=1e-6) for p in placed):
                    break
            else:
                continue
            spec = _with(unit, position_m=(_r(c[0]), _r(c[1])), yaw_deg=_r(yaw_i))
            placed.append(_Placed(spec, corners, floor_z + height_of(spec)))
    return (bw, bh) if left and bottom else (-bw if not left else bw, -bh if not bottom else bh)


def _remaining(rect: Rect, block: tuple[float, float], gap: float, rng: np.random.Generator) -> list[Rect]:
    """The two guillotine rectangles left in ``rect`` after a block in one of its corners
    (signed extents: negative = the block sits at the max side)."""
    x0, y0, x1, y1 = rect
    bw, bh = block
    if bw >= 0:
        bx0, bx1 = x0, x0 + bw
    else:
        bx0, bx1 = x1 + bw, x1
    if bh >= 0:
        by0, by1 = y0, y0 + bh
    else:
        by0, by1 = y1 + bh, y1
    beside_x = (bx1 + gap, y0, x1, y1) if bw >= 0 else (x0, y0, bx0 - gap, y1)
    beside_y = (bx0, by1 + gap, bx1, y1) if bh >= 0 else (bx0, y0, bx1, by0 - gap)
    cut_x_first = [beside_x, beside_y]
    above_y = (x0, by1 + gap, x1, y1) if bh >= 0 else (x0, y0, x1, by0 - gap)
    beside_x2 = (bx1 + gap, by0, x1, by1) if bw >= 0 else (x0, by0, bx0 - gap, by1)
    cut_y_first = [above_y, beside_x2]

    def score(rs: list[Rect]) -> float:
        return max((r[2] - r[0]) * (r[3] - r[1]) for r in rs)

    pick = cut_x_first if score(cut_x_first) >= score(cut_y_first) else cut_y_first
    if rng.random() < 0.25:
        pick = cut_y_first if pick is cut_x_first else cut_x_first
    return [r for r in pick if r[2] - r[0] > 0.05 and r[3] - r[1] > 0.05]


def _fill_layer(rng: np.random.Generator, area: Rect, mix: Mix, placed: list[_Placed], floor_z: float) -> None:
    """Guillotine packing: repeatedly take the largest free rectangle, fill one of its corners
    with a block of identical units of a drawn category, and split what is left."""
    weights = _zones_weights_cached(mix)
    free = [area]
    while free:
        free.sort(key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
        rect = free.pop()
        small = (rect[2] - rect[0]) * (rect[3] - rect[1]) < 0.2
        if small and rng.random() < 0.1:  # an empty spot: bare boards visible
            continue
        block = None
        for _ in range(6):
            cat = _choose(rng, weights)
            unit = sample_unit(cat, rng)
            if _fits(unit, rect):
                tight = CATEGORY_KIND[cat] == "shrink_wrap" and rng.random() < mix.tight_prob
                block = _place_block(rng, rect, unit, tight, placed, floor_z)
                break
        if block is None:
            continue
        gap = float(rng.uniform(0.005, 0.04))
        free.extend(_remaining(rect, block, gap, rng))


def _choose(rng: np.random.Generator, weights: dict[str, float]) -> str:
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


_UNIT_STATS: dict[str, tuple[float, float]] = {}


def unit_stats(category: str) -> tuple[float, float]:
    """(mean footprint area m^2, mean items per unit) of random units of a category."""
    if category not in _UNIT_STATS:
        rng = np.random.default_rng(12345)
        areas = [float(np.prod(outline_m(sample_unit(category, rng)))) for _ in range(200)]
        _UNIT_STATS[category] = (float(np.mean(areas)), 1.0)
    return _UNIT_STATS[category]


FIT_CORRECTION: dict[str, float] = {"grains": 1.5, "paper_rolls": 1.6, "boxes": 1.05, "bottles": 0.9,
                                    "cylinders": 1.2, "case": 0.7, "packs": 0.8}
"""Extra block weight of categories whose units fit free rectangles less (or more) often than
their area suggests; calibrated on 175 table1 layouts so item shares match Table 1 within
about two points."""


def zone_weights(mix: Mix) -> dict[str, float]:
    """Per-category chance of filling a block so that *item counts* follow ``mix.weights``:
    a category of large units needs more blocks per item."""
    return {c: w * unit_stats(c)[0] * FIT_CORRECTION.get(c, 1.0) for c, w in mix.weights.items() if w > 0}


def sample_layout(rng: np.random.Generator, mix: Mix, sensor: str | None = None, name: str = "") -> Layout:
    """A random layout from ``mix``: camera, pallet and one or two layers of items.

    The first layer is cut into rectangular zones, each filled with a block of one category
    (same-type packs side by side with random gaps, misalignment and small rotations, or
    touching exactly aligned when the block is *tight*); a partial second layer rests on it.
    The usable area is the pallet clipped to what the camera sees at the item tops.
    """
    sensor = sensor or _choose(rng, mix.sensors)
    prof = SENSOR_PROFILES[sensor]
    res = prof.resolutions_px[int(rng.integers(0, len(prof.resolutions_px)))]
    cam = camera_for(prof, res, 1.0)
    dist = float(rng.uniform(*prof.distance_range_m))
    tilt_mag = rng.uniform(0, prof.max_tilt_deg)
    tilt_dir = rng.uniform(0, 2 * math.pi)
    tilt = (_r(tilt_mag * math.cos(tilt_dir)), _r(tilt_mag * math.sin(tilt_dir)))
    cam_yaw = _r(rng.uniform(-3.0, 3.0) + (180.0 if rng.random() < 0.5 else 0.0))
    target = (_r(rng.uniform(-0.03, 0.03)), _r(rng.uniform(-0.03, 0.03)))
    margin = 0.03 + dist * math.tan(math.radians(prof.max_tilt_deg + 3.0)) * 0.5
    half_w = dist * cam.width / (2 * cam.fx) - margin
    half_h = dist * cam.height / (2 * cam.fy) - margin
    px, py = EUR_PALLET_M[0] / 2 + 0.01, EUR_PALLET_M[1] / 2 + 0.01
    ax, ay = min(px, half_w), min(py, half_h)
    ax, ay = ax * math.sqrt(mix.area_scale), ay * math.sqrt(mix.area_scale)
    area = (target[0] - ax, target[1] - ay, target[0] + ax, target[1] + ay)
    floor_z = EUR_PALLET_M[2]
    placed: list[_Placed] = []
    _fill_layer(rng, area, mix, placed, floor_z)
    if placed and rng.random() < mix.partial_prob:
        q = rng.uniform(0.1, 0.4)
        keep = rng.random(len(placed)) >= q
        keep[int(rng.integers(0, len(placed)))] = True
        placed = [p for p, k in zip(placed, keep, strict=True) if k]
    if placed and rng.random() < mix.two_layer_prob:
        layer1 = list(placed)
        for _ in range(int(rng.integers(2, 7))):
            cat = _choose(rng, {c: w for c, w in mix.weights.items() if c != "boxes"} or mix.weights)
            unit = sample_unit(cat, rng)
            base = layer1[int(rng.integers(0, len(layer1)))]
            bc = base.corners.mean(axis=0)
            for _attempt in range(6):
                c = bc + rng.uniform(-0.12, 0.12, size=2)
                yaw = float(rng.choice([0.0, 90.0])) + rng.uniform(-6, 6)
                corners = rect_corners(c, math.radians(yaw), outline_m(unit))
                inside = (corners[:, 0].min() >= area[0] - 0.05 and corners[:, 0].max() <= area[2] + 0.05 and
                          corners[:, 1].min() >= area[1] - 0.05 and corners[:, 1].max() <= area[3] + 0.05)
                upper = [p for p in placed if p not in layer1]
                if inside and not any(rects_overlap(corners, p.corners, tol_m=-1e-3) for p in upper):
                    z = _support_z(corners, placed, floor_z)
                    spec = _with(unit, position_m=(_r(c[0]), _r(c[1])), yaw_deg=_r(yaw))
                    placed.append(_Placed(spec, corners, z + height_of(spec)))
                    break
    camera = CameraSpec(sensor=sensor, resolution_px=res, distance_m=_r(dist), target_m=target, tilt_deg=tilt,
                        yaw_deg=cam_yaw)
    return Layout(name=name or f"random {mix.name}", seed=int(rng.integers(0, 2**31 - 1)), camera=camera,
                  pallet="eur", items=[p.spec for p in placed])


_ZW: dict[str, dict[str, float]] = {}


def _zones_weights_cached(mix: Mix) -> dict[str, float]:
    if mix.name not in _ZW:
        _ZW[mix.name] = zone_weights(mix)
    return _ZW[mix.name]


def get_mix(name: str) -> Mix:
    """The mix called ``name`` or a :class:`LayoutError` listing the mixes."""
    if name not in MIXES:
        raise LayoutError(f"unknown mix {name!r}{did_you_mean(name, list(MIXES))}; available: {', '.join(MIXES)}",
                          location="mix")
    return MIXES[name]
