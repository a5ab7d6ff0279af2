"""Meta-tests: every hook documented and exercised by a test; every plugin param described."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from framework import hookspecs
from framework.plugin_manager import build_registry, get_plugin_manager

HOOKS = [name for name, fn in inspect.getmembers(hookspecs, inspect.isfunction) if name.startswith("depal_")]
TESTS = Path(__file__).parent


def test_there_are_hooks():
    assert {"depal_register_stages", "depal_before_stage", "depal_after_stage", "depal_on_stage_error",
            "depal_run_start", "depal_run_finish"} <= set(HOOKS)


@pytest.mark.parametrize("name", HOOKS)
def test_hook_is_documented(name):
    fn = getattr(hookspecs, name)
    doc = inspect.getdoc(fn) or ""
    assert doc, f"{name} has no docstring"
    for param in inspect.signature(fn).parameters:
        assert f":param {param}:" in doc, f"{name} does not document {param}"


@pytest.mark.parametrize("name", HOOKS)
def test_hook_is_exercised_by_a_test(name):
    texts = [p.read_text() for p in TESTS.rglob("*.py") if p.name != "test_meta.py"]
    assert any(name in t for t in texts), f"no test implements or calls {name}"


def test_every_registered_params_field_is_described():
    registry = build_registry(get_plugin_manager(load_entry_points=False))
    for reg in registry.all():
        doc = (reg.cls.__doc__ or "").strip()
        assert doc, f"{reg.kind} plugin {reg.name} has no docstring"
        for field_name, field in reg.cls.Params.model_fields.items():
            assert field.description, f"{reg.kind} plugin {reg.name}: param {field_name} has no docstring"


CONFIGS = Path(__file__).parent.parent / "configs"
PIPELINE_CONFIGS = sorted(p for p in CONFIGS.rglob("*.yaml") if "layouts" not in p.parts)


def test_shipped_configs_exist():
    names = {p.relative_to(CONFIGS).as_posix() for p in PIPELINE_CONFIGS}
    assert {"default.yaml", "conventional.yaml", "sites/example-site.yaml"} <= names


@pytest.mark.parametrize("path", PIPELINE_CONFIGS, ids=lambda p: p.relative_to(CONFIGS).as_posix())
def test_every_shipped_config_validates(path):
    from framework.engine import Engine

    engine = Engine.from_file(path, pm=get_plugin_manager(load_entry_points=False))
    assert engine.graph.branches, f"{path} routes nothing"
