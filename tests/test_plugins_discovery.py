"""Plugin discovery: a real entry point, duplicate names, misspelled hooks, registry errors."""

from __future__ import annotations

import sys
import textwrap

import pytest

from framework.errors import DuplicatePluginError, PluginError, UnknownPluginError
from framework.hookspecs import hookimpl
from framework.plugin_manager import build_registry, get_plugin_manager
from framework.registry import StageRegistry
from framework.stages import Stage


@pytest.fixture
def entry_point_dist(tmp_path, monkeypatch):
    """A tiny installed distribution 'depal-toy-ext' exposing module toy_ext via depal.plugins."""
    (tmp_path / "toy_ext.py").write_text(textwrap.dedent('''
        from framework.hookspecs import hookimpl
        from framework.stages import Stage

        class ExtGrouper(Stage):
            """Groups everything into one item."""
            kind = "grouper"
            name = "ext_all_in_one"

            def group(self, capture, regions, region_ids):
                from framework.types import Group, Grouping
                return Grouping(groups=(Group(region_ids=tuple(region_ids)),))

        @hookimpl
        def depal_register_stages(registry):
            registry.add(ExtGrouper)
    '''))
    info = tmp_path / "depal_toy_ext-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: depal-toy-ext\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[depal.plugins]\ntoy_ext = toy_ext\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("toy_ext", None)


def test_entry_point_plugin_is_discovered_with_its_distribution(entry_point_dist):
    registry = build_registry(get_plugin_manager())
    reg = registry.get("grouper", "ext_all_in_one")
    assert reg.distribution == "depal-toy-ext"
    assert reg.module == "toy_ext"


def test_autoload_can_be_disabled(entry_point_dist, monkeypatch):
    monkeypatch.setenv("DEPAL_NO_PLUGIN_AUTOLOAD", "1")
    registry = build_registry(get_plugin_manager())
    assert ("grouper", "ext_all_in_one") not in registry


def test_broken_entry_point_fails_loudly(tmp_path, monkeypatch):
    (tmp_path / "bad_ext.py").write_text("raise RuntimeError('cannot import me')\n")
    info = tmp_path / "bad_ext-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: bad-ext\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[depal.plugins]\nbad = bad_ext\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(PluginError, match=r"plugin 'bad' \(distribution bad-ext.*cannot import me"):
        get_plugin_manager()


def test_misspelled_hook_fails_check_pending():
    class Typo:
        @hookimpl
        def depal_register_stage(self, registry):  # missing 's'
            pass

    with pytest.raises(PluginError, match="depal_register_stage"):
        get_plugin_manager(load_entry_points=False, extra_plugins=(Typo(),))


class A(Stage):
    kind = "pose"
    name = "same"


def test_duplicate_names_both_modules():
    B = type("B", (Stage,), {"kind": "pose", "name": "same", "__module__": "other.module"})
    reg = StageRegistry()
    reg.add(A)
    with pytest.raises(DuplicatePluginError) as info:
        reg.add(B)
    assert "test_plugins_discovery.A" in str(info.value) and "other.module.B" in str(info.value)


def test_unknown_name_lists_and_suggests():
    reg = StageRegistry()
    reg.add(A)
    with pytest.raises(UnknownPluginError, match=r"did you mean 'same'.*available: same"):
        reg.get("pose", "sme")


def test_bad_registrations_rejected():
    reg = StageRegistry()
    with pytest.raises(PluginError, match="kind"):
        reg.add(type("X", (Stage,), {"kind": "painter", "name": "x"}))
    with pytest.raises(PluginError, match="name"):
        reg.add(type("Y", (Stage,), {"kind": "pose", "name": ""}))
    with pytest.raises(PluginError, match="Params"):
        reg.add(type("Z", (), {"kind": "pose", "name": "z", "Params": dict}))
