"""The YAML pipeline config: pydantic models, ``extends:`` layering, and errors that name the
file and the dotted path.

Layering: a file may name a base with ``extends: PATH`` (relative to the file). The base is
loaded first, then the file's mappings are deep-merged over it; scalars and lists replace;
a stage entry whose ``plugin`` changes is replaced whole (the old plugin's params never leak
into the new one); a route replaced by ``drop`` (or back) is replaced whole.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from framework.errors import ConfigError, short_repr
from framework.registry import did_you_mean

MAX_ALIASES = 64
MAX_DEPTH = 32
MAX_EXTENDS = 16
MAX_CONFIG_BYTES = 1 << 20
"""Largest config file (or text) read; a pipeline config is a few kilobytes."""
MAX_SEED = 2**31 - 1
"""Largest ``seed``: Open3D's generator takes a C int."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class StageSpec(_Strict):
    """One stage: which plugin, with which params."""

    plugin: str = Field(min_length=1)
    """Registry name of the plugin (see ``depal plugins``)."""
    params: dict[str, Any] = Field(default_factory=dict)
    """The plugin's params; validated against the plugin's own ``Params`` model."""


class RouteSpec(_Strict):
    """What happens to the regions of one classifier label."""

    kind: Literal["box", "shrink_wrap"]
    """Physical kind of the items this route produces (FORMATS.md)."""
    grouper: StageSpec
    """Groups the label's regions into items."""
    pose: StageSpec
    """Estimates each group's pose and size."""


class RecordingSpec(_Strict):
    """Rerun recording of every stage."""

    enabled: bool = False
    """Record every run (``depal run --record`` turns it on for one command)."""
    path: str | None = None
    """Output .rrd file; default ``recordings/<scene>-<UTC time>.rrd``."""
    point_stride_px: int = Field(default=4, ge=1, le=64)
    """Log every n-th point along each image axis (the depth image is always logged whole)."""


class RoiSpec(_Strict):
    """The pallet's volume in the pallet frame: items whose top-face centre lies outside are
    rejected (with a reason in the result's failures)."""

    x_m: tuple[float, float] = (-10.0, 10.0)
    """[min, max] along the pallet frame's x axis."""
    y_m: tuple[float, float] = (-10.0, 10.0)
    """[min, max] along the pallet frame's y axis."""
    z_m: tuple[float, float] = (-10.0, 10.0)
    """[min, max] along the pallet frame's z axis (height above the pallet's reference)."""

    @field_validator("x_m", "y_m", "z_m")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not (v[0] < v[1]):
            raise ValueError(f"min must be below max, got {list(v)}")
        return v


class CellSpec(_Strict):
    """How the camera is mounted in this cell and where the pallet is."""

    pallet_from_camera: list[list[float]] | None = None
    """4x4 rigid transform mapping camera-frame points into the pallet frame (the extrinsics);
    None = the pallet frame is the camera frame."""
    roi: RoiSpec | None = None
    """Region of interest (pallet bounds) in the pallet frame; None = everything."""

    @field_validator("pallet_from_camera")
    @classmethod
    def _rigid(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is None:
            return v
        m = np.asarray(v, dtype=float)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise ValueError("must be a finite 4x4 matrix")
        rot = m[:3, :3]
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4) or np.linalg.det(rot) <= 0:
            raise ValueError("rotation part is not a proper rotation")
        if not np.allclose(m[3], [0, 0, 0, 1]):
            raise ValueError("last row must be [0, 0, 0, 1]")
        return v

    def transform(self) -> np.ndarray:
        """(4, 4) pallet_from_camera."""
        return np.eye(4) if self.pallet_from_camera is None else np.asarray(self.pallet_from_camera, float)


class DuplicatesSpec(_Strict):
    """Dropping items that claim another item's top face (see ``framework.duplicates``)."""

    enabled: bool = True
    """Drop an item whose top face lies mostly inside another's at the same height."""
    min_shared_fraction: float = Field(default=0.8, gt=0.5, le=1.0)
    """Fraction of the smaller top face inside the larger one that makes it a duplicate."""
    same_level_m: float = Field(default=0.02, gt=0.0, le=0.5)
    """Top faces closer than this along the normal are at the same height, metres."""
    drop_hidden: bool = False
    """Also drop an item whose top face, as the camera sees it, lies ``min_shared_fraction``
    inside the face of an item more than ``same_level_m`` above it: that face would hide it
    (see ``framework.hidden``)."""


