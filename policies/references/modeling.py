"""The Stage 2 reference policies: ``straight`` and ``mean-chunk`` (observation-free), ``noisy-expert``.

They exist to be beaten: every evaluation shows them on the same hand-offs as the learned controller,
and ``rodforesight difficulty`` uses them to show whether a task variant can tell controllers apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame
from rodforesight.core.task import Stage2Spec

from ..expert import GeometryExpert
from .configuration import MeanChunkConfig, NoisyExpertConfig, StraightConfig


class StraightPolicy:
    """Pushes straight into the hole at the axial bound; never corrects offset or tilt."""

    privileged = False

    def __init__(self, spec: Stage2Spec | None = None, **options: Any) -> None:
        self.spec = spec or Stage2Spec()
        self.config = StraightConfig(**options)

    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task's Stage 2 spec."""
        task = context.get("task")
        if task is not None:
            self.spec = task.stage2

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` identical chunks of pure axial motion ``[k, H, 6]``."""
        chunk = np.zeros((k, self.spec.horizon, 6))
        chunk[..., 1] = self.config.speed_fraction * float(self.spec.bounds.high[1])
        return chunk


class NoisyExpertPolicy:
    """The privileged geometry expert with Gaussian action noise, clipped to the Stage 2 bounds.

    Each of the ``k`` proposals gets its own noise draw from the controller's rng, so with a world
    model the proposals differ and selection has something to choose from. It is also the DART teacher
    of ``rodforesight collect --noise``: ``label_chunks`` keeps the clean expert chunk of every
    ``propose`` call of the episode, the label a demonstration sample is trained on while the perturbed
    chunk is what the physics executed.
    """

    privileged = True

    def __init__(self, spec: Stage2Spec | None = None, **options: Any) -> None:
        self.config = NoisyExpertConfig(**options)
        self.expert = GeometryExpert(spec)
        self.label_chunks: list[np.ndarray] = []

    @property
    def spec(self) -> Stage2Spec:
        """The Stage 2 spec the expert plans with."""
        return self.expert.spec

    def reset(self, context: dict[str, Any]) -> None:
        """Reset the expert for a new episode."""
        self.expert.reset(context)
        self.label_chunks = []

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """Expert chunks plus noise of ``noise`` × the bounds' half-range, clipped to the bounds."""
        chunks = self.expert.propose(history, k, rng)
        self.label_chunks.append(chunks[0].copy())
        bounds = self.spec.bounds
        half = 0.5 * (bounds.high_array - bounds.low_array)
        if not self.config.axial:
            half[1] = 0.0
        noisy = chunks + rng.normal(size=chunks.shape) * self.config.noise * half
        return np.clip(noisy, bounds.low_array, bounds.high_array)


class MeanChunkPolicy:
    """Always the mean action chunk of a demonstration set's training split: what a policy that ignores
    its observation would learn at best under a squared loss."""

    privileged = False

    def __init__(self, spec: Stage2Spec | None = None, **options: Any) -> None:
        from pathlib import Path

        from rodforesight.core.data.store import DemoStore

        self.spec = spec or Stage2Spec()
        self.config = MeanChunkConfig(**options)
        path = Path(self.config.data)
        path = path / "demos.zarr" if (path / "demos.zarr").exists() else path
        if not path.exists():
            raise UserError(f"mean-chunk.data={self.config.data!r}: no demonstration store there")
        with DemoStore.open(path) as store:
            actions = store.view(split="train").column("actions")
        if len(actions) == 0:
            raise UserError(f"mean-chunk.data={self.config.data!r} has no training samples")
        self.chunk = np.asarray(actions, dtype=float).mean(axis=0)

    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task's Stage 2 spec."""
        task = context.get("task")
        if task is not None:
            self.spec = task.stage2

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` copies of the mean chunk, clipped to the bounds."""
        chunk = np.clip(self.chunk[: self.spec.horizon], self.spec.bounds.low_array, self.spec.bounds.high_array)
        return np.repeat(chunk[None], k, axis=0)
