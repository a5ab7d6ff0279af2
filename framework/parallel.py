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
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")
A = TypeVar("A")

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_pid = -1
_enabled = os.environ.get("DEPAL_THREADS", "2") != "1"
_THREAD_PREFIX = "depal-helper"


def set_enabled(enabled: bool) -> None:
    """Run background work in the helper thread (True, the default) or inline (False; also
    ``DEPAL_THREADS=1`` in the environment)."""
    global _enabled
    _enabled = bool(enabled)


def background(fn: Callable[[], T]) -> Future[T]:
    """Start ``fn()`` on the helper thread (or run it now when disabled, or when called on the
    helper thread itself, which would otherwise wait for itself); ``.result()`` waits for it and
    re-raises its exception."""
    global _pool, _pool_pid
    if not _enabled or threading.current_thread().name.startswith(_THREAD_PREFIX):
        fut: Future[T] = Future()
        try:
            fut.set_result(fn())
        except BaseException as exc:  # handed to the caller at .result(), as a thread would
            fut.set_exception(exc)
        return fut
    with _lock:
        if _pool is None or _pool_pid != os.getpid():
            _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=_THREAD_PREFIX)
            _pool_pid = os.getpid()
        pool = _pool
    return pool.submit(fn)


def shared_map(fn: Callable[[A], T], items: Sequence[A]) -> list[T]:
    """``[fn(x) for x in items]``, with the helper thread taking items too once it is free (it may
    still be busy with work started before): both threads take the next item from one queue, so
    the main thread never waits for more than the item the helper is on. ``fn`` must be safe to
    run on two threads at once; the results are in ``items``' order, exceptions re-raised."""
    n = len(items)
    out: list[Any] = [None] * n
    errors: list[BaseException] = []
    lock = threading.Lock()
    taken = [0]

    def drain() -> None:
        while True:
            with lock:
                k = taken[0]
                if k >= n or errors:
                    return
                taken[0] = k + 1
            try:
                out[k] = fn(items[k])
            except BaseException as exc:  # handed to the caller below
                with lock:
                    errors.append(exc)
                return

    helper = background(drain) if _enabled and n > 1 else None
    drain()
    if helper is not None and not helper.cancel():  # (not started yet: nothing to wait for)
        helper.result()
    if errors:
        raise errors[0]
    return out
