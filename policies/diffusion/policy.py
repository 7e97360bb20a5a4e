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

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame
from rodforesight.core.task import Stage2Spec, TaskSpec
from rodforesight.sdk.frames import observation_frames

from .configuration import DiffusionConfig
from .modeling import DiffusionModel, parameter_counts

SHIPPED = Path(__file__).parent / "weights" / "compact.safetensors"


class DiffusionPolicy:
    """Stage 2 diffusion policy: K chunks of H actions from the latest side + wrist label frames."""

    privileged = False
    #: weights loaded when the ``checkpoint`` option is empty
    shipped: Path = SHIPPED

    def __init__(self, spec: Stage2Spec | None = None, *, checkpoint: str | None = None, profile: str = "compact",
                 device: str = "cpu", threads: int | None = None, seed: int = 0, traced: bool = True,
                 **config: Any) -> None:
        self.spec = spec or Stage2Spec()
        self.device = torch.device(device)
        self.traced = traced
        if threads:
            torch.set_num_threads(int(threads))
        shipped = type(self).shipped
        path = Path(checkpoint) if checkpoint else (shipped if shipped.exists() and not config else None)
        if path is not None:
            self.model, self.manifest = self.load(path, device)
        else:
            warnings.warn(f"DiffusionPolicy has no checkpoint: its proposals come from an untrained {profile!r} "
                          "network; pass checkpoint=PATH (see `rodforesight train policy`)", stacklevel=2)
            torch.manual_seed(seed)
            self.model = DiffusionModel(self.make_config(profile, **config)).to(self.device).eval()
            self.manifest = {"untrained": True, "profile": profile}
        self.config: DiffusionConfig = self.model.config
        self._check_spec()

    # ---------------------------------------------------------------- construction helpers
    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> tuple[DiffusionModel, dict[str, Any]]:
        """The network and manifest of a checkpoint (built from the manifest's config, then checked)."""
        from rodforesight.core.learning.checkpoint import CheckpointError, load_checkpoint, read_manifest

        manifest = read_manifest(path)
        try:
            cfg = DiffusionConfig.from_dict(manifest["config"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {str(path)!r} does not hold a diffusion-policy config: {exc}") from None
        model = DiffusionModel(cfg)
        load_checkpoint(path, model)
        return model.to(torch.device(device)).eval(), manifest

    @classmethod
    def make_config(cls, profile: str = "compact", **overrides: Any) -> DiffusionConfig:
        """This policy's network config for a profile (the Stage 2 policy: the profile itself)."""
        return DiffusionConfig.from_profile(profile, **overrides)

    @classmethod
    def build_trainable(cls, profile: str = "compact", **overrides: Any) -> DiffusionModel:
        """The untrained network of a profile: the training hook used by ``rodforesight train policy``."""
        cfg = cls.make_config(profile, **overrides)
        torch.manual_seed(cfg.seed)
        return DiffusionModel(cfg)

    @classmethod
    def from_model(cls, model: DiffusionModel, spec: Stage2Spec | None = None, traced: bool = True) -> DiffusionPolicy:
        """A policy around an in-memory network (tests, benchmarks, right after training)."""
        self = cls.__new__(cls)
        self.spec, self.device, self.traced = spec or Stage2Spec(), next(model.parameters()).device, traced
        self.model, self.manifest, self.config = model.eval(), {"in_memory": True}, model.config
        self._check_spec()
        return self

    def _check_spec(self) -> None:
        if self.spec.horizon != self.config.horizon or self.spec.history > self.config.history:
            raise UserError(f"the network predicts horizon={self.config.horizon} from history={self.config.history}"
                             f"; the task asks horizon={self.spec.horizon}, history={self.spec.history}")

    def parameter_counts(self) -> dict[str, int]:
        """Encoder, U-Net and total parameters."""
        return parameter_counts(self.model)

    # ---------------------------------------------------------------- ChunkPolicy
    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task's Stage 2 spec (horizon and bounds)."""
        task: TaskSpec | None = context.get("task")
        if task is not None:
            self.spec = task.stage2
            self._check_spec()

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` chunks ``[k, H, 6]`` in physical units, inside the task's Stage 2 bounds."""
        frames = torch.from_numpy(observation_frames(history, self.config)).to(self.device)
        gen = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
        noise = torch.randn((int(k), self.config.horizon, self.config.action_dim), generator=gen).to(self.device)
        chunks = self.model.sample(frames, noise, traced=self.traced).cpu().numpy().astype(np.float64)
        return np.clip(chunks, self.spec.bounds.low_array, self.spec.bounds.high_array)
