"""Rerun recordings: every stage's entities, stored config and inputs, replay (same and changed
config), a failing stage's error entry, no overwrite, and the CLI. The stage plugins below are
defined here so the test does not depend on the method plugins; they emit the debug keys the
recorder renders (``v``/``l``/``c``/``edge``, ``circle``, the surface graph)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
import pytest
import scene_builder as sb
import yaml
from pydantic import Field
from rerun.chunk import RrdReader

from framework.cli import main as cli_main
from framework.config import load_config_text
from framework.engine import Engine
from framework.errors import OutputExistsError, StageError
from framework.hookspecs import hookimpl
from framework.io import result_to_json, write_capture
from framework.plugin_manager import get_plugin_manager
from framework.recording import RerunRecorder, quat_xyzw
from framework.replay import diff_items, read_recording, replay
from framework.stages import CLASSIFIER, GROUPER, POSE, SEGMENTER, Stage, StageParams
from framework.types import Capture, Classification, Group, Grouping, Item, PoseFailure, Regions


# -- in-test stage plugins (metres, camera frame) ------------------------------------------------
class EdgeSegmenter(Stage):
    """Regions = 4-connected pixels nearer than ``max_depth_m`` between depth/intensity edges."""

    kind = SEGMENTER
    name = "rec_edges"

    class Params(StageParams):
        max_depth_m: float = Field(default=2.7, gt=0)
        """Pixels farther than this are background."""
        depth_step_m: float = Field(default=0.02, gt=0)
        """Sobel depth response that counts as a full edge."""

    def segment(self, capture: Capture) -> Regions:
        z = np.where(capture.valid, capture.points[..., 2], 10.0).astype(np.float32)
        l_ = np.hypot(cv2.Sobel(z, cv2.CV_32F, 1, 0), cv2.Sobel(z, cv2.CV_32F, 0, 1))
        i = capture.intensity
        c_ = np.hypot(cv2.Sobel(i, cv2.CV_32F, 1, 0), cv2.Sobel(i, cv2.CV_32F, 0, 1))
        l_n = np.clip(l_ / self.params.depth_step_m, 0, 1)
        c_n = np.clip(c_ / 0.5, 0, 1)
        v = np.maximum(l_n, c_n)
        mask = capture.valid & (z < self.params.max_depth_m) & (v < 0.5)
        _, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
        return Regions.from_labels(lab, capture, debug={"v": v, "l": l_n, "c": c_n, "edge": v >= 0.5})


class AreaClassifier(Stage):
    """box / product_top / noise by metric area; a circle per region from its bounding box."""

    kind = CLASSIFIER
    name = "rec_area"

    class Params(StageParams):
        box_area_m2: float = Field(default=0.05, gt=0)
        """At least this area: a box top."""
        cap_area_m2: float = Field(default=0.001, gt=0)
        """At least this area (and below box_area_m2): a product top."""

    def emitted_labels(self) -> frozenset[str]:
        return frozenset({"box", "product_top", "noise"})

    def classify(self, capture: Capture, regions: Regions) -> Classification:
        a = regions.area_m2
        labels = tuple(np.where(a >= self.params.box_area_m2, "box",
                                np.where(a >= self.params.cap_area_m2, "product_top", "noise")).tolist())
        b = regions.bbox.astype(np.float64)
        circle = np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2,
                           (b[:, 2] - b[:, 0] + b[:, 3] - b[:, 1] + 2) / 4], axis=1)
        circle[np.array(labels) != "product_top"] = np.nan
        fill = regions.pixel_count / ((b[:, 2] - b[:, 0] + 1) * (b[:, 3] - b[:, 1] + 1))
        return Classification(regions=regions, labels=labels, details={"circle": circle, "fill": fill})


class BoomClassifier(AreaClassifier):
    """Always raises (tests the error entry)."""

    name = "rec_boom"

    def classify(self, capture: Capture, regions: Regions) -> Classification:
        raise ValueError("synthetic failure in classify")


class SingleGrouper(Stage):
    """One region = one item."""

    kind = GROUPER
    name = "rec_single"

    def group(self, capture: Capture, regions: Regions, region_ids: tuple[int, ...]) -> Grouping:
        return Grouping(groups=tuple(Group((r,)) for r in region_ids))


class GraphGrouper(Stage):
    """Surface graph: centroid pairs nearer than ``max_edge_m``; edges within ``tolerance_m`` of
    the median length kept, the rest cut; groups = connected components of the kept edges."""

    kind = GROUPER
    name = "rec_graph"

    class Params(StageParams):
        max_edge_m: float = Field(default=0.15, gt=0)
        """Longest candidate edge."""
        tolerance_m: float = Field(default=0.01, gt=0)
        """Kept edges differ from the median length by at most this."""

    def group(self, capture: Capture, regions: Regions, region_ids: tuple[int, ...]) -> Grouping:
        ids = np.asarray(region_ids, dtype=np.int64)
        xyz = regions.centroid[[regions.index_of[int(r)] for r in ids]]
        d = np.linalg.norm(xyz[:, None] - xyz[None], axis=2)
        ia, ib = np.nonzero(np.triu(d < self.params.max_edge_m, 1))
        lengths = d[ia, ib]
        median = float(np.median(lengths)) if lengths.size else 0.0
        keep = np.abs(lengths - median) <= self.params.tolerance_m
        g = nx.Graph()
        g.add_nodes_from(ids.tolist())
        g.add_edges_from(zip(ids[ia[keep]].tolist(), ids[ib[keep]].tolist(), strict=True))
        groups = tuple(Group(tuple(sorted(c))) for c in sorted(nx.connected_components(g), key=min))
        edges = np.stack([ids[ia], ids[ib]], axis=1)
        return Grouping(groups=groups, debug={"nodes": xyz, "node_ids": ids, "edges_kept": edges[keep],
                                              "edges_cut": edges[~keep], "median_m": median,
                                              "tolerance_m": self.params.tolerance_m})


class RectPose(Stage):
    """Horizontal top face: centre and extents along the principal axes of the group's points."""

    kind = POSE
    name = "rec_rect"

    class Params(StageParams):
        min_points_px: int = Field(default=20, ge=1)
        """Fewer valid pixels than this: a PoseFailure."""

    def estimate(self, capture: Capture, regions: Regions, group: Group) -> Item | PoseFailure:
        pts = capture.points.reshape(-1, 3)[regions.pixels_of(group.region_ids)]
        pts = pts[np.isfinite(pts).all(axis=1)].astype(np.float64)
        if len(pts) < self.params.min_points_px:
            return PoseFailure(f"only {len(pts)} points (< {self.params.min_points_px})", group.region_ids)
        xy = pts[:, :2] - pts[:, :2].mean(axis=0)
        _, vec = np.linalg.eigh(xy.T @ xy)
        ax = np.array([*vec[:, 1], 0.0])
        ax *= np.sign(ax[0]) or 1.0
        az = np.array([0.0, 0.0, -1.0])
        ay = np.cross(az, ax)
        loc = xy @ np.stack([ax[:2], ay[:2]], axis=1)
        lo, hi = loc.min(axis=0), loc.max(axis=0)
        mid = pts[:, :2].mean(axis=0) + ((lo + hi) / 2) @ np.stack([ax[:2], ay[:2]])
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = ax, ay, az
        pose[:3, 3] = (*mid, float(np.median(pts[:, 2])))
        rms = float(np.sqrt(np.mean((pts[:, 2] - pose[2, 3]) ** 2)))
        return Item(kind="box", pose=pose, size=tuple(float(s) for s in hi - lo), score=1.0 / (1.0 + 100 * rms),
                    region_ids=group.region_ids)


