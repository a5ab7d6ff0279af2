"""The benchmark's outputs: the machine description, the human text report and the JSON file.

JSON (``depal bench --json OUT``, format ``depal.bench/1``; times in ms, memory in MiB; every
``stages`` mapping holds per-key ``{n, median_ms, p95_ms, min_ms, max_ms, mean_ms}``):

- ``format``, ``elapsed_s``, ``config``, ``seed``, ``repeats``, ``warmup_runs_per_scene``
- ``machine``: ``nproc``, ``platform``, ``machine``, ``python``, ``numpy``, ``open3d``, ``opencv``,
  ``rerun``, ``depal``, ``date_utc``, ``loadavg_1min`` (at the start; ``loadavg_1min_end`` at the end)
- ``scenes``: ``source``, ``count``, ``names``, ``resolutions``
- ``pipeline``: ``runs_per_mode``; ``modes`` -> ``off`` | ``recorder_disabled`` | ``recording``
  -> ``stages`` (segment, classify, group, pose, total from ``Result.timing_ms``; ``wall``;
  ``cpu``, the process's CPU time over the wall span, every thread; with recording also
  ``run_only`` and ``flush_close``); ``cores_used`` (median cpu / median wall per mode);
  ``overhead_pct`` (median wall vs ``off``);
  ``recording_file_mib`` (median .rrd size)
- ``peer``: ``name``, ``params``, ``runs``, ``stages`` (cloud, voxel, floor, cluster, fit, total, wall,
  cpu), ``cores_used``
- ``recognition`` -> ``depal`` | ``peer``: ``rate`` (in [0, 1]), ``recognised``, ``scored``,
  ``detections``, ``false_positives``, ``categories``
- ``time_ratio_depal_over_peer``: median total of depal / median total of the peer
- ``memory``: ``process_peak_rss_mib`` (whole benchmark process), ``tracemalloc_peak_mib`` (one
  run), ``one_run`` and ``large_input`` (fresh-process probes, see :mod:`framework.bench.memprobe`:
  ``startup_peak_rss_mib``, ``first_run_peak_rss_mib``, ``first_run_increase_mib``,
  ``rss_before_run_mib``, ``rss_peak_mib``, ``run_increase_mib``, ``peak_reset``, ``total_ms``,
  ``items``, ``width``, ``height``)
- ``sweeps``: ``resolution`` (``layout_items``, ``points``: [{``resolution``, ``pixels``, ``runs``,
  ``depal``, ``peer``, ``recognition``}], ``ratios``: [{``resolution``, ``reference``,
  ``time_ratio``, ``peer_time_ratio``, ``pixel_ratio``}]) and ``items`` (``resolution``,
  ``points``: [{``items``, ``runs``, ``depal``, ``peer``, ``recognition``}])
"""

from __future__ import annotations

import os
import platform
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

BENCH_FORMAT = "depal.bench/1"
STAGE_ROWS: tuple[str, ...] = ("segment", "classify", "group", "pose", "total", "wall", "cpu")
PEER_ROWS: tuple[str, ...] = ("cloud", "voxel", "floor", "cluster", "fit", "total", "wall", "cpu")


def machine_info() -> dict[str, Any]:
    """CPU count, platform and library versions of this process, and the UTC date."""
    import cv2
    import numpy as np
    import open3d as o3d
    import rerun as rr

    from framework import __version__

    nproc = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"nproc": nproc, "platform": platform.platform(), "machine": platform.machine(),
            "python": sys.version.split()[0], "numpy": np.__version__, "open3d": o3d.__version__,
            "opencv": cv2.__version__, "rerun": rr.__version__, "depal": __version__,
            "date_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"), "loadavg_1min": load_average()}


