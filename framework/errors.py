"""Error types a user can meet. Every one carries a message that names the file, field or
config path at fault; the CLI prints it on one line and exits with code 2."""

from __future__ import annotations

from pathlib import Path


def one_line(text: str) -> str:
    """``text`` with its lines joined by spaces (a plugin's or library's multi-line message)."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def short_repr(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, so an error message stays one short line."""
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        text = f"<{type(value).__name__} too long to print>"
    return one_line(text if len(text) <= limit else text[:limit - 3] + "...")


class DepalError(Exception):
    """Base of every error depal reports to a user (bad input, bad config, broken plugin)."""


class CaptureError(DepalError):
    """A capture, ground-truth or result file is missing or does not follow FORMATS.md."""

    def __init__(self, path: str | Path, message: str, field: str | None = None) -> None:
        self.path = str(path)
        self.field = field
        self.detail = one_line(message)
        where = f"{self.path}: {field}: " if field else f"{self.path}: "
        super().__init__(where + self.detail)

    def __reduce__(self) -> tuple:  # picklable (multiprocessing hands errors back to the parent)
        return type(self), (self.path, self.detail, self.field)


class ConfigError(DepalError):
    """A config file is invalid; the message gives the file and the dotted path."""

    def __init__(self, message: str, path: str | Path | None = None, location: str | None = None) -> None:
        self.path = str(path) if path is not None else None
        self.location = location
        self.detail = one_line(message)
        prefix = ""
        if self.path:
            prefix += f"{self.path}: "
        if location:
            prefix += f"{location}: "
        super().__init__(prefix + self.detail)

    def __reduce__(self) -> tuple:
        return type(self), (self.detail, self.path, self.location)


class PluginError(DepalError):
    """A plugin could not be loaded or registered."""


class UnknownPluginError(PluginError):
    """A config names a stage plugin that no loaded plugin registered."""


class DuplicatePluginError(PluginError):
    """Two plugins registered a stage class under the same kind and name."""


class StageError(DepalError):
    """A stage plugin raised or returned malformed output while processing a capture."""

    def __init__(self, stage: str, plugin: str, scene: str, message: str) -> None:
        self.stage = stage
        self.plugin = plugin
        self.scene = scene
        self.detail = one_line(message)
        super().__init__(f"scene {scene}: stage {stage} (plugin {plugin!r}) failed: {self.detail}")

    def __reduce__(self) -> tuple:
        return type(self), (self.stage, self.plugin, self.scene, self.detail)


class OutputExistsError(DepalError):
    """An output file exists and --overwrite was not given."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        super().__init__(f"{self.path}: exists; pass --overwrite to replace it")

    def __reduce__(self) -> tuple:
        return type(self), (self.path,)
