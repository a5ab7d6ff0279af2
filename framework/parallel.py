"""A second core for independent per-capture work.

OpenCV and numpy release the GIL inside their loops, so two independent computations on one
capture (e.g. luminance edges while the normals are computed) run side by side in threads.
One helper thread per process, created on first use and again after a fork (a forked child
inherits the executor but not its thread). Results are the same as running inline: callers
only ever overlap pure functions of data they do not mutate.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_pid = -1
_enabled = os.environ.get("DEPAL_THREADS", "2") != "1"


def set_enabled(enabled: bool) -> None:
    """Run background work in the helper thread (True, the default) or inline (False; also
    ``DEPAL_THREADS=1`` in the environment)."""
    global _enabled
    _enabled = bool(enabled)


def background(fn: Callable[[], T]) -> Future[T]:
    """Start ``fn()`` on the helper thread (or run it now when disabled); ``.result()`` waits
    for it and re-raises its exception."""
    global _pool, _pool_pid
    if not _enabled:
        fut: Future[T] = Future()
        try:
            fut.set_result(fn())
        except BaseException as exc:  # handed to the caller at .result(), as a thread would
            fut.set_exception(exc)
        return fut
    with _lock:
        if _pool is None or _pool_pid != os.getpid():
            _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="depal-helper")
            _pool_pid = os.getpid()
        pool = _pool
    return pool.submit(fn)
