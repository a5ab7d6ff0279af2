"""Runs the whole benchmark and returns its figures as one JSON-ready mapping (keys documented
in :mod:`framework.bench.report`)."""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.bench.memprobe import probe
from framework.bench.peer import PEER_NAME, PEER_TIMING_KEYS, Open3DBaseline, PeerParams
from framework.bench.report import BENCH_FORMAT, load_average, machine_info
from framework.bench.scenes import BenchScene, bench_layout, dataset_scenes, random_scenes, render_layout_data
from framework.bench.timing import (
    MODE_DISABLED,
    MODE_OFF,
    MODE_RECORD,
    EngineTimer,
    SceneRuns,
    Stats,
    fresh,
    peak_rss_mib,
    time_scenes,
    tracemalloc_peak,
)
from framework.engine import Engine
from framework.types import Result

REFERENCE_RESOLUTION = (1280, 1024)
"""The structured-light sensor's native size: ratios of the size sweep are taken against it."""
DEFAULT_RESOLUTIONS: tuple[tuple[int, int], ...] = ((640, 480), (1280, 1024), (2064, 1544))
DEFAULT_ITEMS: tuple[int, ...] = (4, 16, 48)
DEFAULT_LARGE = (4096, 3000)


@dataclass(frozen=True)
class BenchOptions:
    """What to benchmark (the ``depal bench`` arguments after ``--quick`` defaults are applied)."""

    config: Path
    scenes: int = 5
    repeats: int = 5
    resolutions: tuple[tuple[int, int], ...] = DEFAULT_RESOLUTIONS
    items: tuple[int, ...] = DEFAULT_ITEMS
    record: bool = False
    dataset: Path | None = None
    scene_scale: float = 1.0
    large: tuple[int, int] | None = DEFAULT_LARGE
    seed: int = 0
    mix: str = "table1"


def _stats_json(samples: dict[str, list[float]]) -> dict[str, Any]:
    return {k: Stats.of(v).to_json() for k, v in samples.items()}


def _median(samples: SceneRuns | None, key: str, mode: str = MODE_OFF) -> float:
    if samples is None:
        return float("nan")
    return Stats.of(samples.modes[mode].values.get(key, [])).median


def _recognition(name: str, scenes: Sequence[BenchScene], results: Sequence[Result]) -> dict[str, Any]:
    from framework.evaluation import category_order, score_scene, summarise
    from framework.evaluation.summary import ALL

    scores = [score_scene(s.ground_truth, r, s.capture.camera, scene=s.name) for s, r in zip(scenes, results,
                                                                                             strict=True)]
    cats = category_order({c for sc in scores for c in sc.categories})
    summary = summarise(name, scores, cats)
    overall = summary.categories[ALL]
    return {"rate": overall.rate, "recognised": overall.recognised, "scored": overall.scored,
            "detections": summary.detections, "false_positives": summary.false_positives,
            "categories": {c: {"rate": st.rate, "recognised": st.recognised, "scored": st.scored}
                           for c, st in summary.categories.items() if c != ALL}}


def _cores(samples: dict[str, list[float]]) -> float | None:
    """Median CPU time over median wall time of one mode's runs (None without both)."""
    cpu, wall = Stats.of(samples.get("cpu", [])).median, Stats.of(samples.get("wall", [])).median
    return round(cpu / wall, 3) if math.isfinite(cpu) and math.isfinite(wall) and wall > 0 else None


def _pct(a: float, b: float) -> float | None:
    return round(100.0 * (a / b - 1.0), 2) if b > 0 and math.isfinite(a) and math.isfinite(b) else None


