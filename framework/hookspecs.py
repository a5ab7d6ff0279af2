"""Every depal hook, in one place, grouped by lifecycle. Hooks are called with keyword
arguments. No hook chooses behaviour: every implementation runs (no ``firstresult``); the
config picks stage implementations by name from the registry."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:
    from framework.engine import RunContext
    from framework.registry import StageRegistry
    from framework.types import Capture, Result

PROJECT = "depal"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


# -- registration ---------------------------------------------------------------------------
@hookspec
def depal_register_stages(registry: StageRegistry) -> None:
    """Add stage classes to the registry with ``registry.add(cls)``.

    :param registry: the registry; a config then selects a class by its ``kind`` and ``name``.
    """


# -- run lifecycle (observers) ---------------------------------------------------------------
@hookspec
def depal_run_start(capture: Capture, context: RunContext) -> None:
    """A capture is about to run through the pipeline.

    :param capture: the input.
    :param context: the run: scene name and index, config and its text, seed.
    """


@hookspec
def depal_before_stage(stage: str, plugin: str, capture: Capture, context: RunContext,
                       route: str | None) -> None:
    """A stage is about to run.

    :param stage: ``segment``, ``classify``, ``group`` or ``pose``.
    :param plugin: the registry name of the plugin that runs it.
    :param capture: the input capture.
    :param context: the run.
    :param route: the classifier label this call serves (``group`` and ``pose``), else None.
    """


@hookspec
def depal_after_stage(stage: str, plugin: str, capture: Capture, context: RunContext,
                      route: str | None, output: Any, elapsed_ms: float) -> None:
    """A stage finished.

    :param stage: as in :func:`depal_before_stage`.
    :param plugin: the plugin's registry name.
    :param capture: the input capture.
    :param context: the run.
    :param route: the label served, for ``group`` and ``pose``; else None.
    :param output: ``Regions`` (segment), ``Classification`` (classify), ``Grouping`` (group)
        or a list of ``Item | PoseFailure`` (pose, one per group of the route).
    :param elapsed_ms: wall time of the stage call.
    """


@hookspec
def depal_on_stage_error(stage: str, plugin: str, capture: Capture, context: RunContext,
                         route: str | None, error: BaseException) -> None:
    """A stage raised or returned malformed output; the run stops with a ``StageError``.

    :param stage: as in :func:`depal_before_stage`.
    :param plugin: the plugin's registry name.
    :param capture: the input capture.
    :param context: the run.
    :param route: the label served, or None.
    :param error: what was raised.
    """


@hookspec
def depal_run_finish(capture: Capture, context: RunContext, result: Result) -> None:
    """A capture finished successfully.

    :param capture: the input.
    :param context: the run.
    :param result: the items in pick order, failures and timing.
    """
