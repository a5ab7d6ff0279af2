"""A dim intensity image (a 12-bit sensor written to a 16-bit PNG) is lifted before the stages,
so luminance thresholds written for a well-exposed image still hold."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scene_builder as sb
from test_intensity_tops import _black_caps

from framework.config import load_config
from framework.engine import Engine
from framework.errors import ConfigError
from framework.evaluation import score_scene
from framework.photometric import bright_level, intensity_gain, normalised_capture

DEFAULT = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"


def _ramp(top: float) -> np.ndarray:
    return np.linspace(0.0, top, 200 * 300, dtype=np.float32).reshape(200, 300)


def test_a_dim_image_is_lifted_to_the_minimum_level_and_a_bright_one_is_untouched():
    dim = _ramp(4095 / 65535)  # 12 bits used of 16
    gain = intensity_gain(dim, 99.5, 0.35)
    assert bright_level(dim * gain, 99.5) == pytest.approx(0.35, rel=1e-3)
    assert intensity_gain(_ramp(0.8), 99.5, 0.35) == 1.0
    assert intensity_gain(np.zeros((20, 30), np.float32), 99.5, 0.35) == 1.0  # black: nothing to scale
    assert intensity_gain(dim, 99.5, 0.0) == 1.0  # off


def test_lifting_keeps_the_points_and_their_derived_geometry():
    cap, _, _ = _black_caps()
    normals = cap.normals  # computed once on the original
    same, gain = normalised_capture(cap, 99.5, 0.35)
    assert same is cap and gain == 1.0
    dim = replace(cap, intensity=cap.intensity / 16)
    dim.__dict__["normals"] = normals
    lifted, gain = normalised_capture(dim, 99.5, 0.35)
    assert gain > 4 and lifted is not dim
    assert lifted.points is dim.points and lifted.normals is normals
    assert float(lifted.intensity.max()) <= 1.0
    np.testing.assert_allclose(lifted.intensity, np.minimum(dim.intensity * np.float32(gain), 1.0))


def _engine(write_yaml, level: float) -> Engine:
    cfg = write_yaml(f"site-{level}.yaml", {"extends": str(DEFAULT), "photometric": {"min_bright_level": level}})
    return Engine(load_config(cfg))


def test_black_caps_in_a_12_bit_image_are_still_found(write_yaml):
    cap, _, _ = _black_caps()
    gt = [sb.pack_gt("pack", 0.0, 0.0, 2, 3, 0.08, 0.3, 2.8)]
    dim = replace(cap, intensity=np.round(cap.intensity * 4095) / 65535)  # 12-bit data, 16-bit file
    found = {}
    for level in (0.35, 0.0):
        for name, capture in (("full", cap), ("dim", dim)):
            result = _engine(write_yaml, level).run(capture)
            assert score_scene(gt, result, capture.camera).recognised.tolist() == [True]
            found[(level, name)] = [(it.kind, len(it.region_ids)) for it in result.items]
    pack = [("shrink_wrap", 6)]  # the six caps, found as circles in the intensity image
    assert found[(0.35, "full")] == found[(0.0, "full")] == found[(0.35, "dim")] == pack
    # without the lift the caps' rims are below the circle contrast: only the shoulders' box is seen
    assert found[(0.0, "dim")] == [("box", 1)]


def test_the_level_is_validated(write_yaml):
    cfg = write_yaml("bad.yaml", {"extends": str(DEFAULT), "photometric": {"min_bright_level": 1.5}})
    with pytest.raises(ConfigError, match="photometric.min_bright_level"):
        load_config(cfg)
