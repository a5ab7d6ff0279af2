"""Black cartons that return depth only in blobs (beyond the paper: ``dark_bridge_window_m``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from framework.engine import Engine
from framework.evaluation.rectangles import iou_matrix, project_rectangles
from framework.plugin_manager import get_plugin_manager
from framework.types import SyntheticScene
from plugins.synth.layouts import load_layout
from plugins.synth.source import SyntheticSource, render_layout

ROOT = Path(__file__).resolve().parents[1]
CASE = {"category": "case", "yaw_deg": 0.0, "size_m": [0.3, 0.2, 0.1697], "appearance_seed": 573328695}
LAYOUT = {
    "name": "three black cases",
    "seed": 1590358892,
    "camera": {"sensor": "structured_light", "resolution_px": [1280, 1024], "distance_m": 2.6699,
               "target_m": [0.0091, 0.0033]},
    "pallet": "eur",
    "items": [dict(CASE, position_m=[x, 0.3133]) for x in (-0.4509, -0.1185, 0.2103)],
}


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> SyntheticScene:
    path = tmp_path_factory.mktemp("dark") / "layout.yaml"
    path.write_text(yaml.safe_dump(LAYOUT), encoding="utf-8")
    return render_layout(load_layout(path), np.random.SeedSequence([0, 0, 1]), SyntheticSource.Params())


def _best_ious(scene: SyntheticScene, config: Path, tmp_path: Path, **segmenter: float) -> np.ndarray:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"extends": str(config), "segmenter": {"params": segmenter}}), encoding="utf-8")
    result = Engine.from_file(cfg, pm=get_plugin_manager(load_entry_points=False)).run(scene.capture)
    cam = scene.capture.camera
    gt = scene.ground_truth
    g = project_rectangles(np.array([x.pose for x in gt]), np.array([x.size[:2] for x in gt]), cam)
    if not result.items:
        return np.zeros(len(gt))
    d = project_rectangles(np.array([x.pose for x in result.items]), np.array([x.size[:2] for x in result.items]), cam)
    return iou_matrix(g, d).max(axis=1)


def test_black_cases_are_found_only_with_dark_bridging(scene: SyntheticScene, tmp_path: Path):
    dark = scene.capture.intensity < 0.15
    assert scene.capture.valid[dark].mean() < 0.7  # the cases lose much of their depth
    default = ROOT / "configs" / "default.yaml"
    on = _best_ious(scene, default, tmp_path)
    off = _best_ious(scene, default, tmp_path, dark_bridge_window_m=0.0)
    assert (on >= 0.5).sum() == 3, on
    assert (off >= 0.5).sum() < 3, off
