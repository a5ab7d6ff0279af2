"""The stage kinds the engine knows, as typed protocols, and the small base class plugins
derive from. The engine knows these interfaces and the routing; it knows no algorithm."""

from __future__ import annotations

from typing import ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict

from framework.types import Capture, Classification, Group, Grouping, Item, PoseFailure, Regions, SyntheticScene

SEGMENTER = "segmenter"
CLASSIFIER = "classifier"
GROUPER = "grouper"
POSE = "pose"
SCENE_SOURCE = "scene_source"

STAGE_KINDS: tuple[str, ...] = (SEGMENTER, CLASSIFIER, GROUPER, POSE, SCENE_SOURCE)
"""Every kind of plugin class the registry holds."""


class StageParams(BaseModel):
    """Base of every plugin's ``Params``: strict (unknown fields rejected), immutable, and each
    field documented by the docstring right under it."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class Stage:
    """Base class of stage plugins: a ``kind``, a registry ``name`` and a ``Params`` model.

    The engine builds a stage as ``cls(params, seed=seed)``; ``seed`` comes from the config so
    every random choice is reproducible.
    """

    kind: ClassVar[str]
    name: ClassVar[str]
    Params: ClassVar[type[StageParams]] = StageParams

    def __init__(self, params: StageParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else self.Params()
        self.seed = int(seed)


@runtime_checkable
class Segmenter(Protocol):
    """Splits a capture into regions, one per visible surface."""

    kind: ClassVar[str]
    name: ClassVar[str]

    def segment(self, capture: Capture) -> Regions: ...


@runtime_checkable
class Classifier(Protocol):
    """Labels every region; ``emitted_labels`` lists every label it can give, so routing can
    be checked when the config loads."""

    kind: ClassVar[str]
    name: ClassVar[str]

    def emitted_labels(self) -> frozenset[str]: ...

    def classify(self, capture: Capture, regions: Regions) -> Classification: ...


@runtime_checkable
class Grouper(Protocol):
    """Groups the regions of one label into items."""

    kind: ClassVar[str]
    name: ClassVar[str]

    def group(self, capture: Capture, regions: Regions, region_ids: tuple[int, ...]) -> Grouping: ...


@runtime_checkable
class PoseEstimator(Protocol):
    """Estimates one item's pose and size from a group, or returns a :class:`PoseFailure`."""

    kind: ClassVar[str]
    name: ClassVar[str]

    def estimate(self, capture: Capture, regions: Regions, group: Group) -> Item | PoseFailure: ...


@runtime_checkable
class SceneSource(Protocol):
    """Makes captures with exact ground truth (synthetic scenes); scene ``index`` of a source
    built with a given seed is always the same scene, whatever other indices are made."""

    kind: ClassVar[str]
    name: ClassVar[str]

    def generate(self, index: int) -> SyntheticScene: ...


PROTOCOL_OF: dict[str, type] = {
    SEGMENTER: Segmenter,
    CLASSIFIER: Classifier,
    GROUPER: Grouper,
    POSE: PoseEstimator,
    SCENE_SOURCE: SceneSource,
}
