"""Shared fixtures: a plugin manager with the toy plugins, YAML layer writers, tiny captures."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, settings

TESTS = Path(__file__).parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

import scene_builder as sb  # noqa: E402
import toy_plugins  # noqa: E402

from framework.plugin_manager import get_plugin_manager  # noqa: E402

TOY_CONFIG = {
    "seed": 3,
    "segmenter": {"plugin": "toy_depth", "params": {"min_height_m": 0.05}},
    "classifier": {"plugin": "toy_area", "params": {"big_area_m2": 0.02}},
    "routes": {
        "big": {"kind": "box", "grouper": {"plugin": "toy_single"}, "pose": {"plugin": "toy_centroid"}},
        "small": "drop",
    },
}


@pytest.fixture
def toy_pm():
    """A plugin manager with the built-ins, no entry points, and the toy plugins."""
    return get_plugin_manager(load_entry_points=False, extra_plugins=(toy_plugins,))


@pytest.fixture
def write_yaml(tmp_path):
    """Write a mapping (or raw text) as YAML under tmp_path; returns the path."""

    def _write(name: str, data) -> Path:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
        return path

    return _write


@pytest.fixture
def two_box_scene():
    """Two box tops at different heights on a floor, with their ground truth."""
    scene = sb.Scene(boxes=[sb.BoxTop(-0.25, 0.0, 0.40, 0.30, 0.30, yaw_deg=10.0),
                            sb.BoxTop(0.30, 0.05, 0.30, 0.20, 0.45)])
    capture = sb.render(scene, sb.camera(240, 192, fx=250.0))
    gt = [sb.box_gt(f"item-{i}", b, scene.camera_height_m) for i, b in enumerate(scene.boxes)]
    return capture, gt


# Hypothesis profiles of the fuzz tests (tests/test_fuzz_*.py): deterministic (derandomized, no
# example database) so CI is repeatable. "default": a few hundred cases in the normal run;
# "long": thousands, opt-in with  DEPAL_FUZZ=long .venv/bin/pytest tests/test_fuzz_capture.py tests/test_fuzz_config.py
FUZZ_PROFILE = os.environ.get("DEPAL_FUZZ", "default")
_FUZZ_COMMON = {"deadline": None, "derandomize": True, "database": None, "print_blob": True,
                "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large,
                                          HealthCheck.function_scoped_fixture]}
settings.register_profile("default", max_examples=25, **_FUZZ_COMMON)
settings.register_profile("long", max_examples=1000, **_FUZZ_COMMON)
if FUZZ_PROFILE not in ("default", "long"):
    raise pytest.UsageError(f"DEPAL_FUZZ must be 'default' or 'long', got {FUZZ_PROFILE!r}")
settings.load_profile(FUZZ_PROFILE)
