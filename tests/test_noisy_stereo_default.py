"""The default config end to end on a capture with consumer-stereo depth noise: a 2 x 3 pack of
can lids under 15 mm of noise correlated over a few pixels is one pack of the right size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scene_builder as sb

from framework.engine import Engine

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _packs(engine: Engine, seed: int) -> list[tuple[int, tuple[float, float]]]:
    cap, _, _ = sb.lids_and_a_carton(0.015, 2.0, seed)
    result = engine.run(cap)
    return [(len(it.region_ids), (float(it.size[0]), float(it.size[1])))
            for it in result.items if it.label == "product_top"]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_default_config_finds_the_noisy_pack_whole(seed):
    packs = _packs(Engine.from_file(CONFIGS / "default.yaml"), seed)
    assert len(packs) == 1
    products, (sx, sy) = packs[0]
    assert products == 6
    np.testing.assert_allclose((sx, sy), (0.225, 0.15), atol=0.006)  # 3 x 2 products 75 mm apart


def test_without_the_noise_level_rule_the_pack_falls_apart():
    engine = Engine.from_file(CONFIGS / "ablations" / "no-noise-level.yaml")
    whole = [p for seed in range(4) for p in _packs(engine, seed) if p[0] == 6]
    # seeds 1 and 3 stay whole (3 since the ramp steps, which keep more lids apart from the floor);
    # 0 and 2 keep 4 and 5 of the 6 lids, where the default keeps all 6 on every seed
    assert len(whole) <= 2
