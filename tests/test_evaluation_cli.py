"""``depal eval`` end to end on small datasets written in the test: the ground-truth self-check,
report files, a real (toy) pipeline, failed scenes, workers, exit codes."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
import scene_builder as sb
import yaml
from conftest import TESTS, TOY_CONFIG
from numpy.testing import assert_array_equal

from framework.cli import main
from framework.evaluation import REPORT_FILES, evaluate
from framework.evaluation.summary import ALL
from framework.hookspecs import hookimpl
from framework.io import write_capture, write_gt
from framework.types import Capture, Regions

CAM = sb.camera(240, 192, fx=250.0)


def _scene(k: int) -> tuple[Capture, list]:
    """Two boxes and a 2 x 3 pack of bottle caps; the second box is flagged occluded."""
    h = 2.8
    boxes = [sb.BoxTop(-0.5 + 0.03 * k, -0.2, 0.40, 0.30, 0.30, yaw_deg=10.0 * k),
             sb.BoxTop(0.45, 0.25, 0.30, 0.20, 0.45)]
    discs = sb.pack(-0.1, 0.35, 2, 3, 0.07, 0.03, 0.25)
    cap = sb.render(sb.Scene(boxes=boxes, discs=discs, camera_height_m=h), CAM, seed=k)
    gt = [sb.box_gt(f"box-{k}", boxes[0], h, category="box"),
          sb.box_gt(f"case-{k}", boxes[1], h, category="case"),
          sb.pack_gt(f"pack-{k}", -0.1, 0.35, 2, 3, 0.07, 0.25, h, category="bottles_tight")]
    gt[1] = type(gt[1])(**{**gt[1].__dict__, "occluded": True})
    return cap, gt


@pytest.fixture
def dataset(tmp_path):
    root = tmp_path / "ds"
    for k in range(3):
        cap, gt = _scene(k)
        write_capture(root / f"s{k}", cap)
        write_gt(root / f"s{k}" / "gt.json", gt)
    (root / "notes").mkdir()  # not a scene: ignored
    return root


@pytest.fixture
def toy_env(monkeypatch, tmp_path):
    monkeypatch.setenv("DEPAL_PLUGINS", "toy_plugins")
    monkeypatch.syspath_prepend(str(TESTS))
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(yaml.safe_dump(TOY_CONFIG))
    return cfg


def test_gt_as_results_is_100_percent_with_report_files(dataset, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["eval", str(dataset), "--gt-as-results", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "100.0% (6 / 6)" in stdout and "ground_truth" in stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)

    data = json.loads((out / "report.json").read_text())
    assert data["scenes"] == ["s0", "s1", "s2"]
    assert data["categories"] == ["case", "box", "bottles_tight", ALL]
    run = data["runs"][0]
    assert run["name"] == "ground_truth"
    cats = run["categories"]
    assert (cats["box"]["scored"], cats["box"]["recognised"], cats["box"]["rate"]) == (3, 3, 1.0)
    assert (cats["case"]["scored"], cats["case"]["rate"]) == (0, None)  # every case is occluded
    assert (cats[ALL]["scored"], cats[ALL]["recognised"]) == (6, 6)
    assert (run["false_positives"], run["merges"], run["splits"], run["failed_scenes"]) == (0, 0, 0, [])
    assert cats[ALL]["errors"]["translation_mm"]["mean"] < 0.01  # result.json rounds to 1 um

    rows = list(csv.DictReader((out / "report.csv").open()))
    assert [r["category"] for r in rows] == ["case", "box", "bottles_tight", ALL]
    assert rows[-1]["rate_pct"] == "100.0" and rows[0]["rate_pct"] == ""
    md = (out / "report.md").read_text()
    assert "| category | ground_truth |" in md and "| all | 100.0% (6 / 6) |" in md
    img = cv2.imread(str(out / "rates.png"))
    assert img is not None and img.ndim == 3 and img.shape[0] > 300


def test_gt_self_check_warns_about_an_unscorable_item(dataset, tmp_path, capsys):
    path = dataset / "s0" / "gt.json"
    data = json.loads(path.read_text())
    data["items"][0]["pose"][2][3] = -1.0  # top face behind the camera: projects nowhere
    path.write_text(json.dumps(data))
    assert main(["eval", str(dataset), "--gt-as-results", "--out", str(tmp_path / "rep")]) == 0
    captured = capsys.readouterr()
    assert "83.3% (5 / 6)" in captured.out
    assert "self-check recognised 5 of 6" in captured.err and "s0/box-0" in captured.err


def test_existing_report_is_kept_without_overwrite(dataset, tmp_path, capsys):
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.md").write_text("precious")
    assert main(["eval", str(dataset), "--gt-as-results", "--out", str(out)]) == 2
    assert (out / "report.md").read_text() == "precious"
    assert not (out / "report.json").exists()
    assert "--overwrite" in capsys.readouterr().err
    assert main(["eval", str(dataset), "--gt-as-results", "--out", str(out), "--overwrite", "--limit", "2"]) == 0
    assert json.loads((out / "report.json").read_text())["scenes"] == ["s0", "s1"]


def test_toy_pipeline_and_a_broken_scene_exit_1(dataset, toy_env, tmp_path, capsys):
    broken = dataset / "s1"
    np.save(broken / "points.npy", np.zeros((CAM.height, CAM.width, 3)))  # float64: not FORMATS.md
    out = tmp_path / "rep"
    code = main(["eval", str(dataset), "--config", str(toy_env), "--gt-as-results", "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "failed" in err and "s1" in err and "points.npy" in err
    data = json.loads((out / "report.json").read_text())
    gt_run, toy = data["runs"]
    assert toy["name"] == "toy" and gt_run["name"] == "ground_truth"
    assert [f["scene"] for f in toy["failed_scenes"]] == ["s1"]
    # the toy pipeline finds both boxes of the two good scenes; it drops the small caps
    assert (toy["categories"]["box"]["recognised"], toy["categories"]["box"]["scored"]) == (2, 3)
    assert (toy["categories"]["bottles_tight"]["recognised"], toy["categories"][ALL]["scored"]) == (0, 6)
    assert toy["per_scene"][1]["error"] and toy["per_scene"][1]["recognised"] == 0
    assert toy["false_positives"] == 0  # the occluded case's detection is not a false positive
    assert toy["categories"]["box"]["errors"]["translation_mm"]["mean"] < 15.0
    assert toy["latency_ms"]["median"] > 0
    assert "s1" in (out / "report.md").read_text()


def test_workers_give_identical_scores(dataset, toy_env):
    one = evaluate(dataset, [toy_env], workers=1, show_progress=False)
    two = evaluate(dataset, [toy_env], workers=2, show_progress=False)
    for a, b in zip(one.runs[0].scores, two.runs[0].scores, strict=True):
        assert a.scene == b.scene
        assert_array_equal(a.recognised, b.recognised)
        assert_array_equal(a.iou, b.iou)
        assert_array_equal(a.translation_mm, b.translation_mm)
        assert (a.false_positives, a.merges, a.splits) == (b.false_positives, b.merges, b.splits)


class BoomSegmenter:
    """toy_depth that raises on scene s2 (to exercise StageError handling)."""

    kind = "segmenter"
    name = "eval_test_boom"

    def __init__(self, params=None, seed: int = 0) -> None:
        from toy_plugins import ToyDepthSegmenter

        self.inner = ToyDepthSegmenter(seed=seed)
        self.params = self.Params()

    from framework.stages import StageParams as Params

    def segment(self, capture: Capture) -> Regions:
        if capture.name == "s2":
            raise RuntimeError("sensor glitch")
        return self.inner.segment(capture)


class BoomPlugin:
    @hookimpl
    def depal_register_stages(self, registry):
        registry.add(BoomSegmenter)


def test_stage_error_scene_is_counted_and_others_run(dataset, toy_env, tmp_path):
    cfg = tmp_path / "boom.yaml"
    cfg.write_text(yaml.safe_dump({**TOY_CONFIG, "segmenter": {"plugin": "eval_test_boom"}}))
    report = evaluate(dataset, [cfg], extra_plugins=(BoomPlugin(),), show_progress=False)
    summary = report.runs[0].summary
    assert [s for s, _ in summary.failed] == ["s2"]
    assert "sensor glitch" in summary.failed[0][1] and "segment" in summary.failed[0][1]
    assert summary.categories["box"].cell() == "66.7% (2 / 3)"


def test_exit_codes_for_bad_input(dataset, toy_env, tmp_path, capsys):
    out = str(tmp_path / "rep")
    assert main(["eval", str(tmp_path / "missing"), "--gt-as-results", "--out", out]) == 2
    assert "dataset directory not found" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**TOY_CONFIG, "segmentr": {"plugin": "toy_depth"}}))
    assert main(["eval", str(dataset), "--config", str(bad), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "segmentr" in err and "\n" not in err.strip()
    assert main(["eval", str(dataset), "--out", out]) == 2  # nothing to evaluate
    assert main(["eval", str(tmp_path), "--gt-as-results", "--out", out]) == 2  # no scenes in it
    assert "no scenes" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["eval", str(dataset), "--gt-as-results", "--workers", "0"])
    assert info.value.code == 2
    assert not (tmp_path / "rep").exists()


def test_bad_gt_is_exit_2_naming_the_file(dataset, tmp_path, capsys):
    (dataset / "s0" / "gt.json").write_text(json.dumps({"format": "depal.gt/1", "items": [{"id": "a"}]}))
    assert main(["eval", str(dataset), "--gt-as-results", "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert "s0/gt.json" in err and "items[0].category" in err


def test_duplicate_config_names_are_refused(dataset, toy_env, tmp_path):
    other = tmp_path / "sub" / "toy.yaml"
    other.parent.mkdir()
    other.write_text(toy_env.read_text())
    assert main(["eval", str(dataset), "--config", str(toy_env), "--config", str(other),
                 "--out", str(tmp_path / "rep")]) == 2
