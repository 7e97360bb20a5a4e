"""``DiffusionPolicy``: the Stage 2 ``ChunkPolicy`` over the diffusion network.

Reads only ``frame.observation`` (the side and wrist label images, downsampled to the network's 64 px
with :func:`~rodforesight.sdk.observation_frames` when the camera renders more), never ``frame.info``.
The DDIM start noise is drawn from a torch generator seeded from the rng the controller passes, so the
same history and rng state give the same proposals. Weights come from the ``checkpoint`` option (a
``.safetensors`` file with its JSON manifest, as written by ``rodforesight train policy``).

The class is also the policy's training hook for ``rodforesight train policy``:
:meth:`DiffusionPolicy.build_trainable` returns the network for a profile, so the generic trainer in
``core/learning`` never imports this package.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame
from rodforesight.core.task import Stage2Spec
from rodforesight.sdk.learned import LearnedPolicy

from .configuration import DiffusionConfig
from .modeling import DiffusionModel, parameter_counts


class DiffusionPolicy(LearnedPolicy):
    """Stage 2 diffusion policy: K chunks of H actions from the latest side + wrist label frames."""

    network = DiffusionModel
    config_class = DiffusionConfig
    label = "diffusion-policy"

    def __init__(self, spec: Stage2Spec | None = None, *, traced: bool = True, **options: Any) -> None:
        self.traced = traced
        super().__init__(spec, **options)

    @classmethod
    def frame_settings(cls, config: DiffusionConfig) -> DiffusionConfig:
        """The network's own config: its encoder settings are fields of it."""
        return config

    @classmethod
    def from_model(cls, model: DiffusionModel, spec: Stage2Spec | None = None, traced: bool = True) -> DiffusionPolicy:
        """A policy around an in-memory network (tests, benchmarks, right after training)."""
        self = super().from_model(model, spec)
        self.traced = traced
        return self

    def check_spec(self) -> None:
        """Refuse a task whose action box or horizon is not the network's, or whose history it does not see."""
        super().check_spec()
        if self.spec.history > self.config.history:
            raise UserError(f"the network sees history={self.config.history}; the task asks {self.spec.history}")

    def parameter_counts(self) -> dict[str, int]:
        """Encoder, U-Net and total parameters."""
        return parameter_counts(self.net)

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` chunks ``[k, H, 6]`` in physical units, inside the task's Stage 2 bounds."""
        gen = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
        noise = torch.randn((int(k), self.config.horizon, self.config.action_dim), generator=gen).to(self.device)
        return self.clip(self.net.sample(self.frames(history), noise, traced=self.traced).cpu().numpy())
