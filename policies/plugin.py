"""Registers the built-in decision makers through the ``rodforesight_policies`` hook."""

from __future__ import annotations

from rodforesight.core.hookspecs import PluginSpec, hookimpl

POLICIES: list[PluginSpec] = []


@hookimpl
def rodforesight_policies() -> list[PluginSpec]:
    """Stage 1 controllers and Stage 2 chunk policies shipped with RodForesight."""
    return list(POLICIES)
