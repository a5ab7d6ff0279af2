"""Stage classes by (kind, name). Plugins fill it through the ``depal_register_stages`` hook;
configs pick from it by name."""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from framework.errors import DuplicatePluginError, PluginError, UnknownPluginError
from framework.stages import STAGE_KINDS, StageParams


@dataclass(frozen=True)
class RegisteredStage:
    """A registered class and where it came from (module, and distribution when known)."""

    kind: str
    name: str
    cls: type
    module: str
    distribution: str | None = None


def did_you_mean(word: str, choices: list[str] | tuple[str, ...]) -> str:
    """`` (did you mean 'x'?)`` for the closest choice, or an empty string."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class StageRegistry:
    """Holds every stage class the loaded plugins registered."""

    def __init__(self) -> None:
        self._stages: dict[tuple[str, str], RegisteredStage] = {}
        self.current_distribution: str | None = None

    def add(self, cls: type) -> None:
        """Register a stage class; it must define ``kind``, ``name`` and a ``Params`` model."""
        kind = getattr(cls, "kind", None)
        name = getattr(cls, "name", None)
        module = getattr(cls, "__module__", "?")
        if kind not in STAGE_KINDS:
            raise PluginError(f"{module}.{cls.__name__}: kind {kind!r} is not one of {', '.join(STAGE_KINDS)}")
        if not isinstance(name, str) or not name:
            raise PluginError(f"{module}.{cls.__name__}: needs a non-empty string 'name'")
        params = getattr(cls, "Params", None)
        if not (isinstance(params, type) and issubclass(params, StageParams)):
            raise PluginError(f"{module}.{cls.__name__}: 'Params' must subclass framework.stages.StageParams")
        key = (kind, name)
        if key in self._stages:
            other = self._stages[key]
            raise DuplicatePluginError(
                f"{kind} plugin {name!r} is registered twice: by {other.module}.{other.cls.__name__} "
                f"and by {module}.{cls.__name__}")
        self._stages[key] = RegisteredStage(kind, name, cls, module, self.current_distribution)

    def get(self, kind: str, name: str) -> RegisteredStage:
        """The registered stage, or ``UnknownPluginError`` listing what exists."""
        try:
            return self._stages[(kind, name)]
        except KeyError:
            names = self.names(kind)
            listing = ", ".join(names) if names else "none"
            raise UnknownPluginError(
                f"unknown {kind} plugin {name!r}{did_you_mean(name, names)}; available: {listing} "
                "(an external plugin may not be installed)") from None

    def names(self, kind: str) -> list[str]:
        """Registered names of one kind, sorted."""
        return sorted(n for (k, n) in self._stages if k == kind)

    def all(self) -> list[RegisteredStage]:
        """Every registration, sorted by kind then name."""
        order = {k: i for i, k in enumerate(STAGE_KINDS)}
        return sorted(self._stages.values(), key=lambda r: (order[r.kind], r.name))

    def __contains__(self, key: tuple[str, str]) -> bool:
        return key in self._stages
