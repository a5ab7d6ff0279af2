"""framework.parallel: the helper thread gives the same results as inline, survives a fork."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time

import pytest

import framework.parallel as par


def test_background_returns_and_raises_like_inline():
    for enabled in (True, False):
        par.set_enabled(enabled)
        try:
            assert par.background(lambda: 6 * 7).result(timeout=10) == 42
            fut = par.background(lambda: 1 / 0)
            with pytest.raises(ZeroDivisionError):
                fut.result(timeout=10)
        finally:
            par.set_enabled(True)


def test_work_runs_on_another_thread_only_when_enabled():
    main = threading.get_ident()
    assert par.background(threading.get_ident).result(timeout=10) != main
    par.set_enabled(False)
    try:
        assert par.background(threading.get_ident).result(timeout=10) == main
    finally:
        par.set_enabled(True)


def _child(queue) -> None:
    queue.put(par.background(lambda: "child ran").result(timeout=10))


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_a_forked_child_gets_its_own_helper_thread():
    par.background(lambda: None).result(timeout=10)  # the parent's thread exists before the fork
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue,))
    proc.start()
    proc.join(timeout=30)
    assert proc.exitcode == 0
    assert queue.get(timeout=5) == "child ran"


def test_shared_map_keeps_the_order_and_both_threads_take_items():
    def slow_square(x: int) -> tuple[int, int]:
        time.sleep(0.002)  # (long enough for the helper to take some items)
        return x * x, threading.get_ident()

    items = list(range(40))
    for enabled in (True, False):
        par.set_enabled(enabled)
        try:
            out = par.shared_map(slow_square, items)
            assert [v for v, _ in out] == [x * x for x in items]
            threads = {t for _, t in out}
            assert len(threads) == (2 if enabled else 1)
        finally:
            par.set_enabled(True)
    assert par.shared_map(slow_square, []) == []


def test_shared_map_raises_an_items_error_and_waits_for_a_busy_helper():
    gate = threading.Event()
    busy = par.background(lambda: gate.wait(5))  # the helper is busy: the main thread takes every item
    ran: list[int] = []

    def record(x: int) -> int:
        ran.append(x)
        if x == 3:
            gate.set()
        return x

    assert par.shared_map(record, [1, 2, 3, 4]) == [1, 2, 3, 4]
    assert busy.result(timeout=10)

    def fail(x: int) -> int:
        if x == 2:
            raise ValueError("item 2")
        return x

    with pytest.raises(ValueError, match="item 2"):
        par.shared_map(fail, [0, 1, 2, 3, 4, 5])


def test_work_started_on_the_helper_thread_runs_inline_there():
    """A helper task that uses the helper itself (a stage run inside another's background work)
    must not wait for itself."""
    outer = par.background(lambda: par.background(lambda: 6 * 7).result(timeout=5))
    assert outer.result(timeout=10) == 42
    assert par.background(lambda: par.shared_map(lambda x: x + 1, [1, 2, 3])).result(timeout=10) == [2, 3, 4]
