"""framework.memory: malloc keeps freed image buffers (glibc), opt-out by environment."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from framework.memory import retain_freed_memory

CHECK = "from framework.memory import retain_freed_memory as r; print(r(), r())"


def _run(env_value: str | None) -> str:
    env = dict(os.environ)
    env.pop("DEPAL_RETAIN_MEMORY", None)
    if env_value is not None:
        env["DEPAL_RETAIN_MEMORY"] = env_value
    return subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True,
                          check=True, timeout=60).stdout.split()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc")
def test_applied_once_on_glibc_and_off_by_environment():
    on = _run(None)
    assert on[0] == on[1]  # idempotent
    libc = os.confstr("CS_GNU_LIBC_VERSION") if hasattr(os, "confstr") else None
    if libc and libc.startswith("glibc"):
        assert on == ["True", "True"]
    assert _run("0") == ["False", "False"]


def test_returns_a_bool():
    assert isinstance(retain_freed_memory(), bool)
