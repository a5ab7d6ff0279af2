"""Helpers shared by subcommands: config resolution and the human item table."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from framework.types import Result

PACKAGE_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = PACKAGE_ROOT / "configs" / "default.yaml"


def resolve_config(path: str | None) -> Path:
    """The config to use: the given file, else the shipped ``configs/default.yaml``."""
    return Path(path) if path else DEFAULT_CONFIG


def item_table(result: Result, frame_from_camera: np.ndarray | None = None) -> str:
    """A short human table of a result: order, kind, size in mm, position in m, score.

    Positions are in the camera frame, or in another frame when ``frame_from_camera`` (4x4) is
    given (e.g. the cell's pallet frame)."""
    frame = "camera" if frame_from_camera is None else "pallet"
    lines = [f"{result.scene}: {len(result.items)} item(s), {result.timing_ms.get('total', 0):.0f} ms"]
    if result.items:
        lines.append(f"  {'#':>2}  {'kind':<11} {'size mm':<16} {'x, y, z m (' + frame + ')':<22} score")
    for i, it in enumerate(result.items):
        size = "x".join(f"{s * 1000:.0f}" for s in it.size)
        c = np.asarray(it.center, dtype=np.float64)
        if frame_from_camera is not None:
            c = frame_from_camera[:3, :3] @ c + frame_from_camera[:3, 3]
        lines.append(f"  {i:>2}  {it.kind:<11} {size:<16} {c[0]:+.3f}, {c[1]:+.3f}, {c[2]:.3f}  {it.score:.2f}")
    for f in result.failures:
        lines.append(f"  --  failed ({f.label}, regions {list(f.region_ids)[:6]}): {f.reason}")
    return "\n".join(lines)
