"""Items cut by the edge of the view are not offered: their visible part is not the item."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scene_builder as sb

from framework.config import load_config
from framework.engine import Engine
from framework.evaluation import score_scene
from framework.image_border import border_overlap_px
from framework.types import Item

DEFAULT = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"
CAM = sb.camera(320, 256, fx=500.0)  # at 2.5 m a pixel spans 5 mm; the view is 1.6 m wide there


def _face(x: float, y: float, z: float, sx: float, sy: float) -> Item:
    return Item(kind="box", pose=sb.pose_of_top(x, y, z, 0.0), size=(sx, sy), score=0.9)


def test_a_face_inside_the_view_is_clear_of_the_border():
    assert border_overlap_px(_face(0.0, 0.0, 2.5, 0.4, 0.3), CAM, 0.005) is None


def test_a_face_running_out_of_the_view_reaches_past_the_border():
    # right edge at x = 0.95 m: u = 159.5 + 0.95 * 500 / 2.5 = 349.5, 30 px past the last column
    over = border_overlap_px(_face(0.75, 0.0, 2.5, 0.4, 0.3), CAM, 0.005)
    assert over == pytest.approx(349.5 - 319 + 1.0, abs=1e-6)  # + the 1-pixel band (5 mm at 2.5 m)


def test_the_band_is_metric_at_the_face_depth():
    # right edge 3 px inside the image: inside a 20 mm band (4 px at 2.5 m), outside a 10 mm one (2 px)
    x_right = (319 - 3 - 159.5) * 2.5 / 500
    face = _face(x_right - 0.2, 0.0, 2.5, 0.4, 0.3)
    assert border_overlap_px(face, CAM, 0.02) == pytest.approx(1.0, abs=1e-6)
    assert border_overlap_px(face, CAM, 0.01) is None


@pytest.mark.parametrize("enabled", [True, False])
def test_the_default_pipeline_does_not_offer_a_box_cut_by_the_view(write_yaml, enabled):
    inside = sb.BoxTop(-0.25, 0.0, 0.40, 0.30, 0.30)
    cut = sb.BoxTop(0.75, 0.05, 0.40, 0.30, 0.30)  # its right third lies outside the view
    scene = sb.Scene(boxes=[inside, cut])
    capture = sb.render(scene, CAM)
    cfg = write_yaml("site.yaml", {"extends": str(DEFAULT),
                                   "image_border": {"enabled": enabled}})
    result = Engine(load_config(cfg)).run(capture)
    gt = [sb.box_gt("inside", inside, scene.camera_height_m)]
    score = score_scene(gt, result, capture.camera)
    assert score.recognised.tolist() == [True]
    cut_items = [it for it in result.items if it.center[0] > 0.3]
    reasons = [f.reason for f in result.failures if f.reason.startswith("cut by the image border")]
    if enabled:
        assert len(result.items) == 1 and cut_items == []
        assert len(reasons) == 1 and "only part of it is seen" in reasons[0]
    else:
        assert len(cut_items) == 1 and reasons == []
        # what it would offer: the visible part only, narrower than the 0.40 m box
        assert min(cut_items[0].size[:2]) < 0.30 or max(cut_items[0].size[:2]) < 0.40 - 0.05
        np.testing.assert_array_less(cut_items[0].center[0], cut.x)


def test_the_margin_is_validated(write_yaml):
    from framework.errors import ConfigError

    cfg = write_yaml("bad.yaml", {"extends": str(DEFAULT),
                                  "image_border": {"margin_m": -0.01}})
    with pytest.raises(ConfigError, match="image_border.margin_m"):
        load_config(cfg)
