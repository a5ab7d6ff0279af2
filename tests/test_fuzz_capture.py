"""Fuzzing captures: the only outcomes of reading a capture directory are a valid Capture or a
one-line :class:`CaptureError`; valid small captures with random NaN / inf / absurd-value patterns
run through the real default pipeline to a valid result (a StageError there is a plugin crash,
so it fails the test too). Profiles: tests/conftest.py (``DEPAL_FUZZ=long`` for thousands)."""

from __future__ import annotations

import io
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from framework.commands.common import DEFAULT_CONFIG
from framework.engine import Engine
from framework.errors import CaptureError
from framework.io import MAX_ABS_COORD_M, load_capture, load_result, write_result
from framework.types import Camera, Capture, Result

H, W = 6, 8
CAM = Camera(width=W, height=H, fx=10.0, fy=10.0, cx=3.5, cy=2.5)
VALID_META = {"format": "depal.capture/1", "camera": CAM.to_json(), "intensity": "intensity.png",
              "points": "points.npy", "sensor": "fuzz"}


def check_capture(cap: Capture) -> None:
    """Invariants of every loaded capture (FORMATS.md section 1 after sanitising)."""
    h, w = cap.camera.height, cap.camera.width
    assert cap.intensity.shape == (h, w) and cap.intensity.dtype == np.float32
    assert np.isfinite(cap.intensity).all() and cap.intensity.min() >= 0 and cap.intensity.max() <= 1
    assert cap.points.shape == (h, w, 3) and cap.points.dtype == np.float32
    finite = np.isfinite(cap.points).all(axis=2)
    assert np.isnan(cap.points[~finite]).all()  # a pixel is wholly measured or wholly NaN
    assert (cap.points[finite][:, 2] > 0).all() and (np.abs(cap.points[finite]) <= MAX_ABS_COORD_M).all()


def load_or_error(scene_dir: Path) -> Capture | None:
    """A checked Capture, or None after a one-line CaptureError naming a file; anything else raises."""
    try:
        cap = load_capture(scene_dir)
    except CaptureError as exc:
        msg = str(exc)
        assert "\n" not in msg and len(msg) < 600, msg
        assert str(scene_dir) in msg or msg.startswith("/"), msg
        return None
    check_capture(cap)
    return cap


@pytest.fixture(scope="module")
def base_dir(tmp_path_factory) -> Path:
    """A capture directory holding every valid file variant (capture.json rewritten per case)."""
    d = tmp_path_factory.mktemp("fuzzcap")
    depth = np.full((H, W), 2.0, np.float32)
    depth[2:4, 2:5] = 1.5
    pts = CAM.unproject_depth(depth)
    gray = np.linspace(0, 255, H * W).reshape(H, W).astype(np.uint8)
    cv2.imwrite(str(d / "intensity.png"), gray)
    cv2.imwrite(str(d / "intensity16.png"), gray.astype(np.uint16) * 257)
    cv2.imwrite(str(d / "colour.png"), np.dstack([gray, gray // 2, 255 - gray]))
    np.save(d / "points.npy", pts)
    np.save(d / "depth.npy", depth)
    cv2.imwrite(str(d / "depth.png"), (depth * 1000).astype(np.uint16))
    (d / "capture.json").write_text(json.dumps(VALID_META))
    return d


# -- capture.json variants ----------------------------------------------------------------------
FILE_NAMES = ["intensity.png", "intensity16.png", "colour.png", "points.npy", "depth.npy", "depth.png",
              "capture.json", "missing.png", "..", "/", "", "\x00", "points.npz", "depth.tiff"]
json_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=12),
    st.sampled_from([10**400, -10**400, 2**63, 1e308, -1e308, 5e-324, 0, -0.0, 1e-300, 1e-3, 1e7, 1e8,
                     "depal.capture/1", "depal.capture/2", *FILE_NAMES]))
json_value = st.recursive(json_leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c,
                                                                                           max_size=4),
                          max_leaves=10)
camera_number = st.one_of(st.floats(), st.integers(-3, 20), st.sampled_from([10.0, 3.5, 2.5, 6, 8]), json_leaf)


