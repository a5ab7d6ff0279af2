"""Classifier ``circularity``: box / product_top / noise by metric area and outline compactness.

Units: areas in square metres (from the capture's per-pixel metric area), circularity is the
dimensionless isoperimetric ratio 4 pi A / P^2 of the region's outline in pixels (1 = disc).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydantic import Field

from framework.hookspecs import hookimpl
from framework.stages import Stage, StageParams
from framework.types import Capture, Classification, Regions


def circularity(mask: np.ndarray) -> float:
    """Isoperimetric ratio ``4 pi A / P^2`` of the largest outline in a uint8 mask (0..1)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return 0.0
    c = max(contours, key=cv2.contourArea)
    perimeter = cv2.arcLength(c, True)
    area = cv2.contourArea(c)
    return float(4 * math.pi * area / perimeter**2) if perimeter > 0 else 0.0


class CircularityClassifier(Stage):
    """Labels regions box (large), product_top (small and compact) or noise (the rest)."""

    kind = "classifier"
    name = "circularity"

    class Params(StageParams):
        box_min_area_m2: float = Field(default=0.012, gt=0)
        """Regions at least this large (metric area) are boxed-item surfaces."""
        min_product_area_m2: float = Field(default=2e-4, gt=0)
        """Smaller regions are noise (a 16 mm disc has 2e-4 m^2)."""
        min_circularity: float = Field(default=0.7, gt=0, le=1)
        """Smallest isoperimetric ratio of a product top's outline (1 = disc, 0.785 = square)."""

    def emitted_labels(self) -> frozenset[str]:
        return frozenset({"box", "product_top", "noise"})

    def classify(self, capture: Capture, regions: Regions) -> Classification:
        p = self.params
        labels = []
        ratios = np.zeros(len(regions))
        for i, rid in enumerate(regions.ids):
            area = regions.area_m2[i]
            if area >= p.box_min_area_m2:
                labels.append("box")
                continue
            if area < p.min_product_area_m2:
                labels.append("noise")
                continue
            u0, v0, u1, v1 = regions.bbox[i]
            crop = (regions.labels[v0:v1 + 1, u0:u1 + 1] == rid).astype(np.uint8)
            ratios[i] = circularity(np.pad(crop, 1))
            labels.append("product_top" if ratios[i] >= p.min_circularity else "noise")
        return Classification(regions=regions, labels=tuple(labels), details={"circularity": ratios})


@hookimpl
def depal_register_stages(registry):
    registry.add(CircularityClassifier)
