"""Stage plugins that fail on purpose, chosen by the scene (capture directory) name, for the
robustness tests: load with ``DEPAL_PLUGINS=faulty_plugins`` (tests/ on ``sys.path``).

The segmenter ``faulty_depth`` behaves as ``toy_depth`` except on scenes whose name starts with

* ``raise``: raises ValueError with a multi-line message;
* ``depal``: raises the plugin's own :class:`CaptureError`;
* ``malformed``: returns a string instead of Regions;
* ``interrupt``: raises KeyboardInterrupt (as Ctrl-C would, mid-stage).

``delay_s`` makes every scene take at least that long (for interrupting a batch from outside).
"""

from __future__ import annotations

import time

from pydantic import Field
from toy_plugins import ToyDepthSegmenter

from framework.errors import CaptureError
from framework.hookspecs import hookimpl
from framework.stages import SEGMENTER, Stage, StageParams
from framework.types import Capture, Regions


class FaultyDepthSegmenter(Stage):
    """``toy_depth`` with failures keyed by scene name (see the module docstring)."""

    kind = SEGMENTER
    name = "faulty_depth"

    class Params(StageParams):
        delay_s: float = Field(default=0.0, ge=0.0, le=10.0)
        """Sleep this long per scene before segmenting."""

    def segment(self, capture: Capture) -> Regions:
        time.sleep(self.params.delay_s)
        name = capture.name
        if name.startswith("raise"):
            raise ValueError("sensor glitch\n  second line of the message\n")
        if name.startswith("depal"):
            raise CaptureError(capture.source or name, "calibration does not match", "camera")
        if name.startswith("malformed"):
            return "not regions"  # type: ignore[return-value]
        if name.startswith("interrupt"):
            raise KeyboardInterrupt
        return ToyDepthSegmenter(seed=self.seed).segment(capture)


@hookimpl
def depal_register_stages(registry) -> None:
    registry.add(FaultyDepthSegmenter)
