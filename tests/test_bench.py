"""``depal bench``: the command's JSON on a tiny configuration, the Open3D peer baseline on
in-memory scenes (counts, poses), and the benchmark's helpers. No assertion on any timing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scene_builder as sb

from framework.bench.peer import Open3DBaseline, PeerParams, min_area_rectangle
from framework.bench.scenes import bench_layout, grid_shape, parse_resolution, render_layout_data
from framework.bench.timing import Stats
from framework.cli import main
from framework.errors import DepalError
from framework.evaluation import score_scene
from framework.plugin_manager import build_registry, get_plugin_manager

STAGES = ("segment", "classify", "group", "pose", "total", "wall", "cpu")


@pytest.fixture(scope="module")
def bench_doc(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    code = main(["bench", "--quick", "--record", "--resolution", "128x96", "192x144", "--items", "4", "6",
                 "--large", "200x150", "--json", str(out)])
    assert code == 0
    return json.loads(out.read_text())


def _check_stats(stats: dict, n: int) -> None:
    assert stats["n"] == n
    assert 0 < stats["min_ms"] <= stats["median_ms"] <= stats["p95_ms"] <= stats["max_ms"]


def test_bench_json_pipeline_and_modes(bench_doc):
    d = bench_doc
    assert d["format"] == "depal.bench/1"
    assert set(d["machine"]) >= {"nproc", "platform", "python", "numpy", "open3d", "date_utc"}
    assert d["machine"]["nproc"] >= 1
    assert d["scenes"]["count"] == 1 and d["repeats"] == 2 and d["warmup_runs_per_scene"] == 1
    assert d["scenes"]["resolutions"] == [[320, 256]]  # table1 at --quick's scale 0.25
    pipe = d["pipeline"]
    assert pipe["runs_per_mode"] == 2
    assert set(pipe["modes"]) == {"off", "recorder_disabled", "recording"}
    for mode in pipe["modes"].values():
        for key in STAGES:
            if key == "group" and mode["stages"][key]["min_ms"] == 0:
                continue
            _check_stats(mode["stages"][key], 2)
    rec = pipe["modes"]["recording"]["stages"]
    assert {"run_only", "flush_close"} <= set(rec)
    assert pipe["recording_file_mib"] > 0
    assert set(pipe["overhead_pct"]) == {"recorder_disabled", "recording"}
    # the CPU time is the process's over the wall span: at most every core busy for all of it
    nproc = d["machine"]["nproc"]
    for name, mode in pipe["modes"].items():
        cores = pipe["cores_used"][name]
        assert cores == pytest.approx(mode["stages"]["cpu"]["median_ms"] / mode["stages"]["wall"]["median_ms"],
                                      abs=1e-3)
        assert 0 < cores <= nproc * 1.05 + 0.05


def test_bench_json_peer_recognition_memory(bench_doc):
    d = bench_doc
    assert d["peer"]["runs"] == 2
    for key in ("cloud", "voxel", "floor", "cluster", "fit", "total", "wall", "cpu"):
        _check_stats(d["peer"]["stages"][key], 2)
    assert 0 < d["peer"]["cores_used"] <= d["machine"]["nproc"] * 1.05 + 0.05
    for who in ("depal", "peer"):
        r = d["recognition"][who]
        assert r["scored"] > 0 and 0 <= r["recognised"] <= r["scored"]
        assert 0.0 <= r["rate"] <= 1.0
        assert r["rate"] == pytest.approx(r["recognised"] / r["scored"])
    assert d["time_ratio_depal_over_peer"] > 0
    mem = d["memory"]
    assert mem["process_peak_rss_mib"] > 50 and mem["tracemalloc_peak_mib"] > 0
    for key, size in (("one_run", (320, 256)), ("large_input", (200, 150))):
        p = mem[key]
        assert (p["width"], p["height"]) == size
        assert p["rss_peak_mib"] >= p["rss_before_run_mib"] > 50
        assert p["total_ms"] > 0 and p["items"] >= 0


def test_bench_json_sweeps(bench_doc):
    sw = bench_doc["sweeps"]
    res = sw["resolution"]
    assert res["layout_items"] == 6  # the median of --items 4 6
    assert [p["resolution"] for p in res["points"]] == [[128, 96], [192, 144]]
    assert [p["pixels"] for p in res["points"]] == [128 * 96, 192 * 144]
    (ratio,) = res["ratios"]  # no 1280x1024 point: the first one is the reference
    assert ratio["reference"] == [128, 96] and ratio["pixel_ratio"] == pytest.approx(2.25)
    assert ratio["time_ratio"] > 0
    items = sw["items"]
    assert items["resolution"] == [192, 144]  # the largest when 1280x1024 is not swept
    assert [p["items"] for p in items["points"]] == [4, 6]
    for p in res["points"] + items["points"]:
        assert p["runs"] == 2
        _check_stats(p["depal"]["stages"]["total"], 2)
        _check_stats(p["peer"]["stages"]["total"], 2)
    for p in items["points"]:
        assert p["recognition"]["depal"]["scored"] == p["items"]
        assert p["recognition"]["peer"]["scored"] == p["items"]


def test_bench_text_report(tmp_path, capsys):
    code = main(["bench", "--quick", "--scenes", "1", "--repeats", "1", "--resolution", "96x80", "--items", "2",
                 "--no-large"])
    assert code == 0
    out = capsys.readouterr().out
    for text in ("segment", "classify", "group", "pose", "total", "median", "p95", "1 timed runs per mode",
                 "peer baseline", "recognition", "time ratio depal / peer", "size sweep", "item sweep",
                 "cores kept busy"):
        assert text in out
    assert "large input" not in out


def test_bench_refuses_bad_arguments(tmp_path, capsys):
    assert main(["bench", "--quick", "--items", "0"]) == 2
    assert "--items" in capsys.readouterr().err
    assert main(["bench", "--quick", "--resolution", "12x9x3"]) == 2
    assert "--resolution" in capsys.readouterr().err
    existing = tmp_path / "b.json"
    existing.write_text("{}")
    assert main(["bench", "--quick", "--json", str(existing)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["bench", "--quick", "--config", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err


# -- the peer baseline -------------------------------------------------------------------------
BOXES = [sb.BoxTop(-0.35, -0.2, 0.40, 0.30, 0.30, yaw_deg=10.0), sb.BoxTop(0.25, -0.22, 0.35, 0.25, 0.22),
         sb.BoxTop(-0.3, 0.28, 0.30, 0.20, 0.40, yaw_deg=-25.0), sb.BoxTop(0.3, 0.27, 0.5, 0.3, 0.26, yaw_deg=90.0)]


def _yaw_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two long axes (3,), modulo 180 degrees."""
    c = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(min(1.0, c))))