@st.composite
def capture_meta(draw) -> object:
    """A capture.json document: the valid one with fields dropped, replaced or added."""
    if draw(st.integers(0, 19)) == 0:
        return draw(json_value)  # anything at all, usually not an object
    meta: dict = json.loads(json.dumps(VALID_META))
    if draw(st.booleans()):
        del meta["points"]
        meta["depth"] = draw(st.sampled_from(["depth.npy", "depth.png"]))
    cam = meta["camera"]
    for key in list(cam):
        action = draw(st.sampled_from(["keep", "keep", "keep", "drop", "replace"]))
        if action == "drop":
            del cam[key]
        elif action == "replace":
            cam[key] = draw(camera_number)
    if draw(st.integers(0, 9)) == 0:
        cam[draw(st.text(max_size=6))] = draw(json_leaf)
    if draw(st.integers(0, 9)) == 0:
        meta["camera"] = draw(json_value)
    for key in ("format", "intensity", "points", "depth", "sensor"):
        action = draw(st.sampled_from(["keep", "keep", "keep", "drop", "replace", "file"]))
        if action == "drop":
            meta.pop(key, None)
        elif action == "replace":
            meta[key] = draw(json_value)
        elif action == "file" and key != "format":
            meta[key] = draw(st.sampled_from(FILE_NAMES))
    if draw(st.integers(0, 9)) == 0:
        meta[draw(st.text(max_size=6))] = draw(json_value)
    return meta


@given(meta=capture_meta())
def test_fuzz_capture_json_fields(base_dir, meta):
    (base_dir / "capture.json").write_text(json.dumps(meta))
    load_or_error(base_dir)


@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_fuzz_capture_json_text(base_dir, text):
    (base_dir / "capture.json").write_text(text, encoding="utf-8", errors="surrogateescape")
    assert load_or_error(base_dir) is None or text.strip().startswith("{")


# -- random arrays and images as the files ------------------------------------------------------
NPY_DTYPES = [np.float32, np.float64, np.float16, np.int32, np.int64, np.uint16, np.uint8, np.bool_, np.complex64,
              np.dtype(">f4"), np.dtype([("x", np.float32)]), np.dtype("U3")]
npy_shapes = st.one_of(st.sampled_from([(H, W, 3), (H, W), (W, H, 3), (H, W, 4), (0, W, 3), ()]),
                       hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=9))


@given(data=st.data(), geometry=st.sampled_from(["points", "depth"]), dtype=st.sampled_from(NPY_DTYPES),
       shape=npy_shapes, fortran=st.booleans())
def test_fuzz_random_arrays_as_geometry(base_dir, data, geometry, dtype, shape, fortran):
    arr = data.draw(hnp.arrays(dtype, shape))
    if fortran:
        arr = np.asfortranarray(arr)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "intensity.png").write_bytes((base_dir / "intensity.png").read_bytes())
        np.save(d / "geo.npy", arr)
        meta = {**VALID_META, "points": "geo.npy"} if geometry == "points" else \
            {**{k: v for k, v in VALID_META.items() if k != "points"}, "depth": "geo.npy"}
        (d / "capture.json").write_text(json.dumps(meta))
        cap = load_or_error(d)
        good = np.dtype(dtype) == np.float32 and shape == ((H, W, 3) if geometry == "points" else (H, W))
        assert (cap is not None) == good


IMAGE_DTYPES = [np.uint8, np.uint16, np.int8, np.int16, np.float32]
image_shapes = st.one_of(st.sampled_from([(H, W), (H, W, 3), (H, W, 4), (H, W, 1), (1, 1), (W, H)]),
                         hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=9),
                         st.tuples(st.integers(1, 9), st.integers(1, 9), st.sampled_from([1, 3, 4])))


@given(data=st.data(), role=st.sampled_from(["intensity", "depth"]), dtype=st.sampled_from(IMAGE_DTYPES),
       shape=image_shapes, ext=st.sampled_from([".png", ".png", ".tiff", ".bmp", ".jpg"]))
