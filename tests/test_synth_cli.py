"""``depal synth``: documented files, byte-for-byte determinism, scenes independent of N, refusal
to overwrite, layout round trip, and layout-file errors that name the file and field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from framework.cli import build_parser, main
from framework.errors import ConfigError
from framework.io import load_capture, load_gt
from plugins.synth.layouts import MIXES, TABLE1_ITEMS, LayoutError, load_layout, sample_layout
from plugins.synth.source import SyntheticSource

FAST = ["--scale", "0.25", "--quiet"]


def _files(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_writes_documented_files_and_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["synth", "--out", str(a), "--scenes", "2", "--seed", "3", "--preview", *FAST]) == 0
    assert main(["synth", "--out", str(b), "--scenes", "2", "--seed", "3", "--preview", *FAST]) == 0
    for name in ("capture.json", "intensity.png", "points.npy", "gt.json", "layout.yaml", "preview.png"):
        assert (a / "scene-0001" / name).is_file(), name
    fa, fb = _files(a), _files(b)
    assert fa == fb  # byte for byte
    cap = load_capture(a / "scene-0000")
    assert cap.points.shape == (256, 320, 3)
    gt = load_gt(a / "scene-0000" / "gt.json")
    assert gt and all(g.size[0] >= g.size[1] for g in gt)
    # scene 1 alone (--start 1) is the same scene: independent of how many are made
    c = tmp_path / "c"
    assert main(["synth", "--out", str(c), "--scenes", "1", "--start", "1", "--seed", "3", "--preview", *FAST]) == 0
    assert _files(c / "scene-0001") == _files(a / "scene-0001")


def test_refuses_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s"
    assert main(["synth", "--out", str(out), "--scenes", "1", *FAST]) == 0
    before = _files(out)
    assert main(["synth", "--out", str(out), "--scenes", "1", "--seed", "9", *FAST]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert _files(out) == before
    assert main(["synth", "--out", str(out), "--scenes", "1", "--seed", "9", "--overwrite", *FAST]) == 0
    assert _files(out) != before


def test_written_layout_renders_the_same_scene(tmp_path: Path) -> None:
    out = tmp_path / "r"
    assert main(["synth", "--out", str(out), "--scenes", "1", "--seed", "4", *FAST]) == 0
    again = tmp_path / "again"
    layout = out / "scene-0000" / "layout.yaml"
    assert main(["synth", "--out", str(again), "--layout", str(layout), "--seed", "4", *FAST]) == 0
    assert _files(again / "scene-0000") == _files(out / "scene-0000")


def test_help_lists_mixes_and_sensors() -> None:
    text = build_parser()._subparsers._group_actions[0].choices["synth"].format_help()
    for name in (*MIXES, "structured_light", "rgbd_consumer"):
        assert name in text


def test_bad_arguments_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--out", str(tmp_path), "--mix", "tabel1", *FAST]) == 2
    assert "did you mean 'table1'" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path), "--sensor", "lidar", *FAST]) == 2
    assert "unknown sensor 'lidar'" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path), "--layout", str(tmp_path / "none.yaml"), *FAST]) == 2
    assert "none.yaml: layout file not found" in capsys.readouterr().err


def test_camera_overrides_render_the_same_layouts_from_another_camera(tmp_path: Path) -> None:
    import yaml

    base, moved = tmp_path / "base", tmp_path / "moved"
    assert main(["synth", "--out", str(base), "--scenes", "1", "--seed", "3", *FAST]) == 0
    assert main(["synth", "--out", str(moved), "--scenes", "1", "--seed", "3", "--camera-distance", "3.8",
                 "--camera-tilt", "6,-5", "--resolution", "1024x768", *FAST]) == 0
    a = yaml.safe_load((base / "scene-0000" / "layout.yaml").read_text())
    b = yaml.safe_load((moved / "scene-0000" / "layout.yaml").read_text())
    assert b["items"] == a["items"]  # the same scene
    assert b["camera"]["distance_m"] == 3.8 and b["camera"]["tilt_deg"] == [6.0, -5.0]
    assert b["camera"]["resolution_px"] == [1024, 768]
    cap_a, cap_b = load_capture(base / "scene-0000"), load_capture(moved / "scene-0000")
    assert cap_b.shape == (192, 256)  # 1024x768 at --scale 0.25
    assert np.nanmin(cap_b.points[..., 2]) > np.nanmin(cap_a.points[..., 2]) + 0.5  # the camera is farther


@pytest.mark.parametrize(("args", "message"), [
    (["--camera-tilt", "12,0"], "--camera-tilt: each tilt must be within +-10 degrees"),
    (["--camera-tilt", "6"], "--camera-tilt: expected X,Y"),
    (["--resolution", "8x8"], "--resolution: width and height must be within 16..20000"),
    (["--resolution", "wide"], "--resolution: expected WxH"),
    (["--camera-distance", "9"], "--camera-distance: Input should be less than or equal to 6"),
])
def test_bad_camera_overrides_exit_2_naming_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     args: list[str], message: str) -> None:
    assert main(["synth", "--out", str(tmp_path / "s"), "--scenes", "1", *args, *FAST]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def _bad(tmp_path: Path, text: str) -> LayoutError:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(LayoutError) as info:
        SyntheticSource(SyntheticSource.Params(layout_file=str(path)))
    assert str(path) in str(info.value)
    assert isinstance(info.value, ConfigError)
    return info.value


@pytest.mark.parametrize(("text", "location", "message"), [
    ("items:\n  - {category: box, position_m: [0, 0], size: [0.3, 0.2, 0.2]}\n", "items.0.size (line 2)",
     "did you mean 'size_m'"),
    ("items:\n  - {category: box, position_m: [0, 0]}\n", "items.0 (line 2)", "category 'box' needs size_m"),
    ("items:\n  - {category: bottles, position_m: [0, 0], grid: [2, 3], diameter_m: 0.08}\n", "items.0",
     "needs height_m"),
    ("items:\n  - {category: crate, position_m: [0, 0]}\n", "items.0.category", "'case', 'box'"),
    ("camera: {sensor: lidar}\n", "camera", "unknown sensor 'lidar'"),
    ("camera:\n  distance_m: -1\n", "camera.distance_m (line 2)", "greater than or equal to 0.3"),
    ("items:\n  - {category: box, position_m: [0, 0], size_m: [0.3, 0.2]}\n", "items.0.size_m", ""),
    ("items: [\n", "", "YAML syntax error"),
])
def test_layout_errors_name_file_and_field(tmp_path: Path, text: str, location: str, message: str) -> None:
    err = _bad(tmp_path, text)
    assert location in str(err)
    assert message in str(err)


def test_shipped_layouts_load() -> None:
    root = Path(__file__).resolve().parents[1] / "configs" / "layouts"
    names = sorted(p.name for p in root.glob("*.yaml"))
    assert {"demo.yaml", "tight_bottles.yaml"} <= set(names)
    for p in root.glob("*.yaml"):
        assert load_layout(p).items


def test_table1_mix_follows_the_paper_category_shares() -> None:
    counts = dict.fromkeys(TABLE1_ITEMS, 0)
    n = 0
    for i in range(175):
        layout = sample_layout(np.random.default_rng(np.random.SeedSequence([1, i, 0])), MIXES["table1"])
        for it in layout.items:
            counts[it.category] += 1 if it.category != "boxes" or it.grid is None else it.grid[0] * it.grid[1]
        n += len(layout.items)
        assert layout.camera.sensor == "structured_light"
        assert 2.4 <= layout.camera.distance_m <= 3.2
        assert np.hypot(*layout.camera.tilt_deg) <= 3.0 + 1e-9
    total = sum(counts.values())
    assert n / 175 > 8
    for cat, target in TABLE1_ITEMS.items():
        assert abs(counts[cat] / total - target / sum(TABLE1_ITEMS.values())) < 0.05, cat


def test_intensity_bits_write_what_sensors_of_that_depth_write(tmp_path: Path) -> None:
    import cv2

    images = {}
    for bits in (8, 12):
        out = tmp_path / f"b{bits}"
        assert main(["synth", "--out", str(out), "--scenes", "1", "--seed", "2", "--intensity-bits", str(bits),
                     *FAST]) == 0
        images[bits] = cv2.imread(str(out / "scene-0000" / "intensity.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(np.load(out / "scene-0000" / "points.npy"),
                                      np.load(tmp_path / "b8" / "scene-0000" / "points.npy"))
    assert images[8].dtype == np.uint8 and images[12].dtype == np.uint16
    assert 0 < int(images[12].max()) <= 4095  # a 12-bit range in a 16-bit file
    # the same image, quantised to 12 instead of 8 bits
    np.testing.assert_allclose(images[12] / 4095.0, images[8] / 255.0, atol=0.5 / 255 + 0.5 / 4095)


def test_the_ideal_sensor_measures_every_visible_pixel_exactly(tmp_path: Path) -> None:
    out = {}
    for sensor in ("ideal", "structured_light"):
        assert main(["synth", "--out", str(tmp_path / sensor), "--scenes", "1", "--seed", "5", "--sensor", sensor,
                     *FAST]) == 0
        out[sensor] = load_capture(tmp_path / sensor / "scene-0000")

    def floor_residual_mm(cap) -> float:
        pts = cap.points[cap.valid].astype(np.float64)
        floor = pts[pts[:, 2] > np.percentile(pts[:, 2], 97)]  # the farthest points: the floor
        a = np.c_[floor[:, :2], np.ones(len(floor))]
        coef, *_ = np.linalg.lstsq(a, floor[:, 2], rcond=None)
        return float(np.abs(a @ coef - floor[:, 2]).max() * 1000)

    ideal, real = out["ideal"], out["structured_light"]
    assert ideal.valid.mean() > real.valid.mean() and ideal.valid.mean() > 0.95
    assert floor_residual_mm(ideal) < 0.05 < floor_residual_mm(real)  # no depth noise at all