def test_peer_finds_boxes_with_poses():
    scene = sb.Scene(boxes=BOXES)
    cap = sb.render(scene, sb.camera(640, 512, fx=1000.0), seed=3)
    result = Open3DBaseline(PeerParams(), seed=0).run(cap)
    gts = [sb.box_gt(f"b{i}", b, scene.camera_height_m) for i, b in enumerate(BOXES)]
    assert len(result.items) == len(BOXES)
    score = score_scene(gts, result, cap.camera)
    assert score.n_recognised == len(BOXES) and score.false_positives == 0
    for gt in gts:
        it = min(result.items, key=lambda i: np.linalg.norm(i.center - gt.pose[:3, 3]))
        pose = np.asarray(it.pose)
        assert np.linalg.norm(it.center - gt.pose[:3, 3]) < 0.012
        assert np.degrees(np.arccos(np.clip(pose[:3, 2] @ gt.pose[:3, 2], -1, 1))) < 1.5
        assert _yaw_error_deg(pose[:3, 0], gt.pose[:3, 0]) < 2.0
        np.testing.assert_allclose(it.size, gt.size[:2], atol=0.015)
        assert it.size[0] >= it.size[1]
        assert float(pose[:3, 2] @ -it.center) > 0  # +z towards the camera
        assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0, abs=1e-6)
        assert it.kind == "box"
    heights = [float(-it.center[2]) for it in result.items]
    assert heights == sorted(heights, reverse=True)  # highest top face first


def test_peer_splits_spaced_caps_and_ignores_the_floor():
    """With 3 cm between lids (wider than the DBSCAN radius) a pack falls apart into its
    products: the baseline's known limit that the surface graph addresses."""
    caps = sb.pack(0.0, 0.0, 2, 3, 0.11, 0.04, 0.25)
    cap = sb.render(sb.Scene(discs=caps), sb.camera(640, 512, fx=1000.0), seed=1)
    result = Open3DBaseline(PeerParams(), seed=0).run(cap)
    assert len(result.items) == 6
    centres = np.array([it.center[:2] for it in result.items])
    expected = np.array([(d.x, d.y) for d in caps])
    dist = np.linalg.norm(expected[:, None, :] - centres[None, :, :], axis=2)
    assert dist.min(axis=1).max() < 0.01 and sorted(dist.argmin(axis=1)) == list(range(6))
    empty = Open3DBaseline(PeerParams(), seed=0).run(sb.render(sb.Scene(), sb.camera(160, 128, fx=250.0)))
    assert empty.items == ()


