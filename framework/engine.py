"""Runs captures through the routing graph, timing every stage and telling observers."""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pluggy

from framework.config import LoadedConfig, load_config
from framework.duplicates import find_duplicates
from framework.errors import StageError
from framework.graph import RoutingGraph, build_graph
from framework.hidden import find_hidden
from framework.image_border import border_overlap_px
from framework.memory import retain_freed_memory
from framework.photometric import normalised_capture
from framework.plugin_manager import build_registry, get_plugin_manager
from framework.registry import StageRegistry
from framework.types import Camera, Capture, Classification, Group, Grouping, Item, PoseFailure, Regions, Result
from framework.work_area import work_area

TIMING_KEYS = ("segment", "classify", "group", "pose", "total")


@dataclass(frozen=True)
class RunContext:
    """What observers learn about a run: the scene, its index in a batch, and the config."""

    scene: str
    index: int
    config: LoadedConfig
    seed: int


class Engine:
    """A loaded config's routing graph plus the plugin manager whose observers watch it."""

    def __init__(self, loaded: LoadedConfig, pm: pluggy.PluginManager | None = None,
                 registry: StageRegistry | None = None) -> None:
        self.pm = pm if pm is not None else get_plugin_manager()
        self.registry = registry if registry is not None else build_registry(self.pm)
        self.loaded = loaded
        self.graph: RoutingGraph = build_graph(loaded, self.registry)
        retain_freed_memory()  # captures reuse warm buffers (see framework.memory)

    @classmethod
    def from_file(cls, path: str | Path, pm: pluggy.PluginManager | None = None) -> Engine:
        """Load a config file (with its ``extends`` chain) and build its graph."""
        return cls(load_config(path), pm=pm)

    def stage_names(self, label: str) -> dict[str, str]:
        branch = self.graph.branches[label]
        assert branch is not None
        return {"grouper": branch.grouper.name, "pose": branch.pose.name}

    def run(self, capture: Capture, index: int = 0, observers: Iterable[object] = ()) -> Result:
        """Run one capture; returns items in pick order (highest top face first).

        ``observers`` are plugin objects registered for this run only (e.g. a Rerun logger).
        Raises :class:`StageError` when a stage raises or returns malformed output.
        """
        registered = [self.pm.register(o) for o in observers]
        try:
            return self._run(capture, index)
        finally:
            for name in registered:
                if name is not None:
                    self.pm.unregister(name=name)

    def _call(self, stage: str, plugin: Any, ctx: RunContext, capture: Capture, route: str | None,
              fn: Any, *args: Any) -> tuple[Any, float]:
        hook = self.pm.hook
        hook.depal_before_stage(stage=stage, plugin=plugin.name, capture=capture, context=ctx, route=route)
        t0 = time.perf_counter()
        try:
            out = fn(*args)
        except StageError as exc:
            hook.depal_on_stage_error(stage=stage, plugin=plugin.name, capture=capture, context=ctx,
                                      route=route, error=exc)
            raise
        except Exception as exc:  # also a plugin's own DepalError: named with its stage and plugin
            hook.depal_on_stage_error(stage=stage, plugin=plugin.name, capture=capture, context=ctx,
                                      route=route, error=exc)
            raise StageError(stage, plugin.name, ctx.scene, f"{type(exc).__name__}: {exc}") from exc
        return out, (time.perf_counter() - t0) * 1000.0

    def _fail(self, stage: str, plugin: Any, ctx: RunContext, capture: Capture, route: str | None,
              message: str) -> StageError:
        err = StageError(stage, plugin.name, ctx.scene, message)
        self.pm.hook.depal_on_stage_error(stage=stage, plugin=plugin.name, capture=capture, context=ctx,
                                          route=route, error=err)
        return err

    def _after(self, stage: str, plugin: Any, ctx: RunContext, capture: Capture, route: str | None,
               output: Any, ms: float) -> None:
        self.pm.hook.depal_after_stage(stage=stage, plugin=plugin.name, capture=capture, context=ctx,
                                       route=route, output=output, elapsed_ms=ms)

    def _run(self, capture: Capture, index: int) -> Result:
        cfg = self.loaded.config
        ctx = RunContext(scene=capture.name, index=index, config=self.loaded, seed=cfg.seed)
        g = self.graph
        timing = dict.fromkeys(TIMING_KEYS, 0.0)
        t_start = time.perf_counter()
        capture, _ = normalised_capture(capture, cfg.photometric.percentile, cfg.photometric.min_bright_level)
        self.pm.hook.depal_run_start(capture=capture, context=ctx)
        view = capture  # the whole view: the border and hidden-item checks are about it
        if cfg.work_area.enabled:
            area = work_area(capture, cfg.work_area, cfg.seed)
            if area is not None:
                capture = capture.cropped(*area.crop, outside_ground=(area.ground_normal, area.outside_ground_m2))

        regions, ms = self._call("segment", g.segmenter, ctx, capture, None, g.segmenter.segment, capture)
        if not isinstance(regions, Regions) or regions.labels.shape != capture.shape:
            raise self._fail("segment", g.segmenter, ctx, capture, None,
                             f"returned {type(regions).__name__}, expected Regions with labels of shape "
                             f"{capture.shape}")
        timing["segment"] = ms
        self._after("segment", g.segmenter, ctx, capture, None, regions, ms)

        cls_out, ms = self._call("classify", g.classifier, ctx, capture, None, g.classifier.classify,
                                 capture, regions)
        self._check_classification(cls_out, g, ctx, capture)
        timing["classify"] = ms
        self._after("classify", g.classifier, ctx, capture, None, cls_out, ms)
        regions = cls_out.regions

        items: list[Item] = []
        failures: list[PoseFailure] = []
        for label, branch in g.branches.items():
            if branch is None:
                continue
            ids = tuple(int(r) for r in cls_out.ids_with(label))
            if not ids:
                continue
            grouping, ms = self._call("group", branch.grouper, ctx, capture, label, branch.grouper.group,
                                      capture, regions, ids)
            self._check_grouping(grouping, set(ids), branch.grouper, ctx, capture, label)
            timing["group"] += ms
            self._after("group", branch.grouper, ctx, capture, label, grouping, ms)

            stages = {"grouper": branch.grouper.name, "pose": branch.pose.name}
            outcomes, ms = self._call("pose", branch.pose, ctx, capture, label, self._estimate_all,
                                      branch.pose, capture, regions, grouping.groups)
            checked = []
            for out in outcomes:
                self._check_pose(out, branch.pose, ctx, capture, label)
                if isinstance(out, Item):
                    out = replace(out, kind=branch.kind, label=label, stages=stages)
                    items.append(out)
                else:
                    out = replace(out, label=label, stages=stages)
                    failures.append(out)
                checked.append(out)
            timing["pose"] += ms
            self._after("pose", branch.pose, ctx, capture, label, checked, ms)

        items, rejected = self._apply_roi(items)
        failures.extend(rejected)
        items, rejected = self._reject_at_border(items, view)
        failures.extend(rejected)
        items, rejected = self._drop_duplicates(items, view.camera)
        failures.extend(rejected)
        items.sort(key=lambda it: float(it.center[2]))
        timing["total"] = (time.perf_counter() - t_start) * 1000.0
        result = Result(items=tuple(items), failures=tuple(failures),
                        timing_ms={k: round(v, 3) for k, v in timing.items()}, scene=capture.name)
        self.pm.hook.depal_run_finish(capture=view, context=ctx, result=result)
        return result

    def _apply_roi(self, items: list[Item]) -> tuple[list[Item], list[PoseFailure]]:
        """Reject items whose top-face centre lies outside the cell's region of interest."""
        cell = self.loaded.config.cell
        if cell.roi is None or not items:
            return items, []
        T = cell.transform()
        roi = cell.roi
        lo = np.array([roi.x_m[0], roi.y_m[0], roi.z_m[0]])
        hi = np.array([roi.x_m[1], roi.y_m[1], roi.z_m[1]])
        kept, rejected = [], []
        for it in items:
            p = T[:3, :3] @ it.center + T[:3, 3]
            if np.all(p >= lo) and np.all(p <= hi):
                kept.append(it)
            else:
                rejected.append(PoseFailure(
                    f"outside the cell's region of interest: centre at pallet ({p[0]:.3f}, {p[1]:.3f}, "
                    f"{p[2]:.3f}) m", region_ids=it.region_ids, label=it.label, stages=it.stages))
        return kept, rejected

    def _reject_at_border(self, items: list[Item], capture: Capture) -> tuple[list[Item], list[PoseFailure]]:
        """Reject items whose top face reaches the image border (only part of it is seen)."""
        spec = self.loaded.config.image_border
        if not spec.enabled or not items:
            return items, []
        kept, rejected = [], []
        for it in items:
            over = border_overlap_px(it, capture.camera, spec.margin_m)
            if over is None:
                kept.append(it)
                continue
            rejected.append(PoseFailure(
                f"cut by the image border: its top face comes within {spec.margin_m * 1000:g} mm of the edge "
                f"of the view ({over:.1f} px past that margin), so only part of it is seen",
                region_ids=it.region_ids, label=it.label, stages=it.stages))
        return kept, rejected

    def _drop_duplicates(self, items: list[Item], camera: Camera) -> tuple[list[Item], list[PoseFailure]]:
        """Reject items whose top face lies mostly inside another item's at the same height, and
        (``duplicates.drop_hidden``) items the face of an item above them would hide."""
        spec = self.loaded.config.duplicates
        if not spec.enabled or len(items) < 2:
            return items, []
        items, rejected = _without(items, find_duplicates(items, spec.min_shared_fraction, spec.same_level_m),
                                   "duplicate: {frac:.0%} of its top face lies inside the {kind} item's at {at} "
                                   "(camera frame), at the same height")
        if spec.drop_hidden and len(items) > 1:
            items, hidden = _without(items, find_hidden(items, camera, spec.min_shared_fraction, spec.same_level_m),
                                     "hidden: {frac:.0%} of its top face, as the camera sees it, lies inside the "
                                     "{kind} item's at {at} (camera frame), which is above it")
            rejected += hidden
        return items, rejected

    @staticmethod
    def _estimate_all(pose: Any, capture: Capture, regions: Regions,
                      groups: tuple[Group, ...]) -> list[Item | PoseFailure]:
        return [pose.estimate(capture, regions, grp) for grp in groups]

    def _check_classification(self, out: Any, g: RoutingGraph, ctx: RunContext, capture: Capture) -> None:
        plugin = g.classifier
        if not isinstance(out, Classification) or not isinstance(out.regions, Regions):
            raise self._fail("classify", plugin, ctx, capture, None,
                             f"returned {type(out).__name__}, expected Classification")
        if len(out.labels) != len(out.regions) or out.regions.labels.shape != capture.shape:
            raise self._fail("classify", plugin, ctx, capture, None,
                             f"gave {len(out.labels)} labels for {len(out.regions)} regions")
        unknown = set(out.labels) - set(g.branches)
        if unknown:
            raise self._fail("classify", plugin, ctx, capture, None,
                             f"emitted labels it did not declare: {', '.join(sorted(unknown))}")

    def _check_grouping(self, out: Any, ids: set[int], plugin: Any, ctx: RunContext, capture: Capture,
                        label: str) -> None:
        if not isinstance(out, Grouping) or not all(isinstance(gr, Group) for gr in out.groups):
            raise self._fail("group", plugin, ctx, capture, label,
                             f"returned {type(out).__name__}, expected Grouping of Group")
        for gr in out.groups:
            extra = set(gr.region_ids) - ids
            if extra or not gr.region_ids:
                raise self._fail("group", plugin, ctx, capture, label,
                                 f"a group names regions it was not given: {sorted(extra)[:5]}"
                                 if extra else "returned an empty group")

    def _check_pose(self, out: Any, plugin: Any, ctx: RunContext, capture: Capture, label: str) -> None:
        if isinstance(out, PoseFailure):
            return
        if not isinstance(out, Item):
            raise self._fail("pose", plugin, ctx, capture, label,
                             f"returned {type(out).__name__}, expected Item or PoseFailure")
        pose = np.asarray(out.pose, dtype=np.float64)
        size = np.asarray(out.size, dtype=np.float64)
        ok = (pose.shape == (4, 4) and np.isfinite(pose).all() and size.ndim == 1 and size.size in (2, 3)
              and np.isfinite(size).all() and (size > 0).all() and np.isfinite(out.score))
        if ok:
            rot = pose[:3, :3]
            ok = np.allclose(rot.T @ rot, np.eye(3), atol=1e-4) and np.linalg.det(rot) > 0
        if not ok:
            raise self._fail("pose", plugin, ctx, capture, label,
                             "returned an item with a non-finite or non-rigid pose or a non-positive size")


def _without(items: list[Item], dropped: dict[int, tuple[int, float]], reason: str
             ) -> tuple[list[Item], list[PoseFailure]]:
    """``items`` without the ``dropped`` ones (index -> (index of the item that displaces it,
    shared fraction)), and a failure for each, its ``reason`` formatted with ``frac``, ``kind``
    (the other item's) and ``at`` (the other item's centre, metres)."""
    failures = []
    for i, (by, frac) in sorted(dropped.items()):
        it, other = items[i], items[by]
        c = other.center
        at = f"({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m"
        failures.append(PoseFailure(reason.format(frac=frac, kind=other.kind, at=at),
                                    region_ids=it.region_ids, label=it.label, stages=it.stages))
    return [it for i, it in enumerate(items) if i not in dropped], failures
