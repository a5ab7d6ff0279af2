"""Fuzzing configs: random YAML text, random mutations of the default config's mapping, random
``extends`` chains, and random values (in range, out of range, wrong type) for every param of
every registered plugin. The only outcomes are a working engine or a one-line DepalError
(ConfigError naming the file and dotted path for params); a config that validates runs the real
pipeline on small scenes to a valid result. Profiles: tests/conftest.py (``DEPAL_FUZZ=long``)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

import annotated_types as at
import numpy as np
import pytest
import scene_builder as sb
import yaml
from hypothesis import given
from hypothesis import strategies as st

from framework.commands.common import DEFAULT_CONFIG
from framework.config import LoadedConfig, load_config
from framework.engine import Engine
from framework.errors import ConfigError, DepalError, PluginError
from framework.graph import build_stage
from framework.plugin_manager import build_registry, get_plugin_manager
from framework.stages import CLASSIFIER, GROUPER, POSE, SEGMENTER
from framework.types import Camera, Capture, Result

PM = get_plugin_manager(load_entry_points=False)
REGISTRY = build_registry(PM)
DEFAULT_MAPPING: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG.read_text())
PLUGINS = sorted((r.cls.kind, r.cls.name) for r in REGISTRY.all())


def write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    return path


def load_or_error(path: Path) -> Engine | None:
    """An engine for the config, or None after a one-line DepalError; anything else raises."""
    try:
        return Engine(load_config(path), pm=PM, registry=REGISTRY)
    except DepalError as exc:
        msg = str(exc)
        assert "\n" not in msg and len(msg) < 2000, msg
        return None


# -- random YAML text ---------------------------------------------------------------------------
YAML_TOKENS = ["seed:", "segmenter:", "classifier:", "routes:", "plugin:", "params:", "extends:", "cell:", "roi:",
               "recording:", " watershed_edges", " area_circle", " single", " plane_ransac", " drop", " box",
               " &a", " *a", " !!python/object:os.system", " !!binary", " <<: *a", "{", "}", "[", "]", ",", "- ",
               "\n", "\n  ", "\n    ", "\t", ": ", "'", '"', "#", " 1e999", " .nan", " -.inf", " 99999999999999999999",
               " ~", " yes", " 2001-01-01", "---", "...", "%YAML 1.1", "?", "|", ">", "\\x00", "é", "\ufeff"]


@given(text=st.one_of(st.text(max_size=300), st.lists(st.sampled_from(YAML_TOKENS), max_size=60).map("".join)))
def test_fuzz_yaml_text(text):
    with tempfile.TemporaryDirectory() as tmp:
        load_or_error(write(Path(tmp), "fuzz.yaml", text))


@given(data=st.binary(max_size=300))
def test_fuzz_config_bytes(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.yaml"
        path.write_bytes(data)
        load_or_error(path)


# -- random mutations of the default config -----------------------------------------------------
yaml_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=10),
    st.sampled_from([10**30, -1, 0, 2**31, float("nan"), float("inf"), "drop", "box", "shrink_wrap",
                     *(name for _, name in PLUGINS), "nope"]))
yaml_value = st.recursive(yaml_leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c,
                                                                                           max_size=4),
                          max_leaves=12)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out.extend(_paths(v, (*prefix, k)))
    return out


@st.composite
def mutated_config(draw) -> Any:
    cfg = yaml.safe_load(yaml.safe_dump(DEFAULT_MAPPING))
    for _ in range(draw(st.integers(1, 4))):
        paths = [p for p in _paths(cfg) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = cfg
        for key in path[:-1]:
            parent = parent[key]
        action = draw(st.sampled_from(["drop", "replace", "add", "plugin", "number"]))
        if action == "drop":
            del parent[path[-1]]
        elif action == "replace":
            parent[path[-1]] = draw(yaml_value)
        elif action == "add" and isinstance(parent[path[-1]], dict):
            parent[path[-1]][draw(st.text(max_size=8))] = draw(yaml_value)
        elif action == "plugin" and isinstance(parent[path[-1]], dict) and "plugin" in parent[path[-1]]:
            parent[path[-1]]["plugin"] = draw(st.sampled_from([n for _, n in PLUGINS] + ["nope", ""]))
        elif action == "number":
            parent[path[-1]] = draw(st.one_of(st.floats(), st.integers()))
    return cfg


@given(cfg=mutated_config())
def test_fuzz_config_mappings(cfg):
    with tempfile.TemporaryDirectory() as tmp:
        load_or_error(write(Path(tmp), "mutated.yaml", yaml.safe_dump(cfg, sort_keys=False)))


@given(links=st.lists(st.sampled_from(["none", "next", "self", "first", "dir", "missing", "bad"]),
                      min_size=1, max_size=5),
       overrides=st.lists(st.sampled_from(["", "seed: 3\n", "routes: {noise: drop}\n", "seed: -1\n",
                                           "classifier: {plugin: area_circle}\n", "nope: 1\n", "[1]\n"]),
                          min_size=5, max_size=5))
def test_fuzz_extends_chains(links, overrides):
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "adir").mkdir()
        n = len(links)
        for i, link in enumerate(links):
            target = {"none": None, "next": f"c{i + 1}.yaml" if i + 1 < n else str(DEFAULT_CONFIG),
                      "self": f"c{i}.yaml", "first": "c0.yaml", "dir": "adir", "missing": "gone.yaml",
                      "bad": "c0.yaml\x00"}[link]
            text = (f"extends: {yaml.safe_dump(target).split(chr(10))[0]}\n" if target else "") + overrides[i]
            write(tmp, f"c{i}.yaml", text)
        load_or_error(tmp / "c0.yaml")


# -- random values for every param of every registered plugin -----------------------------------
def _bounds(field) -> tuple[float | None, float | None, bool, bool]:
    lo = hi = None
    lo_open = hi_open = False
    for m in field.metadata:
        if isinstance(m, at.Ge):
            lo = m.ge
        elif isinstance(m, at.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, at.Le):
            hi = m.le
        elif isinstance(m, at.Lt):
            hi, hi_open = m.lt, True
    return lo, hi, lo_open, hi_open


def param_value(field) -> st.SearchStrategy:
    """In-range values (most of the time), the bounds, just outside them, wrong types."""
    lo, hi, lo_open, hi_open = _bounds(field)
    wrong = st.one_of(st.none(), st.text(max_size=6), st.lists(st.integers(), max_size=2), st.booleans(),
                      st.sampled_from([float("nan"), float("inf"), -float("inf"), 10**400, -10**400, "1e-3"]))
    ann = field.annotation
    if ann is int:
        a = -(10**6) if lo is None else int(lo) + (1 if lo_open else 0)
        b = 10**6 if hi is None else int(hi) - (1 if hi_open else 0)
        inside = st.integers(a, max(a, b))
        outside = st.sampled_from([a - 1, b + 1, a - 10**6, b + 10**9])
        return st.one_of(inside, inside, inside, st.sampled_from([a, b]), outside, wrong)
    if ann is float:
        a = -1e6 if lo is None else lo
        b = 1e6 if hi is None else hi
        inside = st.floats(a, b, exclude_min=lo_open, exclude_max=hi_open, allow_nan=False)
        edges = [x for x, open_ in ((a, lo_open), (b, hi_open)) if not open_]
        outside = st.sampled_from([math.nextafter(a, -math.inf), math.nextafter(b, math.inf), a - 1.0, b * 10 + 1])
        return st.one_of(inside, inside, inside, st.sampled_from(edges or [a + (b - a) / 2]), outside, wrong)
    return st.one_of(st.text(max_size=10), st.none(), wrong)


@st.composite
def plugin_params(draw, cls: type) -> dict[str, Any]:
    fields = cls.Params.model_fields
    names = draw(st.lists(st.sampled_from(sorted(fields)), max_size=min(4, len(fields)), unique=True)) \
        if fields else []
    params = {n: draw(param_value(fields[n])) for n in names}
    if draw(st.integers(0, 14)) == 0:
        params[draw(st.text(min_size=1, max_size=8))] = draw(yaml_leaf)
    return params


def _config_with(kind: str, name: str, params: dict[str, Any]) -> dict[str, Any]:
    """The default config with (kind, name) and ``params`` in place of that stage."""
    cfg = yaml.safe_load(yaml.safe_dump(DEFAULT_MAPPING))
    spec = {"plugin": name, "params": params}
    if kind in (SEGMENTER, CLASSIFIER):
        cfg[kind] = spec
    else:
        for label in ("box", "product_top"):
            cfg["routes"][label]["grouper" if kind == GROUPER else "pose"] = spec
    return cfg


def _scenes() -> list[Capture]:
    scene = sb.Scene(boxes=[sb.BoxTop(-0.2, -0.05, 0.40, 0.30, 0.30, yaw_deg=15.0)],
                     discs=sb.pack(0.25, 0.1, 2, 3, 0.07, 0.03, 0.25))
    full = sb.render(scene, sb.camera(96, 72, fx=90.0), seed=1)
    holes = np.array(full.points, copy=True)
    holes[::3, ::2] = np.nan
    tiny_cam = Camera(width=3, height=2, fx=5.0, fy=5.0, cx=1.0, cy=0.5)
    tiny = Capture(intensity=np.zeros((2, 3), np.float32),
                   points=tiny_cam.unproject_depth(np.full((2, 3), 2.5, np.float32)), camera=tiny_cam, name="tiny")
    return [full, Capture(intensity=full.intensity, points=holes, camera=full.camera, name="holes"), tiny]


SCENES = _scenes()
LOADED_DEFAULT: LoadedConfig = load_config(DEFAULT_CONFIG)


@pytest.mark.parametrize("kind,name", PLUGINS, ids=[f"{k}-{n}" for k, n in PLUGINS])
@given(data=st.data())
def test_fuzz_plugin_params(kind, name, data):
    cls = REGISTRY.get(kind, name).cls
    params = data.draw(plugin_params(cls))
    if kind not in (SEGMENTER, CLASSIFIER, GROUPER, POSE):  # e.g. scene_source: only the params model
        from framework.config import StageSpec

        try:
            build_stage(kind, StageSpec(plugin=name, params=params), ("source",), LOADED_DEFAULT, REGISTRY, 0)
        except ConfigError as exc:
            assert "source.params" in str(exc) and "\n" not in str(exc)
        except PluginError as exc:  # valid params the plugin refuses when built (e.g. a missing file)
            assert repr(name) in str(exc) and "\n" not in str(exc)
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = write(Path(tmp), "params.yaml", yaml.safe_dump(_config_with(kind, name, params), sort_keys=False))
        try:
            engine = Engine(load_config(path), pm=PM, registry=REGISTRY)
        except ConfigError as exc:
            msg = str(exc)
            # a param that makes the classifier emit a label no route handles is a config error too
            assert "params.yaml" in msg and (".params" in msg or "no route handles" in msg) and "\n" not in msg, msg
            return
    for capture in SCENES:  # valid params: the pipeline must run (a StageError is a plugin crash)
        result = engine.run(capture)
        assert isinstance(result, Result)
        for it in result.items:
            assert np.isfinite(it.pose).all() and all(s > 0 for s in it.size)
