"""Hook specifications: how a plugin tells RodForesight what it provides.

A plugin is any module, found through an entry point of one of the groups ``rodforesight.backends``,
``rodforesight.policies``, ``rodforesight.world_models`` or ``rodforesight.perception``, that
implements one or more of these hooks. Hooks return :class:`PluginSpec` lists naming an import
target, so the heavy implementation is imported only when a configuration selects it. Built-ins
register through exactly these hooks.
"""

from __future__ import annotations

from dataclasses import dataclass

import pluggy

PROJECT = "rodforesight"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@dataclass(frozen=True)
class PluginSpec:
    """One registered implementation: a name, a lazily imported ``module:attribute``, a summary."""

    name: str
    target: str
    summary: str = ""

    def __post_init__(self) -> None:
        if not self.name or ":" not in self.target:
            raise ValueError(f"PluginSpec needs a name and a 'module:attribute' target, got {self!r}")


@hookspec
def rodforesight_backends() -> list[PluginSpec]:
    """Return the rod physics backends (:class:`~rodforesight.core.backend.RodBackend` factories)."""


@hookspec
def rodforesight_policies() -> list[PluginSpec]:
    """Return the decision makers: Stage 1 controllers and Stage 2 action-chunk policies."""


@hookspec
def rodforesight_world_models() -> list[PluginSpec]:
    """Return action-conditioned world models that predict geometry for candidate chunks."""


@hookspec
def rodforesight_perception() -> list[PluginSpec]:
    """Return perception parts: renderers, segmenters and geometry estimators."""
