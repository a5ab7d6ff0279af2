"""Hard inputs: malformed captures and configs give one-line DepalErrors naming file and field;
degenerate but valid captures run through the real default pipeline. Each case here is a crash
found by probing or fuzzing (tests/test_fuzz_*.py) and fixed, kept as a plain regression test."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from framework.cli import main
from framework.commands.common import DEFAULT_CONFIG
from framework.config import MAX_CONFIG_BYTES, load_config, parse_yaml
from framework.engine import Engine
from framework.errors import CaptureError, ConfigError
from framework.io import load_capture, load_result
from framework.types import Camera, Capture, Result

H, W = 6, 8
CAM = {"width": W, "height": H, "fx": 10.0, "fy": 10.0, "cx": 3.5, "cy": 2.5}


def write_capture_dir(d: Path, h: int = H, w: int = W, meta: dict | None = None, points=None,
                      intensity=None) -> Path:
    """A capture directory with a flat 2 m scene; ``meta`` entries override capture.json."""
    d.mkdir(parents=True, exist_ok=True)
    cam = {"width": w, "height": h, "fx": 10.0, "fy": 10.0, "cx": (w - 1) / 2, "cy": (h - 1) / 2}
    m = {"format": "depal.capture/1", "camera": cam, "intensity": "intensity.png", "points": "points.npy"}
    m.update(meta or {})
    (d / "capture.json").write_text(json.dumps(m))
    cv2.imwrite(str(d / "intensity.png"), np.full((h, w), 128, np.uint8) if intensity is None else intensity)
    if points is None:
        points = Camera(w, h, 10.0, 10.0, (w - 1) / 2, (h - 1) / 2).unproject_depth(np.full((h, w), 2.0, np.float32))
    np.save(d / "points.npy", points)
    return d


def one_line_error(capsys, argv: list[str]) -> str:
    """Run the CLI; it must exit 2 with exactly one stderr line and no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("depal: error: ") and "Traceback" not in err, err
    return err


# -- captures: malformed -> CaptureError naming file and field ----------------------------------
def huge_header_npy() -> bytes:
    """A .npy whose header claims a 120 GB array, followed by 100 bytes."""
    hdr = np.lib.format.header_data_from_array_1_0(np.zeros((H, W, 3), np.float32))
    hdr["shape"] = (100000, 100000, 3)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, hdr)
    return buf.getvalue() + b"\0" * 100


