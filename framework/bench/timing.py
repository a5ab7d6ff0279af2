"""Timing and memory measurement: repeated in-process runs of the engine (and of the peer
baseline) over scenes, interleaved so that machine drift hits every mode alike, reduced to
median / p95 statistics in milliseconds; peak memory in MiB.

Every timed run gets a fresh :class:`~framework.types.Capture` object, so the derived geometry
a capture caches (validity, normals, pixel areas) is computed again as for a new capture.
"""

from __future__ import annotations

import dataclasses
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from framework.bench.scenes import BenchScene
from framework.engine import TIMING_KEYS, Engine
from framework.types import Capture, Result

MODE_OFF = "off"
"""No observer: the pipeline alone."""
MODE_DISABLED = "recorder_disabled"
"""A Rerun recorder constructed with ``enabled=False`` registered as observer: the cost of the
hook mechanism itself."""
MODE_RECORD = "recording"
"""Recording every stage to an .rrd file (one recorder per run, flushed and closed)."""
MODES: tuple[str, ...] = (MODE_OFF, MODE_DISABLED, MODE_RECORD)
WALL = "wall"
"""Key of the wall time of ``Engine.run`` (for ``recording``: run + flush + close)."""
CPU = "cpu"
"""Key of the process's CPU time over the same span as :data:`WALL`, every thread counted (the
pipeline's helper thread, OpenCV's and Open3D's pools, the recorder's): ``cpu / wall`` is how many
cores a run kept busy."""


