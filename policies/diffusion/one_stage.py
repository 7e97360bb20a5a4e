"""``OneStageDiffusionPolicy``: the paper's one-stage (direct) diffusion baseline.

The same network and decision path as the Stage 2 policy, trained on the full-task demonstrations
(``rodforesight collect --full-task``) and run as the only stage from the case's initial pose, under the
one-stage task (:data:`~rodforesight.core.task.ONE_STAGE_TASK`): actions are normalised by that task's box
(±1 mm transverse, [0, 1] mm axial, ±1°) instead of the Stage 2 box, and training draws samples balanced
over the phase strata (:func:`~rodforesight.core.learning.datasets.phase_balanced_weights`), as the paper
trains its direct baselines. It declares ``full_task = True``, so paired runs and collections start it from
the initial pose; a task whose Stage 2 box is not the one the network was trained for is refused.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.task import ONE_STAGE_BOUNDS

from .configuration import DiffusionConfig
from .modeling import DiffusionModel
from .policy import DiffusionPolicy

SHIPPED_ONE_STAGE = Path(__file__).parent / "weights" / "one-stage-compact.safetensors"


class PhaseSampledDiffusionModel(DiffusionModel):
    """The diffusion network, trained with samples drawn balanced over the phase strata."""

    sampling = "balanced over phase"

    def sample_weights(self, view: Any) -> np.ndarray:
        """Per-sample weights of a demonstration-store view (each phase the same total weight)."""
        from rodforesight.core.learning.datasets import phase_balanced_weights

        return phase_balanced_weights(view.column("phase"))


class OneStageDiffusionPolicy(DiffusionPolicy):
    """One-stage diffusion baseline: the whole task from the initial pose, on semantic frames alone."""

    full_task = True
    shipped = SHIPPED_ONE_STAGE
    network = PhaseSampledDiffusionModel
    label = "one-stage diffusion-policy"

    @classmethod
    def make_config(cls, profile: str = "compact", **overrides: Any) -> DiffusionConfig:
        """The profile with the one-stage box as its action normalisation; it keeps the profile's name
        unless ``overrides`` change the architecture further."""
        low, high = ONE_STAGE_BOUNDS.low, ONE_STAGE_BOUNDS.high
        base = DiffusionConfig.from_profile(profile, action_low=low, action_high=high)
        cfg = DiffusionConfig.from_profile(profile, **{"action_low": low, "action_high": high, **overrides})
        return replace(cfg, profile=profile) if cfg.architecture() == base.architecture() else cfg
