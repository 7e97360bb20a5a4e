"""Registers the built-in world models through the ``rodforesight_world_models`` hook."""

from __future__ import annotations

from rodforesight.core.hookspecs import PluginSpec, hookimpl

WORLD_MODELS: list[PluginSpec] = []


@hookimpl
def rodforesight_world_models() -> list[PluginSpec]:
    """Action-conditioned world models shipped with RodForesight."""
    return list(WORLD_MODELS)