class ImageBorderSpec(_Strict):
    """Not offering items cut by the edge of the view (see ``framework.image_border``)."""

    enabled: bool = True
    """Reject an item whose top face reaches the image border: only part of it is seen."""
    margin_m: float = Field(default=0.005, ge=0.0, le=0.5)
    """Width of the band along the border (metres at the face's depth, at least one pixel)
    that a fully seen face stays clear of."""


class WorkAreaSpec(_Strict):
    """Running the stages on the part of the view that holds the load (see
    ``framework.work_area``): the bare floor around it is cropped away."""

    enabled: bool = True
    """Crop each capture to what stands above the ground, plus ``margin_m`` of floor."""
    min_height_m: float = Field(default=0.03, gt=0.0, le=1.0)
    """A point this far above the ground plane stands on it (pallet decks are 0.1-0.17 m)."""
    margin_m: float = Field(default=0.1, ge=0.0, le=5.0)
    """Floor kept around the raised area, metres (pixels at the load's depth)."""
    ground_tol_m: float = Field(default=0.02, gt=0.0, le=0.5)
    """Inlier distance of the ground plane's RANSAC fit."""
    beyond_max_frac: float = Field(default=0.0005, ge=0.0, le=0.5)
    """The ground has at most this fraction of the measured points beyond it in patches (a
    sampled point with a sampled neighbour beyond too; single stray returns do not count); with
    more, the plane beyond is tried, or, when too few lie there to fit one, no crop is made: the
    lowest plane, never a layer of the load."""
    max_keep_fraction: float = Field(default=0.85, gt=0.0, le=1.0)
    """A crop keeping more than this fraction of the image is not made (it would save little)."""


class PhotometricSpec(_Strict):
    """Lifting a dim intensity image before the stages (see ``framework.photometric``)."""

    min_bright_level: float = Field(default=0.35, ge=0.0, le=1.0)
    """An image whose ``percentile`` intensity is below this (a 10- or 12-bit sensor written
    to a 16-bit PNG, a dim exposure) is scaled up to reach it; 0 turns it off."""
    percentile: float = Field(default=99.5, gt=50.0, le=100.0)
    """Which percentile of the intensity is the image's bright end."""


class PipelineConfig(_Strict):
    """A whole pipeline: segmenter, classifier and one route per classifier label."""

    description: str = ""
    """Free text: what this config is for."""
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    """Seed of every random choice (RANSAC) so runs are reproducible."""
    segmenter: StageSpec
    """Splits the capture into regions."""
    classifier: StageSpec
    """Labels each region."""
    routes: dict[str, RouteSpec | Literal["drop"]]
    """Per label: a branch (grouper then pose estimator) or ``drop``."""
    recording: RecordingSpec = Field(default_factory=RecordingSpec)
    """Rerun recording."""
    cell: CellSpec = Field(default_factory=CellSpec)
    """Camera mounting and pallet region of interest of this cell."""
    duplicates: DuplicatesSpec = Field(default_factory=DuplicatesSpec)
    """Items that share one top face: the duplicate is dropped with a reason."""
    image_border: ImageBorderSpec = Field(default_factory=ImageBorderSpec)
    """Items cut by the edge of the view: rejected with a reason."""
    photometric: PhotometricSpec = Field(default_factory=PhotometricSpec)
    """A dim intensity image is lifted to a usable level before the stages."""
    work_area: WorkAreaSpec = Field(default_factory=WorkAreaSpec)
    """The stages see the load and a margin of floor around it, not the whole view."""


@dataclass(frozen=True)
class LoadedConfig:
    """A validated config with where it came from: the layer files (base first), the merged
    mapping and its YAML text (which is what recordings store)."""

    config: PipelineConfig
    files: tuple[str, ...]
    merged: dict[str, Any]
    provenance: dict[tuple[str, ...], str] = field(default_factory=dict)

    @property
    def text(self) -> str:
        return dump_yaml(self.merged)

    def file_for(self, loc: tuple[Any, ...]) -> str:
        """The layer file that set the value at ``loc`` (or its nearest parent)."""
        key = tuple(str(p) for p in loc)
        while key:
            if key in self.provenance:
                return self.provenance[key]
            key = key[:-1]
        return self.files[-1] if self.files else "<config>"


def dump_yaml(data: dict[str, Any]) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def format_loc(loc: tuple[Any, ...]) -> str:
    """Dotted path of a pydantic error location (keys that are empty or not printable quoted)."""
    return ".".join(str(p) if str(p).isprintable() and str(p) else short_repr(str(p)) for p in loc) or "<top>"


