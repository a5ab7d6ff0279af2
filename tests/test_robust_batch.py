"""Faults in batches: a failing or lying stage is reported with stage, plugin and scene; the
other scenes still run; failures are listed with exit 1; outputs are complete or absent (atomic),
never overwritten without --overwrite; Ctrl-C (in a stage, in a write, or SIGINT from outside)
leaves only complete result files and no temp files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import TESTS, TOY_CONFIG

from framework.cli import main
from framework.evaluation import evaluate
from framework.io import load_result, write_capture, write_gt

FAULTY_CONFIG = {**TOY_CONFIG, "segmenter": {"plugin": "faulty_depth"}}


@pytest.fixture
def faulty_env(monkeypatch, tmp_path):
    """DEPAL_PLUGINS with the toy and faulty plugins; returns the faulty config file."""
    monkeypatch.setenv("DEPAL_PLUGINS", "toy_plugins,faulty_plugins")
    monkeypatch.syspath_prepend(str(TESTS))
    cfg = tmp_path / "faulty.yaml"
    cfg.write_text(yaml.safe_dump(FAULTY_CONFIG))
    return cfg


@pytest.fixture
def make_scenes(tmp_path, two_box_scene):
    capture, gt = two_box_scene

    def _make(names: list[str], root: Path | None = None, with_gt: bool = False) -> list[Path]:
        root = root or tmp_path / "scenes"
        dirs = []
        for name in names:
            write_capture(root / name, capture)
            if with_gt:
                write_gt(root / name / "gt.json", gt)
            dirs.append(root / name)
        return dirs

    return _make


def assert_only_complete_results(out_dir: Path) -> list[str]:
    """Every file in ``out_dir`` is a parseable result.json; no temp files. Returns the names."""
    names = sorted(p.name for p in out_dir.iterdir()) if out_dir.exists() else []
    for name in names:
        assert not name.startswith(".") and not name.endswith(".tmp"), names
        load_result(out_dir / name)
    return names


def test_batch_reports_each_failing_stage_and_runs_the_rest(faulty_env, make_scenes, tmp_path, capsys):
    dirs = make_scenes(["ok1", "raise1", "depal1", "malformed1", "ok2"])
    out = tmp_path / "res"
    code = main(["run", *map(str, dirs), "--config", str(faulty_env), "--out-dir", str(out), "--quiet"])
    assert code == 1
    assert assert_only_complete_results(out) == ["ok1.json", "ok2.json"]
    assert len(load_result(out / "ok2.json").items) == 2
    err = capsys.readouterr().err
    summary = err[err.index("3 of 5 scene(s) failed"):].splitlines()
    assert len(summary) == 4  # the heading and one line per failed scene, each naming it
    by_scene = {name: next(line for line in summary if f"{name}:" in line) for name in
                ("raise1", "depal1", "malformed1")}
    for line in by_scene.values():
        assert "stage segment" in line and "'faulty_depth'" in line
    assert "ValueError: sensor glitch second line of the message" in by_scene["raise1"]
    assert "CaptureError" in by_scene["depal1"] and "calibration does not match" in by_scene["depal1"]
    assert "expected Regions" in by_scene["malformed1"]


def test_single_failing_scene_is_one_line_exit_2(faulty_env, make_scenes, capsys):
    (d,) = make_scenes(["raise1"])
    assert main(["run", str(d), "--config", str(faulty_env), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scene raise1: stage segment (plugin 'faulty_depth')" in err
    assert not (d / "result.json").exists()


def test_eval_continues_after_a_plugins_own_error(faulty_env, make_scenes, tmp_path):
    make_scenes(["a_ok", "depal_b", "raise_c", "z_ok"], root=tmp_path / "ds", with_gt=True)
    report = evaluate(tmp_path / "ds", [faulty_env], show_progress=False)
    failed = dict(report.runs[0].summary.failed)
    assert sorted(failed) == ["depal_b", "raise_c"]
    assert "faulty_depth" in failed["depal_b"] and "calibration does not match" in failed["depal_b"]
    # the two good scenes find both boxes; the failed scenes count as scored, not recognised
    assert report.runs[0].summary.categories["box"].cell() == "50.0% (4 / 8)"


def test_existing_output_in_a_batch_stops_before_any_run(faulty_env, make_scenes, tmp_path, capsys):
    dirs = make_scenes(["ok1", "ok2", "ok3"])
    out = tmp_path / "res"
    out.mkdir()
    (out / "ok2.json").write_text("precious")
    assert main(["run", *map(str, dirs), "--config", str(faulty_env), "--out-dir", str(out), "--quiet"]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["ok2.json"] and (out / "ok2.json").read_text() == "precious"
    assert "ok2.json: exists; pass --overwrite" in capsys.readouterr().err
    assert main(["run", *map(str, dirs), "--config", str(faulty_env), "--out-dir", str(out), "--quiet",
                 "--overwrite"]) == 0
    assert assert_only_complete_results(out) == ["ok1.json", "ok2.json", "ok3.json"]


def test_two_scenes_writing_one_output_are_refused(faulty_env, make_scenes, tmp_path, capsys):
    (a,) = make_scenes(["same"], root=tmp_path / "a")
    (b,) = make_scenes(["same"], root=tmp_path / "b")
    out = tmp_path / "res"
    assert main(["run", str(a), str(b), "--config", str(faulty_env), "--out-dir", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "would both write" in err and str(out / "same.json") in err
    assert not out.exists()


def test_keyboard_interrupt_in_a_stage_keeps_only_complete_results(faulty_env, make_scenes, tmp_path, capsys):
    dirs = make_scenes(["a1", "a2", "interrupt3", "a4"])
    out = tmp_path / "res"
    assert main(["run", *map(str, dirs), "--config", str(faulty_env), "--out-dir", str(out), "--quiet"]) == 130
    assert assert_only_complete_results(out) == ["a1.json", "a2.json"]
    assert "interrupted" in capsys.readouterr().err


def test_keyboard_interrupt_while_writing_leaves_nothing(faulty_env, make_scenes, tmp_path, monkeypatch):
    import framework.io as fio

    dirs = make_scenes(["a1", "a2"])
    real = fio.atomic_write
    calls = []

    def interrupted_second_write(path, writer, overwrite=False):
        calls.append(path)
        if len(calls) < 2:
            return real(path, writer, overwrite)

        def half(p):
            p.write_text('{"format": "depal.result/1", "ite')  # a partial file in the temp name
            raise KeyboardInterrupt

        return real(path, half, overwrite)

    monkeypatch.setattr(fio, "atomic_write", interrupted_second_write)
    out = tmp_path / "res"
    assert main(["run", *map(str, dirs), "--config", str(faulty_env), "--out-dir", str(out), "--quiet"]) == 130
    assert assert_only_complete_results(out) == ["a1.json"]


def test_interrupted_capture_write_leaves_no_temp_files(tmp_path, two_box_scene, monkeypatch):
    import framework.io as fio

    capture, _ = two_box_scene

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(fio.np, "save", ctrl_c)  # points.npy: the second file of a capture
    with pytest.raises(KeyboardInterrupt):
        write_capture(tmp_path / "cap", capture)
    assert sorted(p.name for p in (tmp_path / "cap").iterdir()) == ["intensity.png"]
    monkeypatch.setattr(fio.cv2, "imwrite", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        write_capture(tmp_path / "cap2", capture)
    assert list((tmp_path / "cap2").iterdir()) == []


def test_sigint_to_a_running_batch_leaves_only_complete_files(make_scenes, tmp_path):
    """Ctrl-C from outside: a real ``depal run`` subprocess over 30 scenes gets SIGINT mid-batch."""
    dirs = make_scenes([f"s{i:02d}" for i in range(30)])
    cfg = tmp_path / "slow.yaml"
    cfg.write_text(yaml.safe_dump({**FAULTY_CONFIG, "segmenter": {"plugin": "faulty_depth",
                                                                  "params": {"delay_s": 0.05}}}))
    out = tmp_path / "res"
    env = {**os.environ, "DEPAL_PLUGINS": "toy_plugins,faulty_plugins",
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "framework.cli", "run", *map(str, dirs), "--config", str(cfg),
                             "--out-dir", str(out), "--quiet"], env=env, stderr=subprocess.PIPE, text=True,
                            # a runner started in the background (`cmd &`) ignores SIGINT and its
                            # children inherit that: give the child the default disposition
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not out.exists() or len(list(out.glob("*.json"))) < 3):
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; only complete files were written" in err and "Traceback" not in err
    done = assert_only_complete_results(out)
    assert 3 <= len(done) < 30
    assert done == [f"s{i:02d}.json" for i in range(len(done))]  # in order, none skipped
