"""Runs configs (and optionally the ground truth itself) over a dataset's scenes and scores
every result; one process or a pool of workers, each building its engines once."""

from __future__ import annotations

import multiprocessing
import tempfile
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.errors import CaptureError, DepalError
from framework.evaluation.metrics import SceneScore, failed_scene_score, score_scene
from framework.evaluation.params import EvalParams
from framework.evaluation.summary import ConfigSummary, category_order, summarise
from framework.io import load_capture, load_gt, load_result, write_result
from framework.progress import progress
from framework.types import GroundTruthItem, Item, Result

GT_RUN_NAME = "ground_truth"
"""Report name of the ``--gt-as-results`` self-check."""


@dataclass(frozen=True)
class Scene:
    """A capture directory with its ground truth."""

    name: str
    path: Path
    gt: tuple[GroundTruthItem, ...]


@dataclass(frozen=True)
class RunSpec:
    """What produces the detections: a config file, or the ground truth (``path`` None)."""

    name: str
    path: Path | None


@dataclass(frozen=True)
class RunEval:
    """One run over the dataset: its per-scene scores and their summary."""

    spec: RunSpec
    scores: tuple[SceneScore, ...]
    summary: ConfigSummary


@dataclass(frozen=True)
class EvalReport:
    """Everything the report shows: the dataset, its scenes, categories (report order) and runs."""

    dataset: str
    scenes: tuple[str, ...]
    categories: tuple[str, ...]
    runs: tuple[RunEval, ...]
    params: EvalParams
    skipped: tuple[str, ...] = ()
    """Capture directories left out for lacking gt.json."""

    @property
    def failed(self) -> list[tuple[str, str, str]]:
        """(run, scene, error) of every failed scene."""
        return [(r.spec.name, s, e) for r in self.runs for s, e in r.summary.failed]


def find_scenes(dataset_dir: str | Path, limit: int | None = None) -> tuple[list[Scene], list[Path]]:
    """The scenes directly under ``dataset_dir`` (directories holding capture.json and gt.json),
    sorted by name, at most ``limit``; and the directories skipped for lacking gt.json.

    Every scene's ground truth is read here, so a bad gt.json stops the evaluation before any run.
    """
    root = Path(dataset_dir)
    if not root.is_dir():
        raise CaptureError(root, "dataset directory not found")
    scenes: list[Scene] = []
    skipped: list[Path] = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        if not (sub / "capture.json").is_file():
            continue
        if not (sub / "gt.json").is_file():
            skipped.append(sub)
            continue
        if limit is not None and len(scenes) >= limit:
            break
        scenes.append(Scene(name=sub.name, path=sub, gt=tuple(load_gt(sub / "gt.json"))))
    if not scenes:
        raise CaptureError(root, "no scenes: expected sub-directories with capture.json and gt.json")
    return scenes, skipped


def run_specs(config_paths: Sequence[str | Path], gt_as_results: bool) -> list[RunSpec]:
    """Runs named by config file stem (plus the ground-truth self-check); names must be unique."""
    specs = [RunSpec(GT_RUN_NAME, None)] if gt_as_results else []
    for p in config_paths:
        specs.append(RunSpec(Path(p).stem, Path(p)))
    seen: dict[str, RunSpec] = {}
    for s in specs:
        if s.name in seen:
            raise DepalError(f"two runs would both be reported as {s.name!r} ({seen[s.name].path or 'ground truth'} "
                             f"and {s.path}); rename one config file")
        seen[s.name] = s
    if not specs:
        raise DepalError("nothing to evaluate: give --config FILE (repeatable) or --gt-as-results")
    return specs


def gt_as_result(scene: Scene) -> Result:
    """The ground truth as detections, passed through result.json writing and reading so the
    whole FORMATS.md chain is exercised."""
    items = tuple(Item(kind=g.kind, pose=g.pose, size=g.size, score=1.0, stages={"source": "gt.json"})
                  for g in scene.gt)
    with tempfile.TemporaryDirectory(prefix="depal-gt-") as tmp:
        path = Path(tmp) / "result.json"
        write_result(path, Result(items=items, timing_ms={}, scene=scene.name))
        result = load_result(path)
    return Result(items=result.items, timing_ms={}, scene=scene.name)