@hookimpl
def depal_register_stages(registry) -> None:
    for cls in (EdgeSegmenter, AreaClassifier, BoomClassifier, SingleGrouper, GraphGrouper, RectPose):
        registry.add(cls)


# -- fixtures -------------------------------------------------------------------------------------
CONFIG = {
    "seed": 1,
    "segmenter": {"plugin": "rec_edges", "params": {"max_depth_m": 2.7}},
    "classifier": {"plugin": "rec_area"},
    "routes": {
        "box": {"kind": "box", "grouper": {"plugin": "rec_single"}, "pose": {"plugin": "rec_rect"}},
        "product_top": {"kind": "shrink_wrap", "grouper": {"plugin": "rec_graph"}, "pose": {"plugin": "rec_rect"}},
        "noise": "drop",
    },
    "recording": {"point_stride_px": 2},
}
STAGE_ENTITIES = [
    "/inputs/camera", "/inputs/camera/intensity", "/inputs/camera/depth", "/inputs/points", "/inputs/config",
    "/inputs/version", "/inputs/meta", "/inputs/raw/intensity",
    "/segment/regions", "/segment/debug/v", "/segment/debug/l", "/segment/debug/c", "/segment/debug/edge",
    "/classify", "/classify/classes", "/classify/regions", "/classify/circles", "/classify/regions_table",
    "/group/box/members", "/group/product_top/members", "/group/product_top/graph",
    "/group/product_top/graph2d", "/group/product_top/nodes", "/group/product_top/stats", "/group/product_top/log",
    "/pose/box/boxes", "/pose/box/axes", "/pose/box/outline", "/pose/product_top/boxes",
    "/result", "/timing/segment", "/timing/classify", "/timing/group/product_top", "/timing/pose/box",
    "/timing/total",
]


