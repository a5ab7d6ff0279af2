"""Builds the pluggy plugin manager: hookspecs, the built-in plugins, then external ones from
the ``depal.plugins`` entry-point group, then the modules named in ``DEPAL_PLUGINS``
(comma-separated import names, for plugins that are not installed as distributions).
``DEPAL_NO_PLUGIN_AUTOLOAD=1`` skips entry points; ``DEPAL_TRACE_HOOKS=1`` prints every hook
call to stderr."""

from __future__ import annotations

import importlib
import os
import sys
from importlib.metadata import entry_points

import pluggy

from framework import hookspecs
from framework.errors import PluginError
from framework.hookspecs import PROJECT
from framework.registry import StageRegistry

ENTRY_POINT_GROUP = "depal.plugins"

DEFAULT_PLUGINS: tuple[str, ...] = ("plugins.single", "plugins.surface_graph", "plugins.plane_ransac",
                                     "plugins.cylinder_ransac", "plugins.watershed_edges", "plugins.area_circle",
                                     "plugins.synth.source")
"""Built-in plugin modules, registered in this order (filled as plugins land)."""


def get_plugin_manager(load_entry_points: bool | None = None,
                       extra_plugins: tuple[object, ...] = ()) -> pluggy.PluginManager:
    """A fresh plugin manager with every hook declared and every plugin loaded.

    :param load_entry_points: load ``depal.plugins`` entry points; default: unless the env var
        ``DEPAL_NO_PLUGIN_AUTOLOAD`` is set.
    :param extra_plugins: further plugin objects or modules (tests use this).
    """
    pm = pluggy.PluginManager(PROJECT)
    pm.add_hookspecs(hookspecs)
    for mod_name in DEFAULT_PLUGINS:
        try:
            module = importlib.import_module(mod_name)
        except ImportError as exc:
            raise PluginError(f"built-in plugin module {mod_name} failed to import: {exc}") from exc
        pm.register(module, name=mod_name)
    if load_entry_points is None:
        load_entry_points = not os.environ.get("DEPAL_NO_PLUGIN_AUTOLOAD")
    if load_entry_points:
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            if pm.get_plugin(ep.name) is not None or pm.is_blocked(ep.name):
                continue
            try:
                plugin = ep.load()
            except Exception as exc:  # a broken external plugin must fail loudly, naming itself
                dist = ep.dist.name if ep.dist else "?"
                raise PluginError(f"plugin {ep.name!r} (distribution {dist}, {ep.value}) failed to load: "
                                  f"{type(exc).__name__}: {exc}") from exc
            pm.register(plugin, name=ep.name)
            pm._depal_dists = getattr(pm, "_depal_dists", {})  # type: ignore[attr-defined]
            pm._depal_dists[ep.name] = ep.dist.name if ep.dist else None  # type: ignore[attr-defined]
    for mod_name in filter(None, (m.strip() for m in os.environ.get("DEPAL_PLUGINS", "").split(","))):
        if pm.get_plugin(mod_name) is not None:
            continue
        try:
            module = importlib.import_module(mod_name)
        except Exception as exc:
            raise PluginError(f"plugin module {mod_name!r} from DEPAL_PLUGINS failed to import: "
                              f"{type(exc).__name__}: {exc}") from exc
        pm.register(module, name=mod_name)
    for plugin in extra_plugins:
        pm.register(plugin)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"a plugin implements a hook depal does not define: {exc}") from exc
    if os.environ.get("DEPAL_TRACE_HOOKS"):
        pm.trace.root.setwriter(sys.stderr.write)
        pm.enable_tracing()
    return pm


def build_registry(pm: pluggy.PluginManager) -> StageRegistry:
    """Ask every plugin to register its stage classes; remembers which distribution each came
    from. Implementations are called one plugin at a time so a duplicate names both sides."""
    registry = StageRegistry()
    dists: dict[str, str | None] = getattr(pm, "_depal_dists", {})
    for impl in reversed(pm.hook.depal_register_stages.get_hookimpls()):
        registry.current_distribution = dists.get(impl.plugin_name) or (
            "depal" if impl.plugin_name in DEFAULT_PLUGINS else None)
        kwargs = {"registry": registry}
        impl.function(*[kwargs[a] for a in impl.argnames])
    registry.current_distribution = None
    return registry
