"""The depal command: help, exit codes, outputs, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import TESTS, TOY_CONFIG

from framework.cli import main
from framework.io import write_capture


@pytest.fixture
def toy_env(monkeypatch):
    monkeypatch.setenv("DEPAL_PLUGINS", "toy_plugins")
    monkeypatch.syspath_prepend(str(TESTS))


@pytest.fixture
def scene_dirs(tmp_path, two_box_scene):
    capture, _ = two_box_scene
    dirs = []
    for name in ("s1", "s2"):
        write_capture(tmp_path / name, capture)
        dirs.append(tmp_path / name)
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(yaml.safe_dump(TOY_CONFIG))
    return dirs, cfg


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("run", "plugins", "config"):
        assert cmd in out


@pytest.mark.parametrize("cmd", [["run"], ["plugins"], ["config", "check"]])
def test_each_subcommand_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as info:
        main([*cmd, "--help"])
    assert info.value.code == 0
    assert "usage: depal" in capsys.readouterr().out


def test_run_writes_result_and_table(toy_env, scene_dirs, capsys):
    dirs, cfg = scene_dirs
    out = dirs[0].parent / "r.json"
    assert main(["run", str(dirs[0]), "--config", str(cfg), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["format"] == "depal.result/1" and len(data["items"]) == 2
    text = capsys.readouterr().out
    assert "2 item(s)" in text and "box" in text


def test_run_refuses_existing_output_then_overwrites(toy_env, scene_dirs, capsys):
    dirs, cfg = scene_dirs
    out = dirs[0].parent / "r.json"
    out.write_text("precious")
    assert main(["run", str(dirs[0]), "--config", str(cfg), "--out", str(out)]) == 2
    assert out.read_text() == "precious"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--overwrite" in err and "Traceback" not in err
    assert main(["run", str(dirs[0]), "--config", str(cfg), "--out", str(out), "--overwrite", "--quiet"]) == 0
    assert json.loads(out.read_text())["items"]


def test_run_batch_out_dir_and_failed_scene(toy_env, scene_dirs, tmp_path, capsys):
    dirs, cfg = scene_dirs
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "capture.json").write_text("{")
    code = main(["run", str(dirs[0]), str(broken), str(dirs[1]), "--config", str(cfg),
                 "--out-dir", str(tmp_path / "res"), "--quiet"])
    assert code == 1
    assert sorted(p.name for p in (tmp_path / "res").iterdir()) == ["s1.json", "s2.json"]
    err = capsys.readouterr().err
    assert "1 of 3 scene(s) failed" in err and "broken" in err


def test_bad_config_is_exit_2_one_line(toy_env, scene_dirs, tmp_path, capsys):
    dirs, _ = scene_dirs
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**TOY_CONFIG, "segmenter": {"plugin": "nope"}}))
    assert main(["run", str(dirs[0]), "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "bad.yaml" in err and "segmenter.plugin" in err


def test_config_check_show(toy_env, scene_dirs, capsys):
    _, cfg = scene_dirs
    assert main(["config", "check", str(cfg), "--show"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ok: ") and "big -> toy_single -> toy_centroid" in out and "min_height_m" in out


def test_plugins_lists_params(toy_env, capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    assert "toy_depth" in out and "min_height_m" in out and "Pixels this much nearer" in out


def test_console_script_debug_shows_traceback(toy_env, scene_dirs, tmp_path):
    _, cfg = scene_dirs
    exe = Path(sys.executable).parent / "depal"
    args = ["run", str(tmp_path / "missing"), "--config", str(cfg)]
    env = {**os.environ, "PYTHONPATH": str(TESTS)}
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True, env=env)
    assert proc.returncode == 2 and "not a directory" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([str(exe), "--debug", *args], capture_output=True, text=True, env=env)
    assert "Traceback" in proc.stderr


def test_run_prints_positions_in_the_pallet_frame(toy_env, scene_dirs, tmp_path, capsys):
    dirs, _ = scene_dirs
    cfg = dict(TOY_CONFIG)
    # pallet frame: origin on the floor 2.8 m below the camera, z up
    cfg["cell"] = {"pallet_from_camera": [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 2.8], [0, 0, 0, 1]]}
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "r.json"
    assert main(["run", str(dirs[0]), "--config", str(path), "--out", str(out), "--frame", "pallet"]) == 0
    text = capsys.readouterr().out
    assert "(pallet)" in text
    # the taller box (0.45 m) is first; its top lies 0.45 m above the floor in the pallet frame
    first = [line for line in text.splitlines() if line.strip().startswith("0 ")][0]
    assert first.split(",")[-1].split()[0] == "0.450"
    # result.json stays in the camera frame
    z = json.loads(out.read_text())["items"][0]["pose"][2][3]
    assert abs(z - 2.35) < 0.01