@pytest.fixture(scope="module")
def pm():
    return get_plugin_manager(load_entry_points=False, extra_plugins=(__import__(__name__),))


def make_capture(name: str = "scene-a", exact_depth: bool = False) -> Capture:
    scene = sb.Scene(boxes=[sb.BoxTop(-0.3, 0.0, 0.40, 0.30, 0.30, yaw_deg=12.0)],
                     discs=sb.pack(0.3, 0.05, 2, 3, 0.09, 0.035, 0.25))
    cap = sb.render(scene, sb.camera(192, 160, fx=400.0), seed=4)
    points = cap.camera.unproject_depth(cap.points[..., 2]) if exact_depth else cap.points
    return Capture(intensity=cap.intensity, points=points, camera=cap.camera, name=name)


def loaded(**changes):
    cfg = json.loads(json.dumps(CONFIG))
    for path, value in changes.items():
        node = cfg
        *parents, last = path.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = value
    return load_config_text(yaml.safe_dump(cfg, sort_keys=False), "test.yaml")


def entity_paths(path: Path) -> set[str]:
    cols = RrdReader(path).store().schema().component_columns()
    return {c.entity_path for c in cols}


def record(path: Path, pm, captures, cfg=None):
    cfg = cfg or loaded()
    engine = Engine(cfg, pm=pm)
    results = []
    with RerunRecorder(path, cfg.config.recording) as rec:
        for i, cap in enumerate(captures):
            results.append(engine.run(cap, index=i, observers=[rec]))
    return cfg, results


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, pm):
    path = tmp_path_factory.mktemp("rec") / "two.rrd"
    cfg, results = record(path, pm, [make_capture("scene-a"), make_capture("scene-b", exact_depth=True)])
    return path, cfg, results


# -- tests ----------------------------------------------------------------------------------------
def test_scene_sanity(recorded):
    _, _, results = recorded
    for res in results:
        kinds = sorted(it.kind for it in res.items)
        assert kinds == ["box", "shrink_wrap"]
        pack = next(it for it in res.items if it.kind == "shrink_wrap")
        # 3 x 2 caps of 70 mm at 90 mm spacing: extents ~ 2 * 90 + 70 by 90 + 70 mm
        assert pack.size[0] == pytest.approx(0.25, abs=0.02) and pack.size[1] == pytest.approx(0.16, abs=0.02)
        box = next(it for it in res.items if it.kind == "box")
        assert box.size[0] == pytest.approx(0.40, abs=0.02) and box.size[1] == pytest.approx(0.30, abs=0.02)


def test_every_stage_entity_exists(recorded):
    path, _, _ = recorded
    paths = entity_paths(path)
    missing = [p for p in STAGE_ENTITIES if p not in paths]
    assert not missing, f"missing entities: {missing}"
    assert "/inputs/raw/points" in paths and "/inputs/raw/depth" in paths  # one capture of each kind
    assert not any(p.startswith("/errors") for p in paths)


def test_point_cloud_is_decimated_by_stride(recorded):
    path, cfg, _ = recorded
    stride = cfg.config.recording.point_stride_px
    counts = [len(v) for ch in RrdReader(path).stream() if ch.entity_path == "/inputs/points"
              for v in ch.to_record_batch().column("Points3D:positions").to_pylist()]
    cap = make_capture()
    assert stride == 2 and counts[0] == int(cap.valid[::stride, ::stride].sum()) == 96 * 80