@dataclass(frozen=True)
class Stats:
    """Summary of ``n`` samples in milliseconds."""

    n: int
    median: float
    p95: float
    min: float
    max: float
    mean: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Stats:
        v = np.asarray(values, dtype=np.float64)
        if v.size == 0:
            return cls(0, float("nan"), float("nan"), float("nan"), float("nan"), float("nan"))
        return cls(int(v.size), float(np.median(v)), float(np.percentile(v, 95)), float(v.min()), float(v.max()),
                   float(v.mean()))

    def to_json(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return round(x, 3) if np.isfinite(x) else None

        return {"n": self.n, "median_ms": r(self.median), "p95_ms": r(self.p95), "min_ms": r(self.min),
                "max_ms": r(self.max), "mean_ms": r(self.mean)}


@dataclass
class Samples:
    """Per-key lists of millisecond samples (stage names, ``total``, ``wall``, ...)."""

    values: dict[str, list[float]] = field(default_factory=dict)

    def add(self, key: str, ms: float) -> None:
        self.values.setdefault(key, []).append(float(ms))

    def add_timing(self, timing: dict[str, float] | Any, keys: Sequence[str]) -> None:
        for k in keys:
            self.add(k, float(timing.get(k, 0.0)))

    def stats(self) -> dict[str, Stats]:
        return {k: Stats.of(v) for k, v in self.values.items()}

    @property
    def runs(self) -> int:
        return len(self.values.get(WALL, []))


def fresh(capture: Capture) -> Capture:
    """A new Capture over the same arrays, without the previous runs' cached derived geometry."""
    return dataclasses.replace(capture)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


@dataclass
class EngineTimer:
    """Runs an engine on a capture in one of :data:`MODES`; recordings go to ``record_dir`` and
    are deleted right after their size is noted."""

    engine: Engine
    record_dir: Path
    rrd_bytes: list[int] = field(default_factory=list)
    _count: int = 0

    def run(self, capture: Capture, mode: str, samples: Samples | None = None, index: int = 0) -> Result:
        from framework.recording import RerunRecorder

        cap = fresh(capture)
        c0 = time.process_time()
        if mode == MODE_OFF:
            t0 = time.perf_counter()
            result = self.engine.run(cap, index=index)
            wall = _ms(t0)
        else:
            self._count += 1
            path = self.record_dir / f"bench-{self._count:05d}.rrd"
            spec = self.engine.loaded.config.recording
            t0 = time.perf_counter()
            rec = RerunRecorder(path, spec, enabled=mode == MODE_RECORD)
            try:
                result = self.engine.run(cap, index=index, observers=[rec])
                run_ms = _ms(t0)
            finally:
                rec.close()
            wall = _ms(t0)
            if mode == MODE_RECORD and samples is not None:
                samples.add("run_only", run_ms)
                samples.add("flush_close", wall - run_ms)
            if path.exists():
                self.rrd_bytes.append(path.stat().st_size)
                path.unlink()
        cpu = (time.process_time() - c0) * 1000.0
        if samples is not None:
            samples.add_timing(result.timing_ms, TIMING_KEYS)
            samples.add(WALL, wall)
            samples.add(CPU, cpu)
        return result


def time_peer(peer: Any, capture: Capture, samples: Samples | None, keys: Sequence[str]) -> Result:
    """One timed run of the peer baseline."""
    cap = fresh(capture)
    c0 = time.process_time()
    t0 = time.perf_counter()
    result = peer.run(cap)
    wall = _ms(t0)
    cpu = (time.process_time() - c0) * 1000.0
    if samples is not None:
        samples.add_timing(result.timing_ms, keys)
        samples.add(WALL, wall)
        samples.add(CPU, cpu)
    return result


@dataclass
class SceneRuns:
    """The outcome of timing one set of scenes: samples per mode, the peer's samples, and one
    result per scene of each (for scoring)."""

    modes: dict[str, Samples]
    peer: Samples
    results: list[Result]
    peer_results: list[Result]


def time_scenes(timer: EngineTimer, peer: Any, peer_keys: Sequence[str], scenes: Sequence[BenchScene],
                repeats: int, modes: Sequence[str] = MODES, progress: Callable[[str], None] | None = None
                ) -> SceneRuns:
    """Warm up (one untimed run per scene of the pipeline and of the peer), then ``repeats``
    rounds over the scenes, each scene run once in every mode and by the peer, in turn."""
    modes_s = {m: Samples() for m in modes}
    peer_s = Samples()
    results: list[Result] = []
    peer_results: list[Result] = []
    for i, sc in enumerate(scenes):
        results.append(timer.run(sc.capture, MODE_OFF, None, index=i))
        peer_results.append(time_peer(peer, sc.capture, None, peer_keys))
    for r in range(repeats):
        if progress is not None:
            progress(f"round {r + 1}/{repeats}")
        for i, sc in enumerate(scenes):
            for m in modes:
                timer.run(sc.capture, m, modes_s[m], index=i)
            time_peer(peer, sc.capture, peer_s, peer_keys)
    return SceneRuns(modes=modes_s, peer=peer_s, results=results, peer_results=peer_results)


def peak_rss_mib() -> float:
    """This process's resident-set high-water mark (``getrusage`` ``ru_maxrss``) in MiB."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 1024.0


def _proc_status_mib(field_name: str) -> float | None:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field_name + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def current_rss_mib() -> float | None:
    """This process's current resident set in MiB (Linux ``/proc/self/status`` VmRSS), else None."""
    return _proc_status_mib("VmRSS")


def own_peak_rss_mib() -> float:
    """The high-water mark of this process's own address space (Linux VmHWM, which
    :func:`reset_peak_rss` resets), else ``getrusage``'s. ``getrusage`` in a child also keeps
    the parent's mark from the moment of the fork, so a child measures itself with this."""
    hwm = _proc_status_mib("VmHWM")
    return hwm if hwm is not None else peak_rss_mib()


def reset_peak_rss() -> bool:
    """Reset the RSS high-water mark to the current RSS (Linux ``/proc/self/clear_refs`` 5, which
    ``getrusage`` then reports); False where that is not possible."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
    except OSError:
        return False
    return True


def tracemalloc_peak(fn: Callable[[], object]) -> tuple[float, float]:
    """(peak MiB of Python-tracked allocations, wall ms) of one call of ``fn``. numpy buffers are
    tracked; OpenCV's and Open3D's native buffers are not, so this is a lower bound."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        t0 = time.perf_counter()
        fn()
        wall = _ms(t0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20, wall