@pytest.mark.parametrize("case,file_frag,field_frag", [
    ("bigint_fx", "capture.json", "camera.fx"),          # was OverflowError in math.isfinite
    ("tiny_fx", "capture.json", "camera.fx"),            # was ZeroDivisionError in pixel areas
    ("huge_fy", "capture.json", "camera.fy"),
    ("huge_cx", "capture.json", "camera.cx"),
    ("deep_json", "capture.json", "nesting"),            # was RecursionError
    ("nul_name", "capture.json", "points"),
    ("huge_npy_header", "points.npy", "points"),         # was a 112 GiB allocation (MemoryError)
    ("truncated_npy", "points.npy", "points"),
    ("npz_archive", "points.npy", "points"),
    ("object_npy", "points.npy", "points"),
    ("empty_npy", "points.npy", "points"),
    ("big_endian", "points.npy", "float32"),
    ("empty_png", "intensity.png", "intensity"),
    ("truncated_png", "intensity.png", "intensity"),
    ("float_tiff_as_png", "intensity.png", "8- or 16-bit"),
    ("json_is_dir", "capture.json", "cannot read"),
    ("non_utf8_json", "capture.json", "cannot read"),
    ("all_nan_depth_png_as_npy", "depth.npy", "float32"),
])
def test_malformed_capture_is_one_line_exit_2(tmp_path, capsys, case, file_frag, field_frag):
    d = write_capture_dir(tmp_path / "s")
    meta = json.loads((d / "capture.json").read_text())
    if case == "bigint_fx":
        meta["camera"]["fx"] = 10**400
    elif case == "tiny_fx":
        meta["camera"]["fx"] = 1e-300
    elif case == "huge_fy":
        meta["camera"]["fy"] = 1e300
    elif case == "huge_cx":
        meta["camera"]["cx"] = 1e300
    elif case == "nul_name":
        meta["points"] = "po\u0000ints.npy"
    elif case == "huge_npy_header":
        (d / "points.npy").write_bytes(huge_header_npy())
    elif case == "truncated_npy":
        (d / "points.npy").write_bytes((d / "points.npy").read_bytes()[:200])
    elif case == "npz_archive":
        buf = io.BytesIO()
        np.savez(buf, points=np.zeros((H, W, 3), np.float32))
        (d / "points.npy").write_bytes(buf.getvalue())
    elif case == "object_npy":
        np.save(d / "points.npy", np.array([None, 1], dtype=object), allow_pickle=True)
    elif case == "empty_npy":
        (d / "points.npy").write_bytes(b"")
    elif case == "big_endian":
        np.save(d / "points.npy", np.zeros((H, W, 3), ">f4"))
    elif case == "empty_png":
        (d / "intensity.png").write_bytes(b"")
    elif case == "truncated_png":
        (d / "intensity.png").write_bytes((d / "intensity.png").read_bytes()[:40])
    elif case == "float_tiff_as_png":
        cv2.imwrite(str(d / "x.tiff"), np.zeros((H, W), np.float32))
        (d / "x.tiff").replace(d / "intensity.png")
    elif case == "all_nan_depth_png_as_npy":
        del meta["points"]
        meta["depth"] = "depth.npy"
        np.save(d / "depth.npy", np.full((H, W), np.nan))  # float64
    if case == "deep_json":
        (d / "capture.json").write_text("[" * 100000 + "]" * 100000)
    elif case == "json_is_dir":
        (d / "capture.json").unlink()
        (d / "capture.json").mkdir()
    elif case == "non_utf8_json":
        (d / "capture.json").write_bytes(b"\xff\xfe{}")
    else:
        (d / "capture.json").write_text(json.dumps(meta))
    with pytest.raises(CaptureError) as info:
        load_capture(d)
    msg = str(info.value)
    assert file_frag in msg and field_frag in msg, msg
    assert "\n" not in msg and len(msg) < 400
    err = one_line_error(capsys, ["run", str(d), "--quiet"])
    assert file_frag in err
    assert not (d / "result.json").exists()


@pytest.mark.parametrize("h,w", [(1, 1), (1, 9), (9, 1)])
@pytest.mark.parametrize("bits", [8, 16, "colour"])
def test_tiny_images_load(tmp_path, h, w, bits):
    inten = {8: np.full((h, w), 255, np.uint8), 16: np.full((h, w), 65535, np.uint16),
             "colour": np.full((h, w, 3), 255, np.uint8)}[bits]
    cap = load_capture(write_capture_dir(tmp_path / "s", h, w, intensity=inten))
    assert cap.shape == (h, w) and cap.points.shape == (h, w, 3)
    np.testing.assert_allclose(cap.intensity, 1.0)


# -- the real default pipeline on degenerate but valid captures ---------------------------------
@pytest.fixture(scope="module")
def default_engine() -> Engine:
    return Engine.from_file(DEFAULT_CONFIG)


def depth_capture(depth: np.ndarray, fx: float = 250.0, intensity: np.ndarray | None = None) -> Capture:
    h, w = depth.shape
    cam = Camera(width=w, height=h, fx=fx, fy=fx, cx=(w - 1) / 2, cy=(h - 1) / 2)
    inten = np.full((h, w), 0.5, np.float32) if intensity is None else intensity.astype(np.float32)
    return Capture(intensity=inten, points=cam.unproject_depth(depth.astype(np.float32)), camera=cam, name="deg")


def _box_scene(h: int = 64, w: int = 80) -> np.ndarray:
    d = np.full((h, w), 2.6)
    d[16:48, 20:60] = 2.3
    return d


