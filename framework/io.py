"""Readers and writers for the FORMATS.md contracts (v1): capture directories, ``gt.json``
and ``result.json``. Every problem raises :class:`CaptureError` naming the file and field.
Outputs are written atomically (temp file + rename) and never replace an existing file
unless asked to."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from framework.errors import CaptureError, OutputExistsError, one_line, short_repr
from framework.types import ITEM_KINDS, Camera, Capture, GroundTruthItem, Item, Result

CAPTURE_FORMAT = "depal.capture/1"
GT_FORMAT = "depal.gt/1"
RESULT_FORMAT = "depal.result/1"
MAX_ABS_COORD_M = 1000.0
"""Points farther than this from the camera are treated as not measured (sensor garbage)."""
FOCAL_RANGE_PX = (1e-3, 1e7)
"""Accepted focal lengths ``fx``, ``fy`` in pixels; outside it the metric-to-pixel conversions
(areas ``z^2 / (fx fy)``, windows ``size f / z``) under- or overflow, and no real sensor is there."""
MAX_PRINCIPAL_PX = 1e7
"""Largest accepted ``|cx|``, ``|cy|`` in pixels (beyond it float32 pixel rays overflow)."""


# -- atomic output ------------------------------------------------------------------------------
def default_file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file (0666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str | Path, writer: Callable[[Path], None], overwrite: bool = False) -> Path:
    """Write ``path`` through ``writer(tmp_path)`` then rename; refuses an existing file unless
    ``overwrite``. A failure leaves no partial file behind."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path: Path | None = None
    try:  # everything after mkstemp inside: an interrupt (Ctrl-C) at any point removes the temp file
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        tmp_path = Path(tmp)
        os.close(fd)
        writer(tmp_path)
        if not overwrite and path.exists():
            raise OutputExistsError(path)
        os.chmod(tmp_path, default_file_mode())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        if tmp_path is not None:
            tmp_path.unlink(missing_ok=True)
        raise
    return path


def write_json(path: str | Path, data: Any, overwrite: bool = False) -> Path:
    """Atomically write ``data`` as indented JSON."""
    text = json.dumps(data, indent=2) + "\n"
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"), overwrite=overwrite)


