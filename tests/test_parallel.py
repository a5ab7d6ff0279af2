"""framework.parallel: the helper thread gives the same results as inline, survives a fork."""

from __future__ import annotations

import multiprocessing as mp
import threading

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
