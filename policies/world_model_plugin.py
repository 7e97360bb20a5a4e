"""Registers the built-in world models through the ``rodforesight_world_models`` hook."""

from __future__ import annotations

from rodforesight.core.hookspecs import PluginSpec, hookimpl

WORLD_MODELS: list[PluginSpec] = [
    PluginSpec("static", "rodforesight.policies.world_models.references:StaticWorldModel",
               "reference: nothing changes (the latest perception estimate repeated)",
               options="rodforesight.policies.options:StaticWorldModelOptions", role="world_model"),
    PluginSpec("rigid-lever", "rodforesight.policies.world_models.references:RigidLeverWorldModel",
               "reference: rigid-rod kinematics about the grasp centre from the perception estimate",
               options="rodforesight.policies.options:RigidLeverOptions", role="world_model"),
    PluginSpec("gru", "rodforesight.policies.world_models.gru.world_model:GRUWorldModel",
               "the paper's GRU world model on semantic frames (option checkpoint)",
               options="rodforesight.policies.world_models.gru.configuration:GRUWorldModelOptions",
               role="world_model"),
    PluginSpec("anchored", "rodforesight.policies.world_models.anchored.world_model:AnchoredWorldModel",
               "rigid-rod kinematics from the perception estimate plus a learned residual (option checkpoint)",
               options="rodforesight.policies.world_models.anchored.configuration:AnchoredWorldModelOptions",
               role="world_model"),
    PluginSpec("gru-ensemble", "rodforesight.policies.world_models.gru.ensemble:GRUEnsembleWorldModel",
               "the GRU replicas as one model: mean prediction, members for the disagreement selector",
               options="rodforesight.policies.world_models.gru.ensemble:GRUEnsembleOptions", role="world_model"),
]


@hookimpl
def rodforesight_world_models() -> list[PluginSpec]:
    """Action-conditioned world models shipped with RodForesight."""
    return list(WORLD_MODELS)