def read_json(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaptureError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureError(path, f"cannot read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CaptureError(path, f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise CaptureError(path, "invalid JSON: nesting is too deep") from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's 4300-digit limit
        raise CaptureError(path, f"invalid JSON: {str(exc)[:200]}") from None
    if not isinstance(data, dict):
        raise CaptureError(path, "top level must be a JSON object")
    return data


# -- field helpers ------------------------------------------------------------------------------
def _require(data: dict[str, Any], key: str, path: Path, prefix: str = "") -> Any:
    if key not in data:
        raise CaptureError(path, "required field is missing", prefix + key)
    return data[key]


def _number(value: Any, path: Path, field: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CaptureError(path, f"must be a number, got {short_repr(value)}", field)
    if isinstance(value, int) and abs(value) > 1e300:  # math.isfinite would overflow
        raise CaptureError(path, f"must be a finite number, got an integer of {value.bit_length()} bits", field)
    if not math.isfinite(value):
        raise CaptureError(path, f"must be finite, got {value!r}", field)
    if positive and value <= 0:
        raise CaptureError(path, f"must be > 0, got {value!r}", field)
    return float(value)


def _int(value: Any, path: Path, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise CaptureError(path, f"must be a positive integer, got {short_repr(value)}", field)
    return int(value)


def parse_camera(data: Any, path: Path, field: str = "camera") -> Camera:
    """A :class:`Camera` from a ``camera`` JSON object."""
    if not isinstance(data, dict):
        raise CaptureError(path, "must be an object", field)
    allowed = {"width", "height", "fx", "fy", "cx", "cy"}
    extra = set(data) - allowed
    if extra:
        raise CaptureError(path, f"unknown field(s) {', '.join(short_repr(k, 30) for k in sorted(extra)[:5])}", field)
    w = _int(_require(data, "width", path, field + "."), path, field + ".width")
    h = _int(_require(data, "height", path, field + "."), path, field + ".height")
    fx = _number(_require(data, "fx", path, field + "."), path, field + ".fx", positive=True)
    fy = _number(_require(data, "fy", path, field + "."), path, field + ".fy", positive=True)
    cx = _number(_require(data, "cx", path, field + "."), path, field + ".cx")
    cy = _number(_require(data, "cy", path, field + "."), path, field + ".cy")
    lo, hi = FOCAL_RANGE_PX
    for name, f in (("fx", fx), ("fy", fy)):
        if not lo <= f <= hi:
            raise CaptureError(path, f"focal length must be within [{lo:g}, {hi:g}] pixels, got {f!r}",
                               f"{field}.{name}")
    for name, c in (("cx", cx), ("cy", cy)):
        if abs(c) > MAX_PRINCIPAL_PX:
            raise CaptureError(path, f"principal point must be within +-{MAX_PRINCIPAL_PX:g} pixels, got {c!r}",
                               f"{field}.{name}")
    return Camera(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy)


def _pose(value: Any, path: Path, field: str) -> np.ndarray:
    try:
        pose = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise CaptureError(path, "must be a 4x4 array of numbers", field) from None
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise CaptureError(path, f"must be a finite 4x4 matrix, got shape {pose.shape}", field)
    rot = pose[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-3) or np.linalg.det(rot) <= 0:
        raise CaptureError(path, "rotation part is not a proper rotation", field)
    if not np.allclose(pose[3], [0, 0, 0, 1], atol=1e-9):
        raise CaptureError(path, "last row must be [0, 0, 0, 1]", field)
    return pose


def _size(value: Any, path: Path, field: str, lengths: tuple[int, ...]) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) not in lengths:
        raise CaptureError(path, f"must be a list of {' or '.join(map(str, lengths))} numbers", field)
    return tuple(_number(v, path, f"{field}[{i}]", positive=True) for i, v in enumerate(value))


# -- capture ------------------------------------------------------------------------------------
def _read_png(path: Path, field: str) -> np.ndarray:
    if not path.is_file():
        raise CaptureError(path, "file not found", field)
    try:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise CaptureError(path, f"not a readable image: {one_line(str(exc))[:160]}", field) from None
    if img is None:
        raise CaptureError(path, "not a readable PNG image (corrupt or wrong format)", field)
    return img


def _read_npy(path: Path, field: str) -> np.ndarray:
    if not path.is_file():
        raise CaptureError(path, "file not found", field)
    try:
        # memory-mapped: the header's dtype and shape are checked before any data is read, so a
        # header claiming a huge array (or a truncated file) is an error, not an allocation
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:  # a corrupt header raises ValueError, SyntaxError, TokenError, ...
        raise CaptureError(path, f"not a readable .npy array: {one_line(str(exc))[:160]}", field) from None
    if not isinstance(arr, np.ndarray):
        if hasattr(arr, "close"):
            arr.close()
        raise CaptureError(path, "not a single .npy array (an .npz archive?)", field)
    return arr


def intensity_to_float(img: np.ndarray, path: Path) -> np.ndarray:
    """8/16-bit grey or colour (BGR/BGRA) PNG data to float32 grey in [0, 1]."""
    if img.dtype not in (np.uint8, np.uint16):  # checked first: cvtColor refuses other depths
        raise CaptureError(path, f"must be 8- or 16-bit, got {img.dtype}", "intensity")
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif img.shape[2] == 1:
            img = img[..., 0]
        else:
            raise CaptureError(path, f"unsupported channel count {img.shape[2]}", "intensity")
    if img.ndim != 2:
        raise CaptureError(path, f"must be a single-channel or colour image, got shape {img.shape}", "intensity")
    if img.dtype == np.uint8:
        return img.astype(np.float32) / 255.0
    if img.dtype == np.uint16:
        return img.astype(np.float32) / 65535.0
    raise CaptureError(path, f"must be 8- or 16-bit, got {img.dtype}", "intensity")


def sanitize_points(points: np.ndarray) -> np.ndarray:
    """Mark non-finite, non-positive-z and absurdly far points as not measured (NaN)."""
    pts = np.array(points, dtype=np.float32, copy=True)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    with np.errstate(invalid="ignore", over="ignore"):
        # a channel sum is NaN or inf when any channel is (or when finite ones overflow, which
        # takes a coordinate far beyond MAX_ABS_COORD_M): one pass instead of a reduction over axis 2
        bad = ~np.isfinite(x + y + z) | (z <= 0)
        bad |= np.maximum(np.maximum(np.abs(x), np.abs(y)), np.abs(z)) > MAX_ABS_COORD_M
    pts[bad] = np.nan
    return pts


_MM_DEPTHS = (MAX_ABS_COORD_M, 1e5)
"""Depths in this range, in "metres", are 1-100 m written in millimetres."""


def check_metres(points: np.ndarray, path: Path, field: str) -> None:
    """Refuse geometry that is evidently in millimetres: most measured depths between 1 000
    and 100 000 (a sensor 1-100 m away, in mm), none of them a plausible depth in metres. Sensor
    garbage (a few absurd values among metres, or 1e9 everywhere) is left to :func:`sanitize_points`."""
    if points.ndim == 3 and points.shape[-1] == 3:
        with np.errstate(invalid="ignore", over="ignore"):
            finite = np.isfinite(points[..., 0] + points[..., 1] + points[..., 2])  # (any channel not)
        z = points[..., 2][finite]
    elif points.ndim == 2:
        z = points[np.isfinite(points)]
    else:
        return  # the shape checks name what is wrong
    with np.errstate(invalid="ignore"):
        z = z[z > 0]
    if z.size == 0:
        return
    in_mm = (z > _MM_DEPTHS[0]) & (z <= _MM_DEPTHS[1])
    if in_mm.mean() >= 0.9 and not (z <= _MM_DEPTHS[0]).any():
        raise CaptureError(path, f"depths are {float(np.median(z)):.0f} (median): these look like millimetres, "
                           "but FORMATS.md wants metres (divide by 1000, or write depth.png in mm)", field)


def load_capture(scene_dir: str | Path) -> Capture:
    """Read a capture directory (FORMATS.md section 1)."""
    scene_dir = Path(scene_dir)
    if not scene_dir.is_dir():
        raise CaptureError(scene_dir, "not a directory (a capture is a directory with capture.json)")
    meta_path = scene_dir / "capture.json"
    meta = read_json(meta_path)
    fmt = _require(meta, "format", meta_path)
    if fmt != CAPTURE_FORMAT:
        raise CaptureError(meta_path, f"must be {CAPTURE_FORMAT!r}, got {short_repr(fmt)}", "format")
    allowed = {"format", "camera", "intensity", "points", "depth", "sensor"}
    extra = set(meta) - allowed
    if extra:
        raise CaptureError(meta_path, f"unknown field(s) {', '.join(short_repr(k, 30) for k in sorted(extra)[:5])}")
    cam = parse_camera(_require(meta, "camera", meta_path), meta_path)
    if "sensor" in meta and not isinstance(meta["sensor"], str):
        raise CaptureError(meta_path, "must be a string", "sensor")
    has_points, has_depth = "points" in meta, "depth" in meta
    if has_points == has_depth:
        raise CaptureError(meta_path, "exactly one of 'points' and 'depth' must name the geometry file",
                           "points/depth")
    for key in ("intensity", "points", "depth"):
        if key in meta and (not isinstance(meta[key], str) or not meta[key] or "\x00" in meta[key]):
            raise CaptureError(meta_path, "must be a file name", key)
    inten_path = scene_dir / _require(meta, "intensity", meta_path)
    intensity = intensity_to_float(_read_png(inten_path, "intensity"), inten_path)
    hw = (cam.height, cam.width)
    if intensity.shape != hw:
        raise CaptureError(inten_path, f"image is {intensity.shape[1]}x{intensity.shape[0]} but camera is "
                           f"{cam.width}x{cam.height}", "intensity")
    if has_points:
        geo_path = scene_dir / meta["points"]
        if geo_path.suffix != ".npy":
            raise CaptureError(meta_path, "points must be a .npy file", "points")
        pts = _read_npy(geo_path, "points")
        if pts.dtype != np.float32:
            raise CaptureError(geo_path, f"dtype must be float32, got {pts.dtype}", "points")
        if pts.shape != (*hw, 3):
            raise CaptureError(geo_path, f"shape must be ({cam.height}, {cam.width}, 3), got {pts.shape}", "points")
        check_metres(pts, geo_path, "points")
        points = sanitize_points(pts)
    else:
        geo_path = scene_dir / meta["depth"]
        if geo_path.suffix == ".npy":
            depth = _read_npy(geo_path, "depth")
            if depth.dtype != np.float32:
                raise CaptureError(geo_path, f"dtype must be float32, got {depth.dtype}", "depth")
        elif geo_path.suffix == ".png":
            raw = _read_png(geo_path, "depth")
            if raw.dtype != np.uint16 or raw.ndim != 2:
                raise CaptureError(geo_path, f"depth PNG must be single-channel uint16 millimetres, got "
                                   f"{raw.dtype} with shape {raw.shape}", "depth")
            depth = raw.astype(np.float32) / 1000.0
        else:
            raise CaptureError(meta_path, "depth must be a .npy or .png file", "depth")
        if depth.shape != hw:
            raise CaptureError(geo_path, f"shape must be ({cam.height}, {cam.width}), got {depth.shape}", "depth")
        if geo_path.suffix == ".npy":
            check_metres(depth, geo_path, "depth")
        points = sanitize_points(cam.unproject_depth(depth))
    return Capture(intensity=intensity, points=points, camera=cam, name=scene_dir.name, source=str(scene_dir))


def write_capture(scene_dir: str | Path, capture: Capture, sensor: str = "", overwrite: bool = False,
                  intensity_bits: int = 8) -> Path:
    """Write a capture directory with ``points.npy`` and an ``intensity.png``: 8-bit for
    ``intensity_bits`` 8, else 16-bit holding values up to ``2**intensity_bits - 1`` (10 and 12
    as sensors of that depth write them, 16 the full range)."""
    if intensity_bits not in (8, 10, 12, 16):
        raise ValueError(f"intensity_bits must be 8, 10, 12 or 16, got {intensity_bits}")
    scene_dir = Path(scene_dir)
    scene_dir.mkdir(parents=True, exist_ok=True)
    scale, dtype = float(2 ** intensity_bits - 1), (np.uint8 if intensity_bits == 8 else np.uint16)
    img = np.clip(np.round(capture.intensity * scale), 0, scale).astype(dtype)

    def _png(p: Path) -> None:
        named = Path(str(p) + ".png")  # cv2 picks the encoder by extension
        try:
            if not cv2.imwrite(str(named), img):
                raise CaptureError(p, "could not write PNG")
            os.replace(named, p)
        except BaseException:
            named.unlink(missing_ok=True)
            raise

    atomic_write(scene_dir / "intensity.png", _png, overwrite=overwrite)
    def _npy(p: Path) -> None:
        with open(p, "wb") as fh:
            np.save(fh, capture.points.astype(np.float32))

    atomic_write(scene_dir / "points.npy", _npy, overwrite=overwrite)
    meta = {"format": CAPTURE_FORMAT, "camera": capture.camera.to_json(), "intensity": "intensity.png",
            "points": "points.npy"}
    if sensor:
        meta["sensor"] = sensor
    return write_json(scene_dir / "capture.json", meta, overwrite=overwrite)


# -- ground truth -------------------------------------------------------------------------------
def load_gt(path: str | Path) -> list[GroundTruthItem]:
    """Read ``gt.json`` (FORMATS.md section 2)."""
    path = Path(path)
    data = read_json(path)
    fmt = _require(data, "format", path)
    if fmt != GT_FORMAT:
        raise CaptureError(path, f"must be {GT_FORMAT!r}, got {short_repr(fmt)}", "format")
    raw_items = _require(data, "items", path)
    if not isinstance(raw_items, list):
        raise CaptureError(path, "must be a list", "items")
    items = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_items):
        f = f"items[{i}]"
        if not isinstance(raw, dict):
            raise CaptureError(path, "must be an object", f)
        item_id = _require(raw, "id", path, f + ".")
        if not isinstance(item_id, str) or item_id in seen:
            raise CaptureError(path, f"must be a unique string, got {short_repr(item_id)}", f + ".id")
        seen.add(item_id)
        category = _require(raw, "category", path, f + ".")
        if not isinstance(category, str) or not category:
            raise CaptureError(path, "must be a non-empty string", f + ".category")
        kind = _require(raw, "kind", path, f + ".")
        if kind not in ITEM_KINDS:
            raise CaptureError(path, f"must be one of {', '.join(ITEM_KINDS)}, got {short_repr(kind)}", f + ".kind")
        pose = _pose(_require(raw, "pose", path, f + "."), path, f + ".pose")
        size = _size(_require(raw, "size", path, f + "."), path, f + ".size", (3,))
        if size[0] < size[1] - 1e-9:
            raise CaptureError(path, f"x extent must be >= y extent, got {list(size)}", f + ".size")
        occluded = raw.get("occluded", False)
        if not isinstance(occluded, bool):
            raise CaptureError(path, "must be true or false", f + ".occluded")
        items.append(GroundTruthItem(id=item_id, category=category, kind=kind, pose=pose,
                                     size=(size[0], size[1], size[2]), occluded=occluded))
    return items


def gt_to_json(items: list[GroundTruthItem]) -> dict[str, Any]:
    return {"format": GT_FORMAT, "items": [
        {"id": it.id, "category": it.category, "kind": it.kind,
         "pose": np.asarray(it.pose, dtype=float).round(6).tolist(),
         "size": [round(float(s), 6) for s in it.size], "occluded": bool(it.occluded)} for it in items]}


def write_gt(path: str | Path, items: list[GroundTruthItem], overwrite: bool = False) -> Path:
    """Atomically write ``gt.json``."""
    return write_json(path, gt_to_json(items), overwrite=overwrite)


# -- result -------------------------------------------------------------------------------------
def result_to_json(result: Result) -> dict[str, Any]:
    """The FORMATS.md section 3 mapping; items are already in pick order."""
    items = []
    for order, item in enumerate(result.items):
        items.append({
            "id": f"det-{order}", "kind": item.kind,
            "pose": np.asarray(item.pose, dtype=float).round(6).tolist(),
            "size": [round(float(s), 6) for s in item.size],
            "score": round(float(item.score), 4), "pick_order": order,
            "stages": dict(item.stages),
        })
    timing = {k: round(float(v), 3) for k, v in result.timing_ms.items()}
    return {"format": RESULT_FORMAT, "items": items, "timing_ms": timing}


def write_result(path: str | Path, result: Result, overwrite: bool = False) -> Path:
    """Atomically write ``result.json``; an existing file is kept unless ``overwrite``."""
    return write_json(path, result_to_json(result), overwrite=overwrite)


def load_result(path: str | Path) -> Result:
    """Read a ``result.json`` written by any tool (FORMATS.md section 3)."""
    path = Path(path)
    data = read_json(path)
    fmt = _require(data, "format", path)
    if fmt != RESULT_FORMAT:
        raise CaptureError(path, f"must be {RESULT_FORMAT!r}, got {short_repr(fmt)}", "format")
    raw_items = _require(data, "items", path)
    if not isinstance(raw_items, list):
        raise CaptureError(path, "must be a list", "items")
    items = []
    for i, raw in enumerate(raw_items):
        f = f"items[{i}]"
        if not isinstance(raw, dict):
            raise CaptureError(path, "must be an object", f)
        kind = _require(raw, "kind", path, f + ".")
        if kind not in ITEM_KINDS:
            raise CaptureError(path, f"must be one of {', '.join(ITEM_KINDS)}, got {short_repr(kind)}", f + ".kind")
        pose = _pose(_require(raw, "pose", path, f + "."), path, f + ".pose")
        size = _size(_require(raw, "size", path, f + "."), path, f + ".size", (2, 3))
        score = _number(raw.get("score", 1.0), path, f + ".score")
        stages = raw.get("stages", {})
        if not isinstance(stages, dict):
            raise CaptureError(path, "must be an object", f + ".stages")
        items.append((raw.get("pick_order", i), Item(kind=kind, pose=pose, size=size, score=score,
                                                       stages={str(k): str(v) for k, v in stages.items()})))
    items.sort(key=lambda t: t[0] if isinstance(t[0], int) else i)
    timing = data.get("timing_ms", {})
    if not isinstance(timing, dict):
        raise CaptureError(path, "must be an object", "timing_ms")
    timing_ms = {str(k): _number(v, path, f"timing_ms.{k}") for k, v in timing.items()}
    return Result(items=tuple(it for _, it in items), timing_ms=timing_ms, scene=path.parent.name)