def test_fuzz_random_images(base_dir, data, role, dtype, shape, ext):
    img = data.draw(hnp.arrays(dtype, shape, elements=st.integers(0, 255) if dtype == np.uint8 else None))
    ok, buf = cv2.imencode(ext, img) if ext != ".png" or dtype in (np.uint8, np.uint16) else (False, None)
    assume(ok)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for name in ("intensity.png", "points.npy"):
            (d / name).write_bytes((base_dir / name).read_bytes())
        target = "intensity.png" if role == "intensity" else "depth.png"  # any encoding under .png
        (d / target).write_bytes(buf.tobytes())
        meta = dict(VALID_META)
        if role == "depth":
            del meta["points"]
            meta["depth"] = "depth.png"
        (d / "capture.json").write_text(json.dumps(meta))
        load_or_error(d)


# -- random bytes in valid files ----------------------------------------------------------------
@st.composite
def mutated(draw, data: bytes) -> bytes:
    """``data`` truncated, with bytes flipped, inserted or replaced, or wholly random."""
    kind = draw(st.sampled_from(["truncate", "flip", "insert", "replace", "random", "flip"]))
    if kind == "random":
        return draw(st.binary(max_size=300))
    if kind == "truncate":
        return data[:draw(st.integers(0, len(data)))]
    buf = bytearray(data)
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(buf) - 1)) if buf else 0
        if kind == "flip" and buf:
            buf[i] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            buf[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif buf:
            buf[i:i + 4] = draw(st.binary(min_size=4, max_size=4))
    return bytes(buf)


@given(data=st.data(), name=st.sampled_from(["capture.json", "intensity.png", "intensity16.png", "colour.png",
                                             "points.npy", "depth.npy", "depth.png"]))
def test_fuzz_random_bytes_in_files(base_dir, data, name):
    original = (base_dir / name).read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for f in base_dir.iterdir():
            (d / f.name).write_bytes(f.read_bytes())
        meta = dict(VALID_META)
        if name.startswith("intensity") or name == "colour.png":
            meta["intensity"] = name
        elif name.startswith("depth"):
            del meta["points"]
            meta["depth"] = name
        (d / "capture.json").write_text(json.dumps(meta))
        (d / name).write_bytes(data.draw(mutated(original)))
        load_or_error(d)


# -- valid small captures with NaN / inf patterns through the real default pipeline ---------------
@pytest.fixture(scope="module")
def default_engine() -> Engine:
    return Engine.from_file(DEFAULT_CONFIG)


def _scene_depth(kind: str, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    z = np.full((h, w), 2.6)
    if kind == "box":
        z[h // 4: max(h // 4 + 1, 3 * h // 4), w // 4: max(w // 4 + 1, 3 * w // 4)] = 2.3
    elif kind == "random":
        z = rng.uniform(2.0, 3.0, (h, w))
    elif kind == "steps":
        z = 2.0 + 0.1 * rng.integers(0, 5, (h, w))
    elif kind == "tilted":
        z = 2.4 + 0.002 * np.add.outer(np.arange(h), np.arange(w))
    return z


def _pattern(kind: str, h: int, w: int, rng: np.random.Generator, frac: float) -> np.ndarray:
    yy, xx = np.mgrid[:h, :w]
    return {"none": np.zeros((h, w), bool), "random": rng.random((h, w)) < frac, "checker": (yy + xx) % 2 == 0,
            "rows": yy % 2 == 0, "cols": xx % 3 == 0, "all": np.ones((h, w), bool),
            "block": (yy < h * frac) & (xx < w * frac),
            "single": (yy == h // 2) & (xx == w // 2)}[kind]


@given(h=st.integers(1, 28), w=st.integers(1, 36), scene=st.sampled_from(["flat", "box", "random", "steps", "tilted"]),
       pattern=st.sampled_from(["none", "random", "checker", "rows", "cols", "all", "block", "single"]),
       bad=st.sampled_from([np.nan, np.inf, -np.inf, 1e9, -3.0, 0.0, 1e-30, 999.0]),
       frac=st.floats(0.0, 1.0), geometry=st.sampled_from(["points", "depth.npy", "depth.png"]),
       fx=st.floats(5.0, 3000.0), seed=st.integers(0, 2**16))
def test_fuzz_default_pipeline_on_nan_inf_patterns(default_engine, h, w, scene, pattern, bad, frac, geometry, fx,
                                                   seed):
    rng = np.random.default_rng(seed)
    cam = Camera(width=w, height=h, fx=fx, fy=fx, cx=(w - 1) / 2, cy=(h - 1) / 2)
    depth = _scene_depth(scene, h, w, rng).astype(np.float32)
    mask = _pattern(pattern, h, w, rng, frac)
    inten = (rng.random((h, w)) * 255).astype(np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "fuzz-scene"
        d.mkdir()
        cv2.imwrite(str(d / "intensity.png"), inten)
        meta = {"format": "depal.capture/1", "camera": cam.to_json(), "intensity": "intensity.png"}
        if geometry == "points":
            pts = cam.unproject_depth(depth)
            channel = rng.integers(0, 4)  # 3 = all coordinates of the pixel
            with np.errstate(invalid="ignore", over="ignore"):
                if channel == 3:
                    pts[mask] = np.float32(bad)
                else:
                    pts[..., channel][mask] = np.float32(bad)
            np.save(d / "points.npy", pts)
            meta["points"] = "points.npy"
        elif geometry == "depth.npy":
            depth[mask] = np.float32(bad)
            np.save(d / "depth.npy", depth)
            meta["depth"] = "depth.npy"
        else:
            mm = np.clip(np.nan_to_num(depth * 1000.0), 0, 65535).astype(np.uint16)
            mm[mask] = 0 if not np.isfinite(bad) or bad <= 0 else int(min(bad * 1000, 65535))
            cv2.imwrite(str(d / "depth.png"), mm)
            meta["depth"] = "depth.png"
        (d / "capture.json").write_text(json.dumps(meta))
        cap = load_capture(d)  # a valid capture: must load
        check_capture(cap)
        result = default_engine.run(cap)  # and must run: no StageError, no other exception
        assert isinstance(result, Result)
        for it in result.items:
            assert np.isfinite(it.pose).all() and all(np.isfinite(s) and s > 0 for s in it.size)
            assert np.isfinite(it.score)
        out = write_result(Path(tmp) / "result.json", result)
        assert len(load_result(out).items) == len(result.items)


def test_npy_header_claiming_a_huge_array_is_not_allocated(base_dir, tmp_path):
    """Found while fuzzing the geometry file: a lying header made np.load allocate 112 GiB."""
    hdr = np.lib.format.header_data_from_array_1_0(np.zeros((H, W, 3), np.float32))
    hdr["shape"] = (100000, 100000, 3)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, hdr)
    for f in base_dir.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    (tmp_path / "capture.json").write_text(json.dumps(VALID_META))
    (tmp_path / "points.npy").write_bytes(buf.getvalue() + b"\0" * 64)
    assert load_or_error(tmp_path) is None


@given(h=st.integers(1, 20), w=st.integers(1, 24), log_fx=st.floats(-3.0, 7.0), log_ratio=st.floats(-1.0, 1.0),
       cx=st.floats(-1e4, 1e4), cy=st.floats(-1e4, 1e4), log_z=st.floats(-4.0, 2.9),
       scene=st.sampled_from(["flat", "box", "random", "steps", "tilted"]), nan_frac=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**16))
def test_fuzz_default_pipeline_extreme_intrinsics_and_depths(default_engine, h, w, log_fx, log_ratio, cx, cy, log_z,
                                                             scene, nan_frac, seed):
    """Any accepted camera (focal lengths 1e-3..1e7 px, off-image principal points) and depths from
    0.1 mm to 800 m: the default pipeline returns a valid result."""
    rng = np.random.default_rng(seed)
    fx = 10.0 ** log_fx
    fy = min(max(fx * 10.0 ** log_ratio, 1e-3), 1e7)
    cam = Camera(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy)
    depth = (_scene_depth(scene, h, w, rng) / 2.6 * 10.0 ** log_z).astype(np.float32)
    depth[rng.random((h, w)) < nan_frac] = np.nan
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "extreme"
        d.mkdir()
        cv2.imwrite(str(d / "intensity.png"), (rng.random((h, w)) * 255).astype(np.uint8))
        np.save(d / "depth.npy", depth)
        meta = {"format": "depal.capture/1", "camera": cam.to_json(), "intensity": "intensity.png",
                "depth": "depth.npy"}
        (d / "capture.json").write_text(json.dumps(meta))
        cap = load_capture(d)
        check_capture(cap)
        result = default_engine.run(cap)
        for it in result.items:
            assert np.isfinite(it.pose).all() and all(np.isfinite(s) and s > 0 for s in it.size)