def _degenerate(name: str) -> np.ndarray:
    rng = np.random.default_rng(7)
    if name == "all_nan":
        return np.full((32, 40), np.nan)
    if name == "one_by_one":
        return np.full((1, 1), 2.5)
    if name == "one_row":
        return np.full((1, 40), 2.5)
    if name == "one_column":
        return np.full((40, 1), 2.5)
    if name == "two_by_two":
        return np.full((2, 2), 2.5)
    if name == "constant":
        return np.full((32, 40), 2.5)
    if name == "single_pixel":
        d = np.full((32, 40), np.nan)
        d[10, 10] = 2.5
        return d
    if name == "huge_depth":
        return np.full((32, 40), 900.0)
    if name == "tiny_depth":
        return np.full((32, 40), 1e-6)
    if name == "nan_islands":
        d = _box_scene()
        d[rng.random(d.shape) < 0.3] = np.nan
        return d
    if name == "checkerboard_nan":
        d = _box_scene()
        d[np.add.outer(np.arange(d.shape[0]), np.arange(d.shape[1])) % 2 == 0] = np.nan
        return d
    if name == "column_stripes_nan":
        d = _box_scene()
        d[:, ::2] = np.nan
        return d
    if name == "random_depth":
        return rng.uniform(2.0, 3.0, (32, 40))
    raise KeyError(name)


NO_ITEMS = ("all_nan", "one_by_one", "one_row", "one_column", "two_by_two", "single_pixel", "tiny_depth",
            "checkerboard_nan", "column_stripes_nan")


@pytest.mark.parametrize("name", [*NO_ITEMS, "constant", "huge_depth", "nan_islands", "random_depth"])
def test_default_pipeline_survives_degenerate_captures(default_engine, name):
    result = default_engine.run(depth_capture(_degenerate(name)))
    assert isinstance(result, Result)
    for it in result.items:
        assert np.isfinite(it.pose).all() and all(s > 0 for s in it.size)
    if name in NO_ITEMS:
        assert result.items == ()


def test_default_pipeline_with_huge_focal_length_and_tiny_depth(default_engine):
    """Metric windows at a 4 nm pixel footprint were 5e6-pixel box filters (std::bad_alloc);
    they are now capped at the image size."""
    rng = np.random.default_rng(1)
    depth = np.full((15, 29), 4e-4)
    depth[rng.random(depth.shape) < 0.1] = np.nan
    cap = depth_capture(depth, fx=1e5, intensity=np.round(rng.random(depth.shape)))
    result = default_engine.run(cap)
    assert result.items == ()


def test_watershed_windows_are_capped_by_the_image():
    from plugins.watershed_edges import metres_to_px

    assert metres_to_px(0.02, 0.002, 1001) == pytest.approx(10.0)
    assert metres_to_px(0.02, 1e-9, 31) == 31.0
    assert metres_to_px(0.02, 0.0, 31) == 31.0 and metres_to_px(0.0, 0.0, 31) == 0.0
    assert metres_to_px(0.02, float("inf"), 31) == 0.0


def test_empty_scene_writes_an_empty_result(tmp_path, capsys):
    """An all-NaN cloud (nothing measured) is a valid capture with no items: exit 0, items []."""
    d = write_capture_dir(tmp_path / "s", 24, 32, points=np.full((24, 32, 3), np.nan, np.float32))
    assert main(["run", str(d), "--quiet"]) == 0
    data = json.loads((d / "result.json").read_text())
    assert data["items"] == [] and data["format"] == "depal.result/1"
    assert load_result(d / "result.json").items == ()