def load_average() -> float | None:
    """The 1-minute load average (other processes competing for the CPUs), where known."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def write_bench_json(path: str | Path, doc: dict[str, Any], overwrite: bool = False) -> Path:
    """Atomically write the figures (refuses an existing file unless ``overwrite``)."""
    from framework.io import write_json

    return write_json(path, doc, overwrite=overwrite)


def _cell(stats: dict[str, Any] | None) -> str:
    if not stats or stats.get("median_ms") is None:
        return f"{'-':>17}"
    return f"{stats['median_ms']:>8.1f} {stats['p95_ms']:>8.1f}"


def _rate(rec: dict[str, Any]) -> str:
    rate = rec.get("rate")
    pct = f"{100 * rate:.1f}%" if rate is not None else "-"
    return f"{pct} ({rec['recognised']} / {rec['scored']}), {rec['detections']} detections, " \
           f"{rec['false_positives']} false positives"


def _stage_table(columns: dict[str, dict[str, Any]], rows: tuple[str, ...]) -> list[str]:
    head = "  " + f"{'ms':<10}" + "".join(f"{name:>18}" for name in columns)
    sub = "  " + " " * 10 + "".join(f"{'median':>9}{'p95':>9}" for _ in columns)
    lines = [head, sub]
    keys = [r for r in rows if any(r in c for c in columns.values())]
    keys += [k for c in columns.values() for k in c if k not in keys]
    for k in dict.fromkeys(keys):
        lines.append("  " + f"{k:<10}" + "".join(f" {_cell(c.get(k))}" for c in columns.values()))
    return lines


def _sweep_lines(points: list[dict[str, Any]], label: str) -> list[str]:
    lines = [f"  {label:<12}{'depal total':>22}{'peer total':>20}   recognised depal / peer"]
    lines.append(f"  {'':<12}{'median':>13}{'p95':>9}{'median':>11}{'p95':>9}")
    for p in points:
        key = "x".join(map(str, p["resolution"])) if "resolution" in p else str(p["items"])
        d, q = p["depal"]["stages"]["total"], p["peer"]["stages"]["total"]
        rd, rq = p["recognition"]["depal"], p["recognition"]["peer"]
        lines.append(f"  {key:<12}{d['median_ms']:>13.1f}{d['p95_ms']:>9.1f}{q['median_ms']:>11.1f}"
                     f"{q['p95_ms']:>9.1f}   {rd['recognised']}/{rd['scored']} / {rq['recognised']}/{rq['scored']}")
    return lines


def format_text(doc: dict[str, Any]) -> str:
    """The human report of a benchmark's figures."""
    m, sc, pipe = doc["machine"], doc["scenes"], doc["pipeline"]
    res = ", ".join("x".join(map(str, r)) for r in sc["resolutions"])
    out = [f"depal bench  {m['date_utc']}  {m['nproc']} CPU(s), {m['platform']}, Python {m['python']}, "
           f"numpy {m['numpy']}, Open3D {m['open3d']}",
           f"config {doc['config']}; {sc['count']} scene(s) ({sc['source']}; {res}); "
           f"{doc['warmup_runs_per_scene']} untimed warm-up run per scene, then {doc['repeats']} repeat(s): "
           f"{pipe['runs_per_mode']} timed runs per mode", "",
           "pipeline (stages from Result.timing_ms; wall = Engine.run, recording: + flush and close; "
           "cpu = the process's CPU time over wall, every thread)"]
    out += _stage_table({k: v["stages"] for k, v in pipe["modes"].items()}, STAGE_ROWS)
    cores = pipe.get("cores_used", {})
    if cores:
        out.append("  cores kept busy (median cpu / median wall): "
                   + ", ".join(f"{m} {c:.2f}" for m, c in cores.items() if c is not None)
                   + f" of {m['nproc']}")
    for mode, pct in pipe["overhead_pct"].items():
        out.append(f"  overhead of {mode}: {pct:+.1f}% median wall time" if pct is not None else "")
    if "recording_file_mib" in pipe:
        out.append(f"  recording file: {pipe['recording_file_mib']:.1f} MiB per scene (median)")
    peer = doc["peer"]
    out += ["", f"peer baseline {peer['name']} (Open3D: voxel {peer['params']['voxel_m']} m, floor plane, "
                f"DBSCAN eps {peer['params']['cluster_eps_m']} m, plane + min-area rectangle per cluster), "
                f"{peer['runs']} runs"]
    out += _stage_table({"peer": peer["stages"]}, PEER_ROWS)
    if peer.get("cores_used") is not None:
        out.append(f"  cores kept busy (median cpu / median wall): {peer['cores_used']:.2f} of {m['nproc']}")
    rec = doc["recognition"]
    out += ["", "recognition (IoU of projected top-face rectangles >= 0.5)",
            f"  depal: {_rate(rec['depal'])}", f"  peer:  {_rate(rec['peer'])}"]
    ratio = doc.get("time_ratio_depal_over_peer")
    if ratio is not None:
        out.append(f"  time ratio depal / peer (median total): {ratio:.2f}")
    mem = doc["memory"]
    out += ["", "memory (MiB)",
            f"  benchmark process peak RSS: {mem['process_peak_rss_mib']:.0f}; "
            f"tracemalloc peak of one run: {mem['tracemalloc_peak_mib']:.0f} (Python/numpy only)"]
    for key in ("one_run", "large_input"):
        if key in mem:
            p = mem[key]
            out.append(f"  {key.replace('_', ' ')} {p['width']}x{p['height']} (fresh process): peak RSS "
                       f"{p['rss_peak_mib']:.0f} (+{p['run_increase_mib']:.0f} during the run; first run of "
                       f"the process: peak {p['first_run_peak_rss_mib']:.0f}, +{p['first_run_increase_mib']:.0f}), "
                       f"{p['total_ms']:.0f} ms, {p['items']} items")
    sw = doc["sweeps"]
    out += ["", f"size sweep ({sw['resolution']['layout_items']}-item layout, same field of view)"]
    out += _sweep_lines(sw["resolution"]["points"], "resolution")
    for r in sw["resolution"]["ratios"]:
        out.append(f"  {'x'.join(map(str, r['resolution']))} / {'x'.join(map(str, r['reference']))}: "
                   f"depal time x{r['time_ratio']}, peer time x{r['peer_time_ratio']}, pixels x{r['pixel_ratio']}")
    it = sw["items"]
    out += ["", f"item sweep (at {'x'.join(map(str, it['resolution']))})"]
    out += _sweep_lines(it["points"], "items")
    out.append(f"\n(benchmark took {doc['elapsed_s']:.0f} s; 1-min load average {m.get('loadavg_1min')} at the "
               f"start, {m.get('loadavg_1min_end')} at the end on {m['nproc']} CPU(s))")
    return "\n".join(line for line in out)
