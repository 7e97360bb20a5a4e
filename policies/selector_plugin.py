"""Registers the built-in Stage 2 chunk selectors through the ``rodforesight_selectors`` hook."""

from __future__ import annotations

from rodforesight.core.hookspecs import PluginSpec, hookimpl

SELECTORS: list[PluginSpec] = [
    PluginSpec("paper", "rodforesight.core.policy:PaperSelector",
               "the paper's rule: smallest predicted tilt, then radial error, then candidate index",
               options="rodforesight.core.policy:PaperSelectorOptions", role="selector"),
    PluginSpec("disagreement", "rodforesight.policies.selectors:DisagreementSelector",
               "the paper's rule on mean + kappa * std of a world-model ensemble's predictions",
               options="rodforesight.policies.selectors:DisagreementSelectorOptions", role="selector"),
    PluginSpec("margin", "rodforesight.policies.selectors:MarginSelector",
               "the first proposal unless the paper's choice is predicted better by a margin (tilt, radial)",
               options="rodforesight.policies.selectors:MarginSelectorOptions", role="selector"),
]


@hookimpl
def rodforesight_selectors() -> list[PluginSpec]:
    """Chunk selectors shipped with RodForesight."""
    return list(SELECTORS)
