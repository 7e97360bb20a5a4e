"""Registers the built-in decision makers through the ``rodforesight_policies`` hook."""

from __future__ import annotations

from rodforesight.core.hookspecs import PluginSpec, hookimpl

POLICIES: list[PluginSpec] = [
    PluginSpec("servo", "rodforesight.policies.servo:Stage1Servo",
               "Stage 1 bounded visual servo on perception estimates (paper Sec. Stage 1)",
               options="rodforesight.policies.options:ServoOptions", role="stage1"),
    PluginSpec("expert", "rodforesight.policies.expert:GeometryExpert",
               "Stage 2 privileged geometry expert (demonstrations, reference Stage 2)",
               options="rodforesight.policies.expert:ExpertConfig", role="stage2"),
    PluginSpec("straight", "rodforesight.policies.references.modeling:StraightPolicy",
               "Stage 2 reference: pushes straight in at the axial bound, nothing else",
               options="rodforesight.policies.references.configuration:StraightConfig", role="stage2"),
    PluginSpec("noisy-expert", "rodforesight.policies.references.modeling:NoisyExpertPolicy",
               "Stage 2 reference: the privileged expert with Gaussian action noise (option noise)",
               options="rodforesight.policies.references.configuration:NoisyExpertConfig", role="stage2"),
    PluginSpec("mean-chunk", "rodforesight.policies.references.modeling:MeanChunkPolicy",
               "Stage 2 reference: the mean training chunk of a demonstration set (option data)",
               options="rodforesight.policies.references.configuration:MeanChunkConfig", role="stage2"),
    PluginSpec("diffusion", "rodforesight.policies.diffusion.policy:DiffusionPolicy",
               "Stage 2 diffusion policy on semantic frames (paper Sec. Stage 2; option checkpoint)",
               options="rodforesight.policies.diffusion.configuration:DiffusionPolicyOptions", role="stage2"),
    PluginSpec("diffusion-one-stage", "rodforesight.policies.diffusion.one_stage:OneStageDiffusionPolicy",
               "one-stage diffusion baseline: the whole task from the initial pose (full-task data; option checkpoint)",
               options="rodforesight.policies.diffusion.configuration:DiffusionPolicyOptions", role="stage2"),
    PluginSpec("full-task-expert", "rodforesight.policies.full_task_expert:FullTaskExpert",
               "privileged one-stage expert from the initial pose all the way in (full-task demonstrations)",
               options="rodforesight.policies.expert:ExpertConfig", role="stage2"),
]


@hookimpl
def rodforesight_policies() -> list[PluginSpec]:
    """Stage 1 controllers and Stage 2 chunk policies shipped with RodForesight."""
    return list(POLICIES)
