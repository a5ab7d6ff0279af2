"""The helper thread only changes how fast the pipeline is, never what it finds: the default
config on synthetic table1 captures gives bit-identical items with the helper thread and inline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from framework import parallel
from framework.engine import Engine
from plugins.synth.source import SyntheticSource

DEFAULT = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"


def items_of(engine: Engine, capture) -> list[tuple]:
    return [(it.kind, tuple(it.region_ids), np.asarray(it.pose).tobytes(), np.asarray(it.size).tobytes(), it.score)
            for it in engine.run(capture).items]


@pytest.mark.parametrize("index", [0, 1])
def test_threaded_and_inline_runs_give_identical_items(index: int) -> None:
    capture = SyntheticSource(SyntheticSource.Params(scale=0.5), seed=11).generate(index).capture
    engine = Engine.from_file(DEFAULT)
    try:
        parallel.set_enabled(False)
        inline = items_of(engine, capture)
        parallel.set_enabled(True)
        threaded = items_of(engine, capture)
    finally:
        parallel.set_enabled(True)
    assert len(inline) >= 5  # a real scene: boxes and packs found
    assert threaded == inline
    assert all(np.isfinite(np.frombuffer(pose)).all() for _, _, pose, _, _ in inline)
