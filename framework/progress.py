"""A dependency-free progress bar on stderr for long commands (synth, eval, bench)."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], total: int | None = None, label: str = "", enabled: bool = True) -> Iterator[T]:
    """Yield ``items`` while showing ``label [n/total] rate eta``; on a terminal it redraws one
    line, elsewhere it prints at most about ten lines."""
    stream = sys.stderr
    if total is None:
        total = len(items) if hasattr(items, "__len__") else 0  # type: ignore[arg-type]
    if not enabled:
        yield from items
        return
    tty = stream.isatty()
    t0 = time.perf_counter()
    step = max(1, total // 10) if total else 10
    for n, item in enumerate(items, start=1):
        yield item
        if tty or n % step == 0 or n == total:
            dt = time.perf_counter() - t0
            rate = n / dt if dt > 0 else 0.0
            eta = (total - n) / rate if rate > 0 and total else 0.0
            msg = f"{label} [{n}/{total or '?'}] {rate:.1f}/s eta {eta:.0f}s"
            stream.write(("\r" + msg.ljust(60)) if tty else msg + "\n")
            stream.flush()
    if tty:
        stream.write("\n")
        stream.flush()
