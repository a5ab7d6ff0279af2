"""Builds the routing graph from a validated config: instantiates each stage with its params
validated against the plugin's own model, and checks the routes (every label the classifier
can emit has a route or an explicit ``drop``; every route names a label it can emit)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError

from framework.config import LoadedConfig, StageSpec, format_loc
from framework.errors import ConfigError, PluginError, UnknownPluginError, short_repr
from framework.registry import StageRegistry, did_you_mean
from framework.stages import CLASSIFIER, GROUPER, POSE, PROTOCOL_OF, SEGMENTER


@dataclass(frozen=True)
class Branch:
    """One route: the item kind it produces, its grouper and its pose estimator."""

    label: str
    kind: str
    grouper: Any
    pose: Any


@dataclass(frozen=True)
class RoutingGraph:
    """The instantiated pipeline: segmenter, classifier, and a branch (or None = drop) per label."""

    segmenter: Any
    classifier: Any
    branches: dict[str, Branch | None]


def build_stage(kind: str, spec: StageSpec, loc: tuple[str, ...], loaded: LoadedConfig,
                registry: StageRegistry, seed: int) -> Any:
    """Instantiate one stage, validating its params; errors name file and dotted path."""
    try:
        reg = registry.get(kind, spec.plugin)
    except UnknownPluginError as exc:
        raise ConfigError(str(exc), loaded.file_for((*loc, "plugin")), format_loc((*loc, "plugin"))) from None
    params_model = reg.cls.Params
    try:
        params = params_model.model_validate(spec.params)
    except ValidationError as exc:
        err = exc.errors()[0]
        ploc = (*loc, "params", *err["loc"])
        fields = list(params_model.model_fields)
        if err["type"] == "extra_forbidden":
            bad = str(err["loc"][-1])
            msg = (f"unknown param {bad!r} for {kind} plugin {spec.plugin!r}{did_you_mean(bad, fields)}; "
                   f"params: {', '.join(fields) or 'none'}")
        else:
            msg = f"{err['msg']} (got {short_repr(err.get('input'))})"
        more = f" (and {exc.error_count() - 1} more errors)" if exc.error_count() > 1 else ""
        raise ConfigError(msg + more, loaded.file_for(ploc), format_loc(ploc)) from None
    try:
        stage = reg.cls(params, seed=seed)
    except Exception as exc:
        raise PluginError(f"{kind} plugin {spec.plugin!r} ({reg.module}) failed to initialise: "
                          f"{type(exc).__name__}: {exc}") from exc
    proto = PROTOCOL_OF.get(kind)
    if proto is not None and not isinstance(stage, proto):
        raise PluginError(f"{kind} plugin {spec.plugin!r} ({reg.module}) does not implement the "
                          f"{proto.__name__} interface")
    return stage


def build_graph(loaded: LoadedConfig, registry: StageRegistry) -> RoutingGraph:
    """Instantiate and check the whole routing graph."""
    cfg = loaded.config
    seed = cfg.seed
    segmenter = build_stage(SEGMENTER, cfg.segmenter, ("segmenter",), loaded, registry, seed)
    classifier = build_stage(CLASSIFIER, cfg.classifier, ("classifier",), loaded, registry, seed)
    emitted = set(classifier.emitted_labels())
    branches: dict[str, Branch | None] = {}
    for label, route in cfg.routes.items():
        if label not in emitted:
            raise ConfigError(
                f"route for label {label!r}, which classifier {cfg.classifier.plugin!r} never emits"
                f"{did_you_mean(label, sorted(emitted))}; it emits: {', '.join(sorted(emitted))}",
                loaded.file_for(("routes", label)), f"routes.{label}")
        if route == "drop":
            branches[label] = None
            continue
        loc = ("routes", label)
        grouper = build_stage(GROUPER, route.grouper, (*loc, "grouper"), loaded, registry, seed)
        pose = build_stage(POSE, route.pose, (*loc, "pose"), loaded, registry, seed)
        branches[label] = Branch(label=label, kind=route.kind, grouper=grouper, pose=pose)
    missing = sorted(emitted - set(branches))
    if missing:
        raise ConfigError(
            f"classifier {cfg.classifier.plugin!r} can emit {', '.join(map(repr, missing))} but no route "
            "handles it; add a route or 'drop'", loaded.file_for(("routes",)), "routes")
    return RoutingGraph(segmenter=segmenter, classifier=classifier, branches=branches)
