"""Cost of recording at the sensor's resolution (1280x1024): opt-in with ``-m slow``.

Pipeline: the ``watershed_edges`` segmenter and the ``single`` / ``surface_graph`` groupers when
they are installed (else the in-test stand-ins of test_recording), the in-test area classifier
and rectangle pose. Prints the best of 5 interleaved times; asserts recording off < 2 % and on < 50 %.
Run: ``.venv/bin/pytest tests/test_recording_cost.py -m slow -s``.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import numpy as np
import pytest
import scene_builder as sb
import test_recording as tr
import yaml

from framework.config import load_config_text
from framework.engine import Engine
from framework.plugin_manager import get_plugin_manager
from framework.recording import RerunRecorder

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _opt_in(request):
    if "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("benchmark: opt in with -m slow")


def big_scene(exact_depth: bool):
    boxes = [sb.BoxTop(-0.55 + 0.45 * i, -0.35 + 0.7 * j, 0.40, 0.30, 0.30 + 0.02 * i, yaw_deg=5.0 * i)
             for i in range(3) for j in range(2)]
    discs = sb.pack(0.55, -0.3, 3, 4, 0.09, 0.035, 0.25) + sb.pack(0.55, 0.3, 3, 4, 0.09, 0.035, 0.25)
    cap = sb.render(sb.Scene(boxes=boxes, discs=discs), sb.camera(1280, 1024, fx=2030.0), seed=2)
    if exact_depth:
        cap = tr.Capture(intensity=cap.intensity, points=cap.camera.unproject_depth(cap.points[..., 2]),
                         camera=cap.camera, name="big")
    return cap


def config(pm) -> dict:
    from framework.plugin_manager import build_registry

    reg = build_registry(pm)
    cfg = yaml.safe_load(yaml.safe_dump(tr.CONFIG))
    cfg["recording"] = {"point_stride_px": 4}
    if ("segmenter", "watershed_edges") in reg:
        cfg["segmenter"] = {"plugin": "watershed_edges"}
    if ("grouper", "surface_graph") in reg:
        cfg["routes"]["product_top"]["grouper"] = {"plugin": "surface_graph"}
    if ("grouper", "single") in reg:
        cfg["routes"]["box"]["grouper"] = {"plugin": "single"}
    return cfg


def interleaved_ms(fns: dict, n: int) -> dict[str, float]:
    """Best wall time in ms of each callable, run in turn ``n`` times (so drift hits all alike;
    the minimum is the least disturbed by other processes on a shared machine)."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(n):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[key].append((time.perf_counter() - t0) * 1000.0)
    return {k: float(np.min(v)) for k, v in times.items()}


@pytest.mark.parametrize("exact_depth", [False, True], ids=["points", "depth"])
def test_recording_cost_1280x1024(tmp_path: Path, exact_depth: bool):
    mods = [tr]
    for name in ("plugins.watershed_edges",):
        with contextlib.suppress(ImportError):
            mods.append(__import__(name, fromlist=["_"]))
    pm = get_plugin_manager(load_entry_points=False, extra_plugins=tuple(mods))
    cfg = config(pm)
    loaded = load_config_text(yaml.safe_dump(cfg, sort_keys=False), "bench.yaml")
    engine = Engine(loaded, pm=pm)
    cap = big_scene(exact_depth)
    n = 5

    def fresh():  # derived geometry is cached per Capture: time it every run, as a real run does
        return tr.Capture(intensity=cap.intensity, points=cap.points, camera=cap.camera, name=cap.name)

    engine.run(fresh())  # warm up imports and caches
    off = RerunRecorder(tmp_path / "off.rrd", loaded.config.recording, enabled=False)
    rec = RerunRecorder(tmp_path / "on.rrd", loaded.config.recording)
    ms = interleaved_ms({"base": lambda: engine.run(fresh()),
                         "disabled": lambda: engine.run(fresh(), observers=[off]),
                         "on": lambda: engine.run(fresh(), observers=[rec])}, n)
    base, disabled, on = ms["base"], ms["disabled"], ms["on"]
    t0 = time.perf_counter()
    rec.close()
    close_ms = (time.perf_counter() - t0) * 1000.0
    result = engine.run(fresh())
    size_mb = (tmp_path / "on.rrd").stat().st_size / 1e6
    on_total = on + close_ms / n
    print(f"\n[{'depth' if exact_depth else 'points'} storage] segmenter {cfg['segmenter']['plugin']}, "
          f"{len(result.items)} items: pipeline {base:.0f} ms; recorder disabled {disabled:.0f} ms "
          f"({(disabled / base - 1) * 100:+.1f} %); recording {on:.0f} ms + close {close_ms:.0f} ms / {n} "
          f"scenes = {(on_total / base - 1) * 100:+.1f} %; {size_mb / n:.1f} MB per scene")
    # end to end the disabled recorder is lost in the noise of a shared machine; its real cost is
    # the hook calls that return at once: time them directly
    hooks = 2 + 2 * 2 * 3 + 1  # run start/finish, before/after per stage (2 routes), segment, classify
    name = pm.register(off)
    t0 = time.perf_counter()
    for _ in range(2000):
        pm.hook.depal_after_stage(stage="pose", plugin="x", capture=cap, context=None, route="box", output=[],
                                  elapsed_ms=1.0)
    per_call_ms = (time.perf_counter() - t0) / 2000 * 1000.0
    pm.unregister(name=name)
    print(f"  disabled recorder: {per_call_ms * 1000:.1f} us per hook call, ~{hooks} calls per run")
    assert per_call_ms * hooks < base * 0.02
    assert on_total < base * 1.5
