"""The example external plugin package installs with pip and is selected from YAML, with no
change to depal itself."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import scene_builder as sb
import yaml
from conftest import TESTS

from framework.io import write_capture

EXAMPLE = TESTS.parent / "examples" / "depal-circularity"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                           "--target", str(target), str(EXAMPLE)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return target


def run_depal(args, installed, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(installed), str(TESTS)]),
           "DEPAL_PLUGINS": "toy_plugins"}
    exe = Path(sys.executable).parent / "depal"
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env, cwd=tmp_path)


def test_plugins_lists_it_with_its_distribution(installed, tmp_path):
    proc = run_depal(["plugins", "--kind", "classifier"], installed, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "circularity  (depal_circularity, distribution depal-circularity)" in proc.stdout
    assert "min_circularity" in proc.stdout


def test_selected_from_yaml_it_runs_a_scene(installed, tmp_path):
    scene = sb.Scene(boxes=[sb.BoxTop(-0.3, 0.0, 0.4, 0.3, 0.3)],
                     discs=sb.pack(0.3, 0.0, 2, 3, 0.09, 0.03, 0.25))
    write_capture(tmp_path / "scene", sb.render(scene, sb.camera(320, 256, fx=400.0)))
    route = {"grouper": {"plugin": "toy_single"}, "pose": {"plugin": "toy_centroid"}}
    cfg = {"segmenter": {"plugin": "toy_depth"},
           "classifier": {"plugin": "circularity", "params": {"box_min_area_m2": 0.05}},
           "routes": {"box": {"kind": "box", **route}, "product_top": {"kind": "shrink_wrap", **route},
                      "noise": "drop"}}
    (tmp_path / "site.yaml").write_text(yaml.safe_dump(cfg))
    proc = run_depal(["run", "scene", "--config", "site.yaml", "--out", "r.json", "--quiet"], installed, tmp_path)
    assert proc.returncode == 0, proc.stderr
    items = json.loads((tmp_path / "r.json").read_text())["items"]
    kinds = sorted(it["kind"] for it in items)
    assert kinds == ["box"] + ["shrink_wrap"] * 6