# -- configs ------------------------------------------------------------------------------------
def test_duplicate_key_is_refused_with_its_line(write_yaml):
    path = write_yaml("dup.yaml", "seed: 1\nsegmenter: {plugin: a}\nseed: 2\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert "dup.yaml" in msg and "duplicate key 'seed'" in msg and "line 3" in msg and "line 1" in msg


def test_duplicate_key_in_flow_mapping_and_merge_keys():
    with pytest.raises(ConfigError, match="duplicate key 'a'"):
        parse_yaml("x: {a: 1, a: 2}\n", "f.yaml")
    # a key merged in with << may be overridden: that is not a duplicate
    assert parse_yaml("b: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n", "f.yaml")["c"] == {"x": 3, "y": 2}


def test_huge_config_file_is_refused_before_parsing(write_yaml):
    path = write_yaml("huge.yaml", "description: " + "x" * (MAX_CONFIG_BYTES + 10) + "\n")
    with pytest.raises(ConfigError, match="bytes; a config may have at most"):
        load_config(path)


def test_directory_as_config_and_as_base(tmp_path, write_yaml):
    (tmp_path / "adir").mkdir()
    with pytest.raises(ConfigError, match="is a directory, not a config file"):
        load_config(tmp_path / "adir")
    site = write_yaml("site.yaml", "extends: adir\n")
    with pytest.raises(ConfigError) as info:
        load_config(site)
    assert "site.yaml" in str(info.value) and "extends" in str(info.value) and "is a directory" in str(info.value)


def test_non_utf8_and_empty_config(write_yaml, tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("description: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="latin1.yaml: cannot read"):
        load_config(bad)
    empty = write_yaml("empty.yaml", "")
    with pytest.raises(ConfigError) as info:
        load_config(empty)
    assert "empty.yaml" in str(info.value) and "segmenter" in str(info.value)


def test_seed_beyond_a_c_int_is_a_config_error(write_yaml, capsys, tmp_path):
    """A seed of 10**22 passed validation and then crashed Open3D's seed() at pose time."""
    text = DEFAULT_CONFIG.read_text().replace("seed: 0", "seed: 10000000000000000000000")
    path = write_yaml("big_seed.yaml", text)
    err = one_line_error(capsys, ["config", "check", str(path)])
    assert "big_seed.yaml" in err and "seed" in err and "2147483647" in err


def test_integer_literals_beyond_pythons_digit_limit(tmp_path, write_yaml):
    """A 5000-digit integer made json/yaml raise a bare ValueError (int max str digits)."""
    d = write_capture_dir(tmp_path / "s")
    (d / "capture.json").write_text('{"format": "depal.capture/1", "camera": {"fx": ' + "1" * 5000 + "}}")
    with pytest.raises(CaptureError, match="capture.json: invalid JSON: Exceeds the limit"):
        load_capture(d)
    with pytest.raises(ConfigError, match="big.yaml: YAML error: Exceeds the limit"):
        load_config(write_yaml("big.yaml", "seed: " + "1" * 5000 + "\n"))


def test_errors_quote_bad_values_shortly(tmp_path, write_yaml):
    d = write_capture_dir(tmp_path / "s", meta={"format": "x" * 5000, "y" * 3000: 1})
    with pytest.raises(CaptureError) as info:
        load_capture(d)
    assert len(str(info.value)) < 300 and "format" in str(info.value)
    path = write_yaml("p.yaml", DEFAULT_CONFIG.read_text().replace("alpha: 0.25", "alpha: " + "9" * 4000))
    with pytest.raises(ConfigError) as info:
        Engine.from_file(path)
    msg = str(info.value)
    assert "segmenter.params.alpha" in msg and len(msg) < 300 and "\n" not in msg


def test_yaml_reader_error_is_one_line(write_yaml):
    with pytest.raises(ConfigError) as info:
        load_config(write_yaml("nul.yaml", "seed: 1\x00\n"))
    assert "nul.yaml" in str(info.value) and "\n" not in str(info.value)


def test_int8_colour_tiff_as_intensity_is_a_capture_error(tmp_path):
    """cv2.cvtColor raised cv2.error on an int8 3-channel image (fuzzing the image files)."""
    d = write_capture_dir(tmp_path / "s")
    ok, buf = cv2.imencode(".tiff", np.zeros((H, W, 3), np.int8))
    assert ok
    (d / "intensity.png").write_bytes(buf.tobytes())
    with pytest.raises(CaptureError, match="intensity.png: intensity: must be 8- or 16-bit, got int8"):
        load_capture(d)


def test_npy_with_an_unparseable_header_is_a_capture_error(tmp_path):
    """np.load raised SyntaxError / tokenize.TokenError on a header with a flipped byte."""
    d = write_capture_dir(tmp_path / "s")
    data = bytearray((d / "points.npy").read_bytes())
    data[data.index(b"}")] = ord("[")  # the header dict is never closed
    (d / "points.npy").write_bytes(bytes(data))
    with pytest.raises(CaptureError, match="points.npy: points: not a readable .npy array"):
        load_capture(d)


def test_unknown_param_with_a_newline_in_its_name_is_one_line(write_yaml):
    """The dotted path carried the raw key, so the one-line error had a line break."""
    text = DEFAULT_CONFIG.read_text().replace("    alpha: 0.25", '    "bad\\nkey": 1\n    alpha: 0.25')
    with pytest.raises(ConfigError) as info:
        Engine.from_file(write_yaml("nl.yaml", text))
    msg = str(info.value)
    assert "\n" not in msg and "segmenter.params.'bad\\nkey'" in msg and "unknown param" in msg