def test_peer_is_reproducible():
    cap = sb.render(sb.Scene(boxes=BOXES), sb.camera(320, 256, fx=500.0), seed=5)
    a = Open3DBaseline(PeerParams(), seed=4).run(cap)
    b = Open3DBaseline(PeerParams(), seed=4).run(cap)
    assert len(a.items) == len(b.items)
    for x, y in zip(a.items, b.items, strict=True):
        np.testing.assert_array_equal(x.pose, y.pose)


def test_min_area_rectangle_in_a_tilted_plane():
    rng = np.random.default_rng(0)
    normal = np.array([0.1, -0.2, -1.0])
    normal /= np.linalg.norm(normal)
    helper = np.cross(normal, [1.0, 0.0, 0.0])
    ax = helper / np.linalg.norm(helper)
    ay = np.cross(normal, ax)
    yaw = np.radians(30.0)
    x_dir, y_dir = np.cos(yaw) * ax + np.sin(yaw) * ay, -np.sin(yaw) * ax + np.cos(yaw) * ay
    centre = np.array([0.2, -0.1, 2.5])
    st = rng.uniform(-0.5, 0.5, size=(4000, 2)) * [0.4, 0.25]
    pts = centre + st[:, :1] * x_dir + st[:, 1:] * y_dir + rng.normal(0, 0.001, (4000, 1)) * normal
    rect = min_area_rectangle(pts, normal, pts.mean(axis=0))
    assert rect.size_x == pytest.approx(0.4, abs=0.01) and rect.size_y == pytest.approx(0.25, abs=0.01)
    assert np.linalg.norm(rect.center - centre) < 0.005
    assert _yaw_error_deg(rect.axis_x, x_dir) < 1.0
    pose = rect.pose()
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-9)
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)


def test_peer_params_are_validated():
    with pytest.raises(ValueError, match="voxel_m"):
        PeerParams(voxel_m=0.0)
    with pytest.raises(ValueError, match="extra"):
        PeerParams(voxel=0.01)


# -- scenes and statistics ---------------------------------------------------------------------
def test_grid_shapes_and_layouts():
    assert [grid_shape(n) for n in (4, 16, 48)] == [(2, 2), (4, 4), (8, 6)]
    for n in (1, 5, 7, 13):
        nx, ny = grid_shape(n)
        assert n <= nx * ny < n + max(nx, ny)
    layout = bench_layout(48, (2064, 1544), seed=1)
    assert len(layout["items"]) == 48
    assert layout["camera"]["resolution_px"] == [2064, 1544]
    cats = [it["category"] for it in layout["items"]]
    assert cats.count("box") == 24 and cats.count("bottles") + cats.count("cylinders") == 24
    assert bench_layout(48, (2064, 1544), seed=1) == layout


def test_bench_layout_renders_with_same_field_of_view():
    reg = build_registry(get_plugin_manager(load_entry_points=False))
    small = render_layout_data(reg, bench_layout(4, (128, 100)), "s")
    large = render_layout_data(reg, bench_layout(4, (256, 200)), "l")
    assert len(small.ground_truth) == len(large.ground_truth) == 4
    assert not any(g.occluded for g in small.ground_truth)
    assert large.capture.camera.fx == pytest.approx(2 * small.capture.camera.fx)
    for a, b in zip(small.ground_truth, large.ground_truth, strict=True):
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)


def test_stats_and_resolution_parsing():
    s = Stats.of(list(range(1, 101)))
    assert (s.n, s.median, s.min, s.max) == (100, 50.5, 1.0, 100.0)
    assert s.p95 == pytest.approx(95.05)
    assert Stats.of([]).n == 0
    assert parse_resolution("2064x1544") == (2064, 1544)
    for bad in ("2064", "ax3", "8x8"):
        with pytest.raises(DepalError, match="--resolution"):
            parse_resolution(bad)


def test_dataset_option_reads_scenes(tmp_path: Path):
    from framework.bench.scenes import dataset_scenes
    from framework.io import write_capture, write_gt

    scene = sb.Scene(boxes=BOXES[:2])
    cap = sb.render(scene, sb.camera(160, 128, fx=250.0))
    write_capture(tmp_path / "s0", cap)
    write_gt(tmp_path / "s0" / "gt.json", [sb.box_gt("b0", BOXES[0], 2.8), sb.box_gt("b1", BOXES[1], 2.8)])
    (scene0,) = dataset_scenes(tmp_path, 3)
    assert scene0.name == "s0" and len(scene0.ground_truth) == 2
    assert scene0.capture.shape == (128, 160)