def build_engines(specs: Sequence[RunSpec], extra_plugins: tuple[object, ...] = ()) -> list[Any]:
    """One engine per config run (None for the ground truth), sharing one plugin manager."""
    from framework.config import load_config
    from framework.engine import Engine
    from framework.plugin_manager import get_plugin_manager

    if all(s.path is None for s in specs):
        return [None for _ in specs]
    pm = get_plugin_manager(extra_plugins=extra_plugins)
    return [Engine(load_config(s.path), pm=pm) if s.path is not None else None for s in specs]


def score_one(engine: Any, scene: Scene, index: int, params: EvalParams) -> SceneScore:
    """Run (or, with no engine, take the ground truth) and score one scene; a failed run gives a
    failed score instead of raising."""
    try:
        capture = load_capture(scene.path)
        result = gt_as_result(scene) if engine is None else engine.run(capture, index=index)
    except DepalError as exc:  # StageError, CaptureError, or a plugin's own error: this scene failed
        return failed_scene_score(scene.name, scene.gt, str(exc))
    return score_scene(scene.gt, result, capture.camera, params, scene=scene.name)


_WORKER: dict[str, Any] = {}


def _init_worker(specs: list[RunSpec], scenes: list[Scene], params: EvalParams,
                 extra_plugins: tuple[object, ...]) -> None:
    _WORKER.update(engines=build_engines(specs, extra_plugins), scenes=scenes, params=params)


def _work(job: tuple[int, int]) -> SceneScore:
    run, index = job
    return score_one(_WORKER["engines"][run], _WORKER["scenes"][index], index, _WORKER["params"])


def _pool_context() -> multiprocessing.context.BaseContext:
    # fork: workers inherit in-process plugins (tests) and skip re-importing heavy modules
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _scores(specs: list[RunSpec], scenes: list[Scene], params: EvalParams, workers: int,
            engines: list[Any], extra_plugins: tuple[object, ...]) -> Iterator[SceneScore]:
    jobs = [(r, i) for r in range(len(specs)) for i in range(len(scenes))]
    if workers <= 1 or len(jobs) <= 1:
        for r, i in jobs:
            yield score_one(engines[r], scenes[i], i, params)
        return
    n = min(workers, len(jobs))
    with ProcessPoolExecutor(max_workers=n, mp_context=_pool_context(), initializer=_init_worker,
                             initargs=(specs, scenes, params, extra_plugins)) as pool:
        try:
            yield from pool.map(_work, jobs, chunksize=1)
        except BrokenProcessPool as exc:
            raise DepalError(f"an eval worker process died ({exc}); run with --workers 1 to see which scene "
                             "crashes it") from exc


def evaluate(dataset_dir: str | Path, config_paths: Sequence[str | Path] = (), *, gt_as_results: bool = False,
             workers: int = 1, limit: int | None = None, params: EvalParams | None = None,
             extra_plugins: tuple[object, ...] = (), show_progress: bool = True) -> EvalReport:
    """Run every config (and the ground truth if asked) on every scene and score the results.

    Configs are loaded (and their plugins' params checked) before anything runs, so a bad config
    fails at once. Scenes whose run fails are recorded in the report, not raised. Results do not
    depend on ``workers`` (only latencies do).
    """
    params = params or EvalParams()
    if workers < 1:
        raise DepalError(f"workers must be >= 1, got {workers}")
    specs = run_specs(config_paths, gt_as_results)
    scenes, skipped = find_scenes(dataset_dir, limit)
    engines = build_engines(specs, extra_plugins)
    total = len(specs) * len(scenes)
    flat = list(progress(_scores(specs, scenes, params, workers, engines, extra_plugins), total=total,
                         label="eval", enabled=show_progress))
    categories = category_order(c for s in scenes for c in (g.category for g in s.gt))
    runs = []
    for r, spec in enumerate(specs):
        scores = tuple(flat[r * len(scenes):(r + 1) * len(scenes)])
        runs.append(RunEval(spec=spec, scores=scores, summary=summarise(spec.name, scores, categories)))
    return EvalReport(dataset=str(dataset_dir), scenes=tuple(s.name for s in scenes), categories=categories,
                      runs=tuple(runs), params=params,
                      skipped=tuple(p.name for p in skipped))