def _check_depth(node: Any, path: str, depth: int = 0) -> None:
    if depth > MAX_DEPTH:
        raise ConfigError(f"nesting deeper than {MAX_DEPTH} levels", path)
    if isinstance(node, dict):
        for v in node.values():
            _check_depth(v, path, depth + 1)
    elif isinstance(node, list):
        for v in node:
            _check_depth(v, path, depth + 1)


class _UniqueKeyLoader(yaml.SafeLoader):
    """The safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one
    silently); keys merged in with ``<<`` may still be overridden."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                first = seen.get(key)
            except TypeError:  # unhashable: the base class reports it
                continue
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first given on line {first + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def parse_yaml(text: str, path: str) -> dict[str, Any]:
    """Safe-load one YAML mapping; syntax errors give line and column; aliases are bounded;
    a key given twice is refused."""
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(f"config is {len(text)} characters; at most {MAX_CONFIG_BYTES} are allowed", path)
    try:
        aliases = sum(isinstance(ev, yaml.AliasEvent) for ev in yaml.parse(text, Loader=yaml.SafeLoader))
        if aliases > MAX_ALIASES:
            raise ConfigError(f"{aliases} YAML aliases; at most {MAX_ALIASES} are allowed", path)
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass: safe
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(f"YAML syntax error: {where}{exc.problem or exc}", path) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"YAML error: {exc}", path) from None
    except RecursionError:
        raise ConfigError("YAML nesting is too deep", path) from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's 4300-digit limit
        raise ConfigError(f"YAML error: {str(exc)[:200]}", path) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"the top level must be a mapping, not {type(data).__name__}", path)
    _check_depth(data, path)
    for key in data:
        if not isinstance(key, str):
            raise ConfigError(f"key {short_repr(key)} must be a string", path)
    return data


def _is_stage_entry(node: Any) -> bool:
    return isinstance(node, dict) and "plugin" in node


def deep_merge(base: Any, over: Any, file: str, prov: dict[tuple[str, ...], str],
               path: tuple[str, ...] = ()) -> Any:
    """Merge ``over`` onto ``base`` (see the module docstring); records which file set what."""
    replace_whole = (
        not isinstance(base, dict) or not isinstance(over, dict)
        or (_is_stage_entry(base) and _is_stage_entry(over) and base["plugin"] != over["plugin"])
    )
    if replace_whole:
        for key in [k for k in prov if k[:len(path)] == path and len(k) > len(path)]:
            del prov[key]
        _mark(over, file, prov, path)
        return over
    out = dict(base)
    for key, value in over.items():
        sub = (*path, str(key))
        out[key] = deep_merge(base[key], value, file, prov, sub) if key in base else value
        if key not in base:
            _mark(value, file, prov, sub)
    return out


def _mark(node: Any, file: str, prov: dict[tuple[str, ...], str], path: tuple[str, ...]) -> None:
    prov[path] = file
    if isinstance(node, dict):
        for k, v in node.items():
            _mark(v, file, prov, (*path, str(k)))


def _layers(path: Path, seen: tuple[Path, ...] = ()) -> Iterator[tuple[Path, dict[str, Any]]]:
    resolved = path.resolve()
    if resolved in seen:
        chain = " -> ".join(str(p) for p in (*seen, resolved))
        raise ConfigError(f"'extends' cycle: {chain}", path, "extends")
    if len(seen) >= MAX_EXTENDS:
        raise ConfigError(f"'extends' chain longer than {MAX_EXTENDS} files", path, "extends")
    if path.is_dir():
        raise ConfigError("is a directory, not a config file", path)
    try:
        size = path.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"file is {size} bytes; a config may have at most {MAX_CONFIG_BYTES}", path)
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("config file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read: {exc}", path) from None
    data = parse_yaml(text, str(path))
    base = data.pop("extends", None)
    if base is not None:
        if not isinstance(base, str) or not base:
            raise ConfigError("'extends' must be a file path", path, "extends")
        base_path = (path.parent / base)
        if base_path.is_dir():
            raise ConfigError(f"base config {base!r} is a directory, not a file ({base_path})", path, "extends")
        if not base_path.is_file():
            raise ConfigError(f"base config {base!r} not found (looked at {base_path})", path, "extends")
        yield from _layers(base_path, (*seen, resolved))
    yield path, data


def merge_layers(path: str | Path) -> tuple[dict[str, Any], tuple[str, ...], dict[tuple[str, ...], str]]:
    """Load ``path`` and its ``extends`` chain; returns (merged mapping, files, provenance)."""
    merged: dict[str, Any] = {}
    prov: dict[tuple[str, ...], str] = {}
    files: list[str] = []
    for layer_path, data in _layers(Path(path)):
        files.append(str(layer_path))
        merged = deep_merge(merged, data, str(layer_path), prov)
    return merged, tuple(files), prov


def validate(merged: dict[str, Any], files: tuple[str, ...],
             prov: dict[tuple[str, ...], str]) -> LoadedConfig:
    """Validate a merged mapping against :class:`PipelineConfig` (not yet the plugin params)."""
    draft = LoadedConfig(config=None, files=files, merged=merged, provenance=prov)  # type: ignore[arg-type]
    try:
        cfg = PipelineConfig.model_validate(merged)
    except ValidationError as exc:
        loc, msg = describe_validation_error(exc, _allowed_keys, noun="key")
        raise ConfigError(msg, draft.file_for(loc), format_loc(_clean_loc(loc))) from None
    return LoadedConfig(config=cfg, files=files, merged=merged, provenance=prov)


def describe_validation_error(exc: ValidationError, allowed_for: Callable[[tuple[Any, ...]], list[str]],
                              noun: str = "key") -> tuple[tuple[Any, ...], str]:
    """The first error of a pydantic validation as ``(location, one-line message)``: an unknown
    ``noun`` gets a did-you-mean and the allowed names (``allowed_for(parent location)``), a
    missing one says so, and the count of further errors is appended."""
    err = exc.errors()[0]
    loc = tuple(err["loc"])
    msg = str(err["msg"]).removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        *parent, bad = loc
        allowed = allowed_for(tuple(parent))
        msg = f"unknown {noun} {short_repr(bad)}{did_you_mean(str(bad), allowed)}"
        if allowed:
            msg += f"; allowed: {', '.join(allowed)}"
    elif err["type"] == "missing":
        msg = f"required {noun} is missing"
    more = f" (and {exc.error_count() - 1} more errors)" if exc.error_count() > 1 else ""
    return loc, msg + more


def _clean_loc(loc: tuple[Any, ...]) -> tuple[Any, ...]:
    # pydantic adds union branch tags such as 'RouteSpec' or "literal['drop']" to locations
    return tuple(p for p in loc if not (isinstance(p, str) and (p == "RouteSpec" or p.startswith("literal["))))


def _allowed_keys(parent: tuple[Any, ...]) -> list[str]:
    parent = _clean_loc(parent)
    model: type[BaseModel] = PipelineConfig
    if not parent:
        return list(model.model_fields)
    if parent[0] in ("segmenter", "classifier"):
        return list(StageSpec.model_fields)
    if parent[0] == "recording":
        return list(RecordingSpec.model_fields)
    if parent[0] == "cell":
        return list(RoiSpec.model_fields) if len(parent) > 1 else list(CellSpec.model_fields)
    if parent[0] == "routes":
        if len(parent) == 2:
            return list(RouteSpec.model_fields)
        return list(StageSpec.model_fields)
    return []


def load_config(path: str | Path) -> LoadedConfig:
    """Load and validate a config file with its ``extends`` chain."""
    merged, files, prov = merge_layers(path)
    return validate(merged, files, prov)


def load_config_text(text: str, name: str = "<config text>") -> LoadedConfig:
    """Validate a config given as text (as stored in a recording); ``extends`` not allowed."""
    data = parse_yaml(text, name)
    if "extends" in data:
        raise ConfigError("'extends' is not allowed in config text", name, "extends")
    prov: dict[tuple[str, ...], str] = {}
    _mark(data, name, prov, ())
    return validate(data, (name,), prov)


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted-path leaves of a nested mapping (lists are leaves)."""
    if isinstance(data, dict) and data:
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: data}


def diff_configs(base: LoadedConfig, other: LoadedConfig) -> list[tuple[str, str, Any, Any]]:
    """What ``other`` changes against ``base``: ``(op, dotted path, old, new)`` with op ``+``
    (added), ``-`` (removed) or ``~`` (changed), sorted by path."""
    a, b = flatten(base.merged), flatten(other.merged)
    rows = []
    for key in sorted(set(a) | set(b)):
        if key not in a:
            rows.append(("+", key, None, b[key]))
        elif key not in b:
            rows.append(("-", key, a[key], None))
        elif a[key] != b[key]:
            rows.append(("~", key, a[key], b[key]))
    return rows
