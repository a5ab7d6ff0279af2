"""FORMATS.md readers and writers: every capture variant, every bad file, atomic results."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from framework.errors import CaptureError, OutputExistsError
from framework.io import load_capture, load_gt, load_result, write_capture, write_gt, write_result
from framework.types import Camera, Capture, Item, Result

CAM = Camera(width=8, height=6, fx=10.0, fy=10.0, cx=3.5, cy=2.5)


def make_capture():
    depth = np.full((6, 8), 2.0, dtype=np.float32)
    depth[2:4, 2:5] = 1.5
    pts = CAM.unproject_depth(depth)
    pts[0, 0] = np.nan
    inten = np.linspace(0, 1, 48, dtype=np.float32).reshape(6, 8)
    return Capture(intensity=inten, points=pts, camera=CAM, name="c")


def write_scene(d, geometry="points", intensity="gray8", meta_overrides=None):
    d.mkdir(parents=True, exist_ok=True)
    cap = make_capture()
    meta = {"format": "depal.capture/1", "camera": CAM.to_json(), "intensity": "intensity.png"}
    if intensity == "gray8":
        cv2.imwrite(str(d / "intensity.png"), (cap.intensity * 255).round().astype(np.uint8))
    elif intensity == "gray16":
        cv2.imwrite(str(d / "intensity.png"), (cap.intensity * 65535).round().astype(np.uint16))
    elif intensity == "color":
        g = (cap.intensity * 255).round().astype(np.uint8)
        cv2.imwrite(str(d / "intensity.png"), np.dstack([g, g, g]))
    if geometry == "points":
        np.save(d / "points.npy", cap.points)
        meta["points"] = "points.npy"
    elif geometry == "depth_npy":
        np.save(d / "depth.npy", cap.points[..., 2])
        meta["depth"] = "depth.npy"
    elif geometry == "depth_png":
        mm = np.nan_to_num(cap.points[..., 2] * 1000).round().astype(np.uint16)
        cv2.imwrite(str(d / "depth.png"), mm)
        meta["depth"] = "depth.png"
    meta.update(meta_overrides or {})
    (d / "capture.json").write_text(json.dumps(meta))
    return cap


@pytest.mark.parametrize("geometry", ["points", "depth_npy", "depth_png"])
@pytest.mark.parametrize("intensity", ["gray8", "gray16", "color"])
def test_capture_variants_load_identically(tmp_path, geometry, intensity):
    ref = write_scene(tmp_path / "s", geometry, intensity)
    cap = load_capture(tmp_path / "s")
    assert cap.points.dtype == np.float32 and cap.points.shape == (6, 8, 3)
    assert cap.intensity.dtype == np.float32
    np.testing.assert_allclose(cap.intensity, ref.intensity, atol=1 / 255 + 1e-6)
    assert np.isnan(cap.points[0, 0]).all()
    np.testing.assert_allclose(cap.points[1:, 1:], ref.points[1:, 1:], atol=1e-3)
    assert cap.name == "s"


def test_depth_zero_means_no_measurement(tmp_path):
    write_scene(tmp_path / "s", "depth_png")
    cap = load_capture(tmp_path / "s")
    assert not cap.valid[0, 0] and cap.valid[1, 1]


def expect(path_frag, field_frag, fn):
    with pytest.raises(CaptureError) as info:
        fn()
    msg = str(info.value)
    assert path_frag in msg and field_frag in msg, msg
    return msg


def test_missing_capture_json(tmp_path):
    (tmp_path / "s").mkdir()
    expect("capture.json", "not found", lambda: load_capture(tmp_path / "s"))


def test_not_a_directory(tmp_path):
    expect("nope", "not a directory", lambda: load_capture(tmp_path / "nope"))


def test_bad_json(tmp_path):
    write_scene(tmp_path / "s")
    (tmp_path / "s" / "capture.json").write_text("{not json")
    expect("capture.json", "invalid JSON at line 1", lambda: load_capture(tmp_path / "s"))


def test_wrong_format_tag(tmp_path):
    write_scene(tmp_path / "s", meta_overrides={"format": "depal.capture/9"})
    expect("capture.json", "format", lambda: load_capture(tmp_path / "s"))


def test_both_points_and_depth(tmp_path):
    write_scene(tmp_path / "s", meta_overrides={"depth": "depth.npy"})
    expect("capture.json", "exactly one", lambda: load_capture(tmp_path / "s"))


def test_unknown_field(tmp_path):
    write_scene(tmp_path / "s", meta_overrides={"colour": "x"})
    expect("capture.json", "colour", lambda: load_capture(tmp_path / "s"))


@pytest.mark.parametrize("field,value,frag", [
    ("fx", 0, "camera.fx"), ("fy", -1, "camera.fy"), ("cx", "a", "camera.cx"), ("width", 1.5, "camera.width"),
])
def test_bad_intrinsics(tmp_path, field, value, frag):
    cam = CAM.to_json()
    cam[field] = value
    write_scene(tmp_path / "s", meta_overrides={"camera": cam})
    expect("capture.json", frag, lambda: load_capture(tmp_path / "s"))


def test_missing_camera_field(tmp_path):
    cam = CAM.to_json()
    del cam["cy"]
    write_scene(tmp_path / "s", meta_overrides={"camera": cam})
    expect("capture.json", "camera.cy", lambda: load_capture(tmp_path / "s"))


def test_points_wrong_dtype(tmp_path):
    write_scene(tmp_path / "s")
    np.save(tmp_path / "s" / "points.npy", np.zeros((6, 8, 3), dtype=np.float64))
    expect("points.npy", "float32", lambda: load_capture(tmp_path / "s"))


def test_points_wrong_shape(tmp_path):
    write_scene(tmp_path / "s")
    np.save(tmp_path / "s" / "points.npy", np.zeros((6, 7, 3), dtype=np.float32))
    expect("points.npy", "shape must be (6, 8, 3)", lambda: load_capture(tmp_path / "s"))


def test_missing_points_file(tmp_path):
    write_scene(tmp_path / "s")
    (tmp_path / "s" / "points.npy").unlink()
    expect("points.npy", "not found", lambda: load_capture(tmp_path / "s"))


def test_corrupt_npy(tmp_path):
    write_scene(tmp_path / "s")
    (tmp_path / "s" / "points.npy").write_bytes(b"\x93NUMPY garbage")
    expect("points.npy", "not a readable .npy", lambda: load_capture(tmp_path / "s"))


def test_corrupt_png(tmp_path):
    write_scene(tmp_path / "s")
    (tmp_path / "s" / "intensity.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    expect("intensity.png", "not a readable PNG", lambda: load_capture(tmp_path / "s"))


def test_image_size_mismatch(tmp_path):
    write_scene(tmp_path / "s")
    cv2.imwrite(str(tmp_path / "s" / "intensity.png"), np.zeros((5, 8), np.uint8))
    expect("intensity.png", "is 8x5 but camera is 8x6", lambda: load_capture(tmp_path / "s"))


def test_depth_png_must_be_16_bit(tmp_path):
    write_scene(tmp_path / "s", "depth_png")
    cv2.imwrite(str(tmp_path / "s" / "depth.png"), np.zeros((6, 8), np.uint8))
    expect("depth.png", "uint16", lambda: load_capture(tmp_path / "s"))


def test_infinite_and_absurd_points_become_invalid(tmp_path):
    write_scene(tmp_path / "s")
    pts = np.load(tmp_path / "s" / "points.npy")
    pts[1, 1] = np.inf
    pts[1, 2] = (0, 0, 1e9)
    pts[1, 3] = (0, 0, -2)
    np.save(tmp_path / "s" / "points.npy", pts)
    cap = load_capture(tmp_path / "s")
    assert not cap.valid[1, 1:4].any() and cap.valid[2, 2]


def test_write_capture_roundtrip_and_no_overwrite(tmp_path):
    cap = make_capture()
    write_capture(tmp_path / "w", cap, sensor="test")
    back = load_capture(tmp_path / "w")
    np.testing.assert_array_equal(np.isnan(back.points), np.isnan(cap.points))
    with pytest.raises(OutputExistsError):
        write_capture(tmp_path / "w", cap)


def make_result():
    pose = np.eye(4)
    pose[:3, 3] = (0.1, 0.2, 2.5)
    pose[:3, 2] = (0, 0, -1)
    pose[:3, 1] = (0, -1, 0)
    item = Item(kind="box", pose=pose, size=(0.4, 0.3), score=0.9, stages={"grouper": "single", "pose": "p"})
    return Result(items=(item,), timing_ms={"segment": 1.0, "classify": 0.5, "group": 0.1, "pose": 2.0,
                                            "total": 4.0})


def test_result_json_follows_formats(tmp_path):
    out = write_result(tmp_path / "r.json", make_result())
    data = json.loads(out.read_text())
    assert data["format"] == "depal.result/1"
    assert set(data) == {"format", "items", "timing_ms"}
    item = data["items"][0]
    assert set(item) == {"id", "kind", "pose", "size", "score", "pick_order", "stages"}
    assert item["id"] == "det-0" and item["pick_order"] == 0 and item["size"] == [0.4, 0.3]
    assert set(data["timing_ms"]) == {"segment", "classify", "group", "pose", "total"}
    back = load_result(out)
    np.testing.assert_allclose(back.items[0].pose, make_result().items[0].pose)


def test_result_never_silently_overwritten(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("keep me")
    with pytest.raises(OutputExistsError):
        write_result(path, make_result())
    assert path.read_text() == "keep me"
    write_result(path, make_result(), overwrite=True)
    assert json.loads(path.read_text())["format"] == "depal.result/1"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temp files left


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    import framework.io as fio

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(fio.json, "dumps", boom)
    with pytest.raises(OSError):
        write_result(tmp_path / "r.json", make_result())
    assert list(tmp_path.iterdir()) == []


def test_gt_roundtrip_and_errors(tmp_path, two_box_scene):
    _, gt = two_box_scene
    path = write_gt(tmp_path / "gt.json", gt)
    back = load_gt(path)
    assert [g.id for g in back] == ["item-0", "item-1"]
    np.testing.assert_allclose(back[0].pose, gt[0].pose, atol=1e-6)
    data = json.loads(path.read_text())
    data["items"][0]["size"] = [0.1, 0.3, 0.2]
    path.write_text(json.dumps(data))
    expect("gt.json", "items[0].size", lambda: load_gt(path))
    data["items"][0]["size"] = [0.3, 0.1, 0.2]
    data["items"][0]["kind"] = "crate"
    path.write_text(json.dumps(data))
    expect("gt.json", "items[0].kind", lambda: load_gt(path))
    data["items"][0]["kind"] = "box"
    data["items"][1]["pose"] = [[1, 0, 0, 0]] * 4
    path.write_text(json.dumps(data))
    expect("gt.json", "items[1].pose", lambda: load_gt(path))


def test_outputs_get_the_usual_file_mode(tmp_path):
    import os
    import stat

    from framework.io import default_file_mode

    out = write_result(tmp_path / "r.json", make_result())
    assert stat.S_IMODE(os.stat(out).st_mode) == default_file_mode()  # not mkstemp's 0600


def test_write_capture_refuses_an_unknown_intensity_depth(tmp_path):
    with pytest.raises(ValueError, match="intensity_bits must be 8, 10, 12 or 16"):
        write_capture(tmp_path / "w", make_capture(), intensity_bits=14)
    assert not (tmp_path / "w").exists()


@pytest.mark.parametrize("geometry", ["points", "depth_npy"])
def test_geometry_in_millimetres_is_refused_with_the_reason(tmp_path, geometry):
    write_scene(tmp_path / "s", geometry)
    name = "points.npy" if geometry == "points" else "depth.npy"
    arr = np.load(tmp_path / "s" / name)
    np.save(tmp_path / "s" / name, (arr * 1000.0).astype(np.float32))  # a sensor 2-3 m away, in mm
    expect(name, "look like millimetres", lambda: load_capture(tmp_path / "s"))
    np.save(tmp_path / "s" / name, arr)  # metres
    n_valid = int(load_capture(tmp_path / "s").valid.sum())
    arr = arr.copy()
    if arr.ndim == 3:
        arr[1, 1, 2] = 5000.0  # one absurd value among metres: garbage, not millimetres
    else:
        arr[1, 1] = 5000.0
    np.save(tmp_path / "s" / name, arr)
    assert int(load_capture(tmp_path / "s").valid.sum()) == n_valid - 1


def test_a_depth_array_of_the_wrong_shape_is_refused_before_any_unit_check(tmp_path):
    """Regression (long fuzz run): the millimetre check indexed a (H, W, 0) depth.npy."""
    write_scene(tmp_path / "s", "depth_npy")
    np.save(tmp_path / "s" / "depth.npy", np.zeros((6, 8, 0), np.float32))
    expect("depth.npy", "shape must be (6, 8)", lambda: load_capture(tmp_path / "s"))
