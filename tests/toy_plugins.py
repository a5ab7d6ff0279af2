"""Tiny but real stage plugins for testing the engine and config machinery without the method.

``toy_depth`` segments by connected components of pixels above a height threshold; ``toy_area``
labels regions big/small by metric area; ``toy_single`` makes one group per region;
``toy_centroid`` fits nothing: the pose is the region centroid with axes from the pixel spread.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field

from framework.hookspecs import hookimpl
from framework.stages import Stage, StageParams
from framework.types import Capture, Classification, Group, Grouping, Item, PoseFailure, Regions


class ToyDepthSegmenter(Stage):
    """Connected components of pixels nearer than the farthest surface by a margin."""

    kind = "segmenter"
    name = "toy_depth"

    class Params(StageParams):
        min_height_m: float = Field(default=0.05, gt=0)
        """Pixels this much nearer than the farthest depth form regions."""

    def segment(self, capture: Capture) -> Regions:
        z = capture.points[..., 2]
        far = np.nanmax(z) if capture.valid.any() else 0.0
        fg = (capture.valid & (z < far - self.params.min_height_m)).astype(np.uint8)
        _, labels = cv2.connectedComponents(fg, connectivity=4)
        return Regions.from_labels(labels, capture, debug={"edge": fg.astype(np.float32)})


class ToyAreaClassifier(Stage):
    """``big`` above an area threshold, else ``small``."""

    kind = "classifier"
    name = "toy_area"

    class Params(StageParams):
        big_area_m2: float = Field(default=0.02, gt=0)
        """Regions at least this large are labelled big."""

    def emitted_labels(self) -> frozenset[str]:
        return frozenset({"big", "small"})

    def classify(self, capture: Capture, regions: Regions) -> Classification:
        labels = tuple("big" if a >= self.params.big_area_m2 else "small" for a in regions.area_m2)
        return Classification(regions=regions, labels=labels)


class ToySingleGrouper(Stage):
    """One group per region."""

    kind = "grouper"
    name = "toy_single"

    def group(self, capture: Capture, regions: Regions, region_ids: tuple[int, ...]) -> Grouping:
        return Grouping(groups=tuple(Group(region_ids=(r,)) for r in region_ids))


class ToyCentroidPose(Stage):
    """Pose at the region centroid, +z to the camera, x along the pixel principal axis."""

    kind = "pose"
    name = "toy_centroid"

    class Params(StageParams):
        min_points: int = Field(default=10, ge=3)
        """Fewer valid points than this is a failure."""

    def estimate(self, capture: Capture, regions: Regions, group: Group) -> Item | PoseFailure:
        idx = regions.pixels_of(group.region_ids)
        pts = capture.points.reshape(-1, 3)[idx]
        if len(pts) < self.params.min_points:
            return PoseFailure(f"{len(pts)} points, fewer than min_points={self.params.min_points}",
                               region_ids=group.region_ids)
        c = pts.mean(axis=0)
        xy = pts[:, :2] - c[:2]
        evals, evecs = np.linalg.eigh(np.cov(xy.T))
        ax = np.array([*evecs[:, 1], 0.0])
        az = np.array([0.0, 0.0, -1.0])
        ay = np.cross(az, ax)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = ax, ay, az, c
        proj = xy @ evecs
        size = (float(np.ptp(proj[:, 1])) or 1e-3, float(np.ptp(proj[:, 0])) or 1e-3)
        return Item(kind="box", pose=pose, size=(max(size), min(size)), score=1.0, region_ids=group.region_ids)


@hookimpl
def depal_register_stages(registry):
    for cls in (ToyDepthSegmenter, ToyAreaClassifier, ToySingleGrouper, ToyCentroidPose):
        registry.add(cls)
