"""The ``drums-and-kegs`` site config end to end on a small rendered scene of cylinders lying on
their side (configs/layouts/lying_cylinders.yaml: drum, keg, paper roll, film roll): each is
labelled ``curved``, fitted by ``cylinder_ransac`` and recognised (IoU >= 0.5) with its top-face
centre within 1 cm; the default config's plane fit of the same scene gets the diameter wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from framework.engine import Engine
from framework.evaluation.rectangles import iou_matrix, project_rectangles
from framework.plugin_manager import get_plugin_manager
from framework.types import Result, SyntheticScene
from plugins.synth.layouts import load_layout
from plugins.synth.source import SyntheticSource, render_layout

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "configs" / "sites" / "drums-and-kegs.yaml"


@pytest.fixture(scope="module")
def scene() -> SyntheticScene:
    layout = load_layout(ROOT / "configs" / "layouts" / "lying_cylinders.yaml")
    return render_layout(layout, np.random.SeedSequence([0, 0, 1]), SyntheticSource.Params(scale=0.35))


def _run(config: Path, scene: SyntheticScene) -> Result:
    return Engine.from_file(config, pm=get_plugin_manager(load_entry_points=False)).run(scene.capture)


def _matches(scene: SyntheticScene, result: Result) -> list[tuple[float, object]]:
    """Per ground-truth item: (best IoU of projected top faces, that detection)."""
    cam = scene.capture.camera
    gt = scene.ground_truth
    g = project_rectangles(np.array([x.pose for x in gt]), np.array([x.size[:2] for x in gt]), cam)
    d = project_rectangles(np.array([x.pose for x in result.items]), np.array([x.size[:2] for x in result.items]),
                           cam)
    iou = iou_matrix(g, d)
    return [(float(iou[k].max()), result.items[int(iou[k].argmax())]) for k in range(len(gt))]


def test_site_config_recognises_every_lying_cylinder(scene: SyntheticScene) -> None:
    result = _run(SITE, scene)
    assert len(result.items) == len(scene.ground_truth) == 4
    for g, (iou, item) in zip(scene.ground_truth, _matches(scene, result), strict=True):
        assert iou >= 0.5
        assert item.label == "curved" and item.kind == "box"
        assert item.stages == {"grouper": "single", "pose": "cylinder_ransac"}
        assert np.linalg.norm(item.center - g.pose[:3, 3]) < 0.01
        assert abs(item.size[1] - g.size[1]) < 0.015  # the diameter
        assert abs(abs(float(item.pose[:3, 0] @ g.pose[:3, 0])) - 1.0) < 1e-3  # +x along the axis


def test_default_plane_fit_underestimates_the_diameter(scene: SyntheticScene) -> None:
    """Without the option every mantle is a ``box`` for the plane fitter, whose rectangle bounds
    only the measured central strip: the cylinder route's diameters are several times closer."""
    site = _matches(scene, _run(SITE, scene))
    default = _matches(scene, _run(ROOT / "configs" / "default.yaml", scene))
    assert all(item.label == "box" for _, item in default)
    site_err = [abs(item.size[1] - g.size[1]) for g, (_, item) in zip(scene.ground_truth, site, strict=True)]
    plane_err = [abs(item.size[1] - g.size[1]) for g, (_, item) in zip(scene.ground_truth, default, strict=True)]
    assert np.mean(plane_err) > 3 * np.mean(site_err)