def test_graph_is_one_entity_with_kept_and_cut_edges(recorded):
    path, _, _ = recorded
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/group/product_top/stats":
            rb = chunk.to_record_batch()
            kept = rb.column("edges_kept").to_pylist()
            cut = rb.column("edges_cut").to_pylist()
            median = rb.column("median_m").to_pylist()
    # 2x3 grid: 7 neighbour edges kept (90 mm), 4 diagonals cut (127 mm)
    assert [k[0] for k in kept] == [7, 7] and [c[0] for c in cut] == [4, 4]
    assert median[0][0] == pytest.approx(0.09, abs=0.004)
    assert not any(p.startswith("/group/product_top/graph/") for p in entity_paths(path))


def test_stored_config_and_inputs_are_exact(recorded):
    path, cfg, results = recorded
    rec = read_recording(path)
    assert rec.config_text == cfg.text
    assert [s.capture.name for s in rec.scenes] == ["scene-a", "scene-b"]
    for scene, exact in zip(rec.scenes, (False, True), strict=True):
        orig = make_capture(scene.capture.name, exact_depth=exact)
        assert scene.capture.camera == orig.camera
        assert np.array_equal(scene.capture.intensity, orig.intensity)
        assert np.array_equal(scene.capture.points, orig.points, equal_nan=True)
    for scene, res in zip(rec.scenes, results, strict=True):
        assert [it.kind for it in scene.items] == [it.kind for it in res.items]


def test_replay_same_config_reproduces_items(recorded, pm):
    path, _, results = recorded
    outcomes = replay(read_recording(path), pm=pm)
    for out, res in zip(outcomes, results, strict=True):
        assert out.diff is not None and out.diff.unchanged
        assert result_to_json(out.result)["items"] == result_to_json(res)["items"]
        assert len(out.result.items) == len(out.scene.items) == len(res.items)
        for new, old, orig in zip(out.result.items, out.scene.items, res.items, strict=True):
            assert np.array_equal(new.pose, old.pose) and np.array_equal(new.pose, orig.pose)
            assert new.size == old.size and new.score == old.score


def test_replay_changed_param_changes_items(recorded, pm):
    path, _, _ = recorded
    # caps (z 2.55) now beyond max depth: the pack vanishes, the box (z 2.5) stays put
    outcomes = replay(read_recording(path), config=loaded(**{"segmenter.params.max_depth_m": 2.52}), pm=pm)
    for out in outcomes:
        d = out.diff
        assert len(d.removed) == 1 and d.old[d.removed[0]].kind == "shrink_wrap"
        assert not d.added and len(d.matched) == 1 and not d.matched[0].changed


def test_diff_reports_mm_and_deg():
    def item(x, yaw_deg, size=(0.4, 0.3)):
        return Item(kind="box", pose=sb.pose_of_top(x, 0.0, 2.5, yaw_deg), size=size, score=1.0)

    d = diff_items([item(0.0, 0.0), item(0.5, 0.0)], [item(0.003, 2.0), item(0.5, 180.0), item(-0.6, 0.0)])
    first, second = d.matched
    assert first.moved_mm == pytest.approx(3.0) and first.turned_deg == pytest.approx(2.0)
    assert second.turned_deg == pytest.approx(0.0, abs=1e-6) and not second.changed  # half turn = same box
    assert d.added == (2,) and d.removed == ()


def test_failed_stage_recording_opens_with_error(tmp_path, pm):
    path = tmp_path / "fail.rrd"
    cfg = loaded(**{"classifier.plugin": "rec_boom"})
    engine = Engine(cfg, pm=pm)
    with pytest.raises(StageError), RerunRecorder(path) as rec:
        engine.run(make_capture(), observers=[rec])
    assert path.is_file() and not list(tmp_path.glob(".*.tmp"))
    assert "/errors" in entity_paths(path) and "/segment/regions" in entity_paths(path)
    texts = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/errors":
            rb = chunk.to_record_batch()
            texts += [t[0] for t in rb.column("TextLog:text").to_pylist()]
            levels = [t[0] for t in rb.column("TextLog:level").to_pylist()]
    assert levels == ["ERROR"]
    assert "stage classify" in texts[0] and "rec_boom" in texts[0] and "synthetic failure" in texts[0]
    scene = read_recording(path).scenes[0]
    assert scene.items is None and "synthetic failure" in scene.errors[0]


