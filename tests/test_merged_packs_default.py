"""The default config does not offer packs pressed together as one oversized pack: a row of four
2 x 3 can packs touching with no gap (one 2 x 12 lattice, 0.79 m) is a failure with its reason,
while a lone 2 x 3 pack beside it is offered; the ablation overlay offers the row as one item."""

from __future__ import annotations

from pathlib import Path

import pytest
import scene_builder as sb

from framework.engine import Engine

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
CAN_S = 0.066


@pytest.fixture(scope="module")
def capture():
    row = sb.pack(-0.15, -0.1, 2, 12, CAN_S, 0.02, 0.30)  # four 2 x 3 packs with no gap between them
    lone = sb.pack(0.0, 0.2, 2, 3, CAN_S, 0.02, 0.30)
    return sb.render(sb.Scene(discs=row + lone), sb.camera(640, 512, fx=1000.0))


def test_the_default_config_refuses_the_merged_row_and_offers_the_lone_pack(capture):
    result = Engine.from_file(CONFIGS / "default.yaml").run(capture)
    assert [(it.kind, len(it.region_ids)) for it in result.items] == [("shrink_wrap", 6)]
    assert result.items[0].size == pytest.approx((3 * CAN_S, 2 * CAN_S), abs=0.004)
    merged = [f for f in result.failures if f.reason.startswith("merged packs?")]
    assert len(merged) == 1 and len(merged[0].region_ids) == 24
    reason = merged[0].reason
    assert "0.79" in reason and "24 products" in reason and "max_pack_side_m 0.7" in reason


def test_without_the_limit_the_row_is_offered_as_one_pack(capture):
    result = Engine.from_file(CONFIGS / "ablations" / "no-pack-size-limit.yaml").run(capture)
    sizes = sorted((len(it.region_ids), round(max(it.size), 2)) for it in result.items)
    assert sizes == [(6, 0.2), (24, 0.79)]
    assert not [f for f in result.failures if f.reason.startswith("merged packs?")]