class Bench:
    """One benchmark run: an engine, the peer baseline, a temp dir for recordings."""

    def __init__(self, options: BenchOptions, log: Callable[[str], None] = lambda _m: None) -> None:
        self.o = options
        self.log = log
        self.engine = Engine.from_file(options.config)
        self.peer = Open3DBaseline(PeerParams(), seed=options.seed)

    def _time(self, timer: EngineTimer, scenes: Sequence[BenchScene], modes: Sequence[str]) -> SceneRuns:
        return time_scenes(timer, self.peer, PEER_TIMING_KEYS, scenes, self.o.repeats, modes,
                           progress=lambda m: self.log(f"  {m}"))

    def _point(self, runs: SceneRuns, scenes: Sequence[BenchScene]) -> dict[str, Any]:
        return {"runs": runs.modes[MODE_OFF].runs,
                "depal": {"stages": _stats_json(runs.modes[MODE_OFF].values)},
                "peer": {"stages": _stats_json(runs.peer.values)},
                "recognition": {"depal": _recognition("depal", scenes, runs.results),
                                "peer": _recognition(PEER_NAME, scenes, runs.peer_results)}}

    def main_scenes(self) -> tuple[list[BenchScene], str]:
        o = self.o
        if o.dataset is not None:
            return dataset_scenes(o.dataset, o.scenes), f"dataset {o.dataset}"
        self.log(f"rendering {o.scenes} {o.mix} scene(s) (scale {o.scene_scale})")
        return (random_scenes(self.engine.registry, o.scenes, o.seed, o.mix, o.scene_scale),
                f"synthetic mix {o.mix}, source seed {o.seed}, scale {o.scene_scale}")

    def run(self) -> dict[str, Any]:
        o = self.o
        t_start = time.perf_counter()
        doc: dict[str, Any] = {"format": BENCH_FORMAT, "machine": machine_info(), "config": str(o.config),
                               "seed": o.seed, "repeats": o.repeats, "warmup_runs_per_scene": 1}
        scenes, source = self.main_scenes()
        cams = sorted({(s.capture.camera.width, s.capture.camera.height) for s in scenes})
        doc["scenes"] = {"source": source, "count": len(scenes), "names": [s.name for s in scenes],
                         "resolutions": [list(c) for c in cams]}
        modes = (MODE_OFF, MODE_DISABLED) + ((MODE_RECORD,) if o.record else ())
        with tempfile.TemporaryDirectory(prefix="depal-bench-rrd-") as tmp:
            timer = EngineTimer(self.engine, Path(tmp))
            self.log(f"timing {len(scenes)} scene(s) x {o.repeats} repeat(s), modes {', '.join(modes)} + peer")
            runs = self._time(timer, scenes, modes)
            rrd = list(timer.rrd_bytes)
        doc["pipeline"] = self._pipeline(runs, modes, rrd)
        doc["peer"] = {"name": PEER_NAME, "params": self.peer.params.model_dump(mode="json"),
                       "runs": runs.peer.runs, "stages": _stats_json(runs.peer.values),
                       "cores_used": _cores(runs.peer.values)}
        doc["recognition"] = {"depal": _recognition("depal", scenes, runs.results),
                              "peer": _recognition(PEER_NAME, scenes, runs.peer_results)}
        peer_total = Stats.of(runs.peer.values.get("total", [])).median
        doc["time_ratio_depal_over_peer"] = round(_median(runs, "total") / peer_total, 3) if peer_total > 0 else None
        doc["memory"] = self._memory(scenes)
        doc["sweeps"] = self._sweeps()
        doc["memory"]["process_peak_rss_mib"] = round(peak_rss_mib(), 1)
        doc["elapsed_s"] = round(time.perf_counter() - t_start, 1)
        doc["machine"]["loadavg_1min_end"] = load_average()
        return doc

    def _pipeline(self, runs: SceneRuns, modes: Sequence[str], rrd: list[int]) -> dict[str, Any]:
        out: dict[str, Any] = {"runs_per_mode": runs.modes[MODE_OFF].runs,
                               "modes": {m: {"stages": _stats_json(runs.modes[m].values)} for m in modes}}
        out["cores_used"] = {m: _cores(runs.modes[m].values) for m in modes}
        off = _median(runs, "wall")
        out["overhead_pct"] = {m: _pct(_median(runs, "wall", m), off) for m in modes if m != MODE_OFF}
        if rrd:
            out["recording_file_mib"] = Stats.of([b / 2**20 for b in rrd]).to_json()["median_ms"]
        return out

    def _memory(self, scenes: Sequence[BenchScene]) -> dict[str, Any]:
        o = self.o
        first = scenes[0].capture
        self.log("memory: tracemalloc of one run, fresh-process probes")
        traced, _ = tracemalloc_peak(lambda: self.engine.run(fresh(first)))
        mem: dict[str, Any] = {"tracemalloc_peak_mib": round(traced, 1),
                               "tracemalloc_note": "Python and numpy allocations only (not OpenCV/Open3D buffers)",
                               "one_run": probe(first, o.config)}
        if o.large is not None:
            self.log(f"rendering the {o.large[0]}x{o.large[1]} capture")
            big = render_layout_data(self.engine.registry, bench_layout(16, o.large, o.seed),
                                     f"bench-16-{o.large[0]}x{o.large[1]}", o.seed)
            mem["large_input"] = probe(big.capture, o.config)
            del big
        return mem

    def _sweeps(self) -> dict[str, Any]:
        o = self.o
        base_items = sorted(o.items)[len(o.items) // 2]
        item_res = REFERENCE_RESOLUTION if REFERENCE_RESOLUTION in o.resolutions else max(
            o.resolutions, key=lambda r: r[0] * r[1])
        with tempfile.TemporaryDirectory(prefix="depal-bench-rrd-") as tmp:
            timer = EngineTimer(self.engine, Path(tmp))
            by_res = []
            for res in o.resolutions:
                self.log(f"size sweep: {base_items} items at {res[0]}x{res[1]}")
                sc = [render_layout_data(self.engine.registry, bench_layout(base_items, res, o.seed),
                                         f"bench-{base_items}-{res[0]}x{res[1]}", o.seed)]
                runs = self._time(timer, sc, (MODE_OFF,))
                by_res.append({"resolution": list(res), "pixels": res[0] * res[1], **self._point(runs, sc)})
            by_items = []
            for n in o.items:
                self.log(f"item sweep: {n} items at {item_res[0]}x{item_res[1]}")
                sc = [render_layout_data(self.engine.registry, bench_layout(n, item_res, o.seed),
                                         f"bench-{n}-{item_res[0]}x{item_res[1]}", o.seed)]
                runs = self._time(timer, sc, (MODE_OFF,))
                by_items.append({"items": n, **self._point(runs, sc)})
        ref = next((p for p in by_res if tuple(p["resolution"]) == REFERENCE_RESOLUTION), by_res[0] if by_res else None)
        ratios = []
        for p in by_res:
            if ref is None or p is ref:
                continue
            t, t0 = (q["depal"]["stages"]["total"]["median_ms"] for q in (p, ref))
            pt, pt0 = (q["peer"]["stages"]["total"]["median_ms"] for q in (p, ref))
            ratios.append({"resolution": p["resolution"], "reference": ref["resolution"],
                           "time_ratio": round(t / t0, 3) if t0 else None,
                           "peer_time_ratio": round(pt / pt0, 3) if pt0 else None,
                           "pixel_ratio": round(p["pixels"] / ref["pixels"], 3)})
        return {"resolution": {"layout_items": base_items, "points": by_res, "ratios": ratios},
                "items": {"resolution": list(item_res), "points": by_items}}


def run_bench(options: BenchOptions, log: Callable[[str], None] = lambda _m: None) -> dict[str, Any]:
    """Run every part of the benchmark; returns the figures (see :mod:`framework.bench.report`)."""
    return Bench(options, log).run()