def test_pose_failures_logged(tmp_path, pm):
    path = tmp_path / "failures.rrd"
    record(path, pm, [make_capture()], cfg=loaded(**{"routes.product_top.pose.params": {"min_points_px": 10**6}}))
    texts = [t[0] for ch in RrdReader(path).stream() if ch.entity_path == "/pose/product_top/failures"
             for t in ch.to_record_batch().column("TextLog:text").to_pylist()]
    assert len(texts) == 1 and "only" in texts[0]


def test_existing_file_is_not_overwritten(tmp_path):
    path = tmp_path / "keep.rrd"
    path.write_bytes(b"precious")
    with pytest.raises(OutputExistsError):
        RerunRecorder(path)
    assert path.read_bytes() == b"precious"


def test_disabled_recorder_writes_nothing(tmp_path, pm):
    path = tmp_path / "off.rrd"
    with RerunRecorder(path, enabled=False) as rec:
        Engine(loaded(), pm=pm).run(make_capture(), observers=[rec])
    assert not path.exists() and not list(tmp_path.iterdir())


def test_quaternion_matches_rotation():
    rng = np.random.default_rng(0)
    q_in = rng.normal(size=(50, 4))
    q_in /= np.linalg.norm(q_in, axis=1, keepdims=True)
    x, y, z, w = q_in.T
    rot = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], 1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], 1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1)], 1)
    q = quat_xyzw(rot)
    assert np.allclose(np.abs(np.sum(q * q_in, axis=1)), 1.0, atol=1e-9)


# -- CLI ------------------------------------------------------------------------------------------
@pytest.fixture
def cli_env(monkeypatch, tmp_path):
    monkeypatch.setenv("DEPAL_NO_PLUGIN_AUTOLOAD", "1")
    monkeypatch.setenv("DEPAL_PLUGINS", __name__)
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(CONFIG, sort_keys=False))
    for name in ("s1", "s2"):
        write_capture(tmp_path / name, make_capture(name))
    return tmp_path, cfg


def test_cli_run_record_replay_view(cli_env, capsys, monkeypatch):
    tmp, cfg = cli_env
    assert cli_main(["run", "s1", "s2", "--config", str(cfg), "--record", "--quiet"]) == 0
    files = list((tmp / "recordings").glob("s1-*.rrd"))
    assert len(files) == 1
    rec = read_recording(files[0])
    assert [s.capture.name for s in rec.scenes] == ["s1", "s2"]
    capsys.readouterr()
    assert cli_main(["replay", str(files[0]), "--out-dir", "replayed", "--record", "again.rrd"]) == 0
    out = capsys.readouterr().out
    assert "s1: 2 item(s), unchanged" in out and "s2: 2 item(s), unchanged" in out
    assert (tmp / "replayed" / "s1.json").is_file() and (tmp / "again.rrd").is_file()
    other = tmp / "other.yaml"
    changed = json.loads(json.dumps(CONFIG))
    changed["segmenter"]["params"]["max_depth_m"] = 2.52
    other.write_text(yaml.safe_dump(changed))
    assert cli_main(["replay", str(files[0]), "--config", str(other)]) == 0
    out = capsys.readouterr().out
    assert out.count("removed #") == 2
    # never overwrite: --record onto an existing file is refused before running
    assert cli_main(["run", "s1", "--config", str(cfg), "--record", "again.rrd", "--out", "r.json"]) == 2
    assert "exists" in capsys.readouterr().err and not (tmp / "r.json").exists()
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli_main(["view", "again.rrd"]) == 0
    assert "rerun again.rrd" in capsys.readouterr().out
    assert cli_main(["view", "missing.rrd"]) == 2


def test_cli_config_recording_section(cli_env):
    tmp, _ = cli_env
    cfg = json.loads(json.dumps(CONFIG))
    cfg["recording"] = {"enabled": True, "path": "site/run.rrd", "point_stride_px": 8}
    (tmp / "on.yaml").write_text(yaml.safe_dump(cfg))
    assert cli_main(["run", "s1", "--config", "on.yaml", "--quiet"]) == 0
    assert [s.capture.name for s in read_recording(tmp / "site" / "run.rrd").scenes] == ["s1"]
    # the configured file now exists: the next run refuses rather than overwrite it
    assert cli_main(["run", "s1", "--config", "on.yaml", "--quiet", "--overwrite"]) == 2
    # --record FILE beats the configured path
    assert cli_main(["run", "s1", "--config", "on.yaml", "--quiet", "--overwrite", "--record", "cli.rrd"]) == 0
    assert (tmp / "cli.rrd").is_file()
