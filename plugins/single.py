"""Grouper ``single``: every region is one item (the box route of the seed paper, 3.2.3).

A boxed item shows one rigid top face, which the segmenter already delivers as one region, so
no grouping is needed: one :class:`~framework.types.Group` per region, in the order given.
Each group's info carries the region's metric area (m^2) and 3D centroid (camera frame, metres)
for inspection; the pose estimator fits the plane itself.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from framework.hookspecs import hookimpl
from framework.registry import StageRegistry
from framework.stages import GROUPER, Stage, StageParams
from framework.types import Capture, Group, Grouping, Regions


class SingleGrouper(Stage):
    """One region, one item."""

    kind = GROUPER
    name = "single"

    class Params(StageParams):
        min_area_m2: float = Field(default=0.0, ge=0.0)
        """Regions with a smaller metric top area are not turned into items (0 keeps every region)."""

    params: Params

    def group(self, capture: Capture, regions: Regions, region_ids: tuple[int, ...]) -> Grouping:
        """One group per region id whose area reaches ``min_area_m2``."""
        groups = []
        for rid in region_ids:
            i = regions.index_of[int(rid)]
            area = float(regions.area_m2[i])
            if area < self.params.min_area_m2:
                continue
            groups.append(Group(region_ids=(int(rid),),
                                info={"area_m2": area, "centroid_m": np.asarray(regions.centroid[i])}))
        return Grouping(groups=tuple(groups))


@hookimpl
def depal_register_stages(registry: StageRegistry) -> None:
    registry.add(SingleGrouper)
