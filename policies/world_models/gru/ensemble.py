"""``GRUEnsembleWorldModel``: the independently trained GRU replicas as one world model.

``train world-model`` trains three replicas with independent initialisation and data order and keeps the
best one as ``compact.safetensors``; this model keeps all of them. ``predict`` returns the members' mean,
``predict_members`` every member's prediction, so a selector that declares ``uses_members`` (the
``disagreement`` selector) can penalise candidates the replicas disagree on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rodforesight.core.policy import Frame
from rodforesight.policies.diffusion.policy import observation_frames

from .world_model import SHIPPED, GRUWorldModel

SHIPPED_REPLICAS = SHIPPED.parent


def shipped_replicas() -> tuple[str, ...]:
    """The replica checkpoints shipped beside the compact weights (``compact-replica-N.safetensors``)."""
    return tuple(str(p) for p in sorted(SHIPPED_REPLICAS.glob("compact-replica-*.safetensors")))


@dataclass(frozen=True)
class GRUEnsembleOptions:
    """``checkpoints``: the member weights (empty: the shipped replicas); ``device``; ``threads`` (0: torch's)."""

    checkpoints: tuple[str, ...] = ()
    device: str = "cpu"
    threads: int = 0

    def __post_init__(self) -> None:
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise ValueError(f"device={self.device!r}; allowed: cpu, cuda, cuda:N")
        if self.threads < 0:
            raise ValueError(f"threads={self.threads} must be >= 0")
        if self.checkpoints and len(self.checkpoints) < 2:
            raise ValueError(f"checkpoints={list(self.checkpoints)}: an ensemble needs at least 2 members")


class GRUEnsembleWorldModel:
    """Several GRU world models over the same frames: mean prediction, and every member's on request."""

    privileged = False

    def __init__(self, *, checkpoints: Sequence[str] = (), device: str = "cpu", threads: int = 0) -> None:
        paths = tuple(checkpoints) or shipped_replicas()
        if len(paths) < 2:
            raise ValueError("the GRU ensemble needs at least 2 member checkpoints; none are shipped here: pass "
                             "checkpoints=[...] (the replica-N/best.safetensors of `rodforesight train world-model`)")
        if threads:
            torch.set_num_threads(int(threads))
        self.device = torch.device(device)
        loaded = [GRUWorldModel.load(Path(p), device) for p in paths]
        self.nets = [net for net, _ in loaded]
        self.manifests = [m for _, m in loaded]
        archs = {str(sorted(n.config.architecture().items())) for n in self.nets}
        if len(archs) != 1:
            raise ValueError(f"ensemble members {list(paths)} have different architectures")
        self.config = self.nets[0].config
        self.member_paths = paths
        from rodforesight.policies.diffusion.configuration import DiffusionConfig

        self.encoder_config = DiffusionConfig.from_dict(self.config.encoder)

    def reset(self, context: dict[str, Any]) -> None:
        """Nothing episode-specific."""

    @torch.inference_mode()
    def predict_members(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Every member's geometry ``[M, k, H + 1, 5]``."""
        chunks = np.asarray(chunks, dtype=np.float32)
        if chunks.ndim != 3 or chunks.shape[1] != self.config.horizon or chunks.shape[2] != self.config.action_dim:
            raise ValueError(f"chunks of shape {chunks.shape} do not fit the world model's "
                             f"[k, {self.config.horizon}, {self.config.action_dim}]")
        frames = torch.from_numpy(observation_frames(history, self.encoder_config)).to(self.device)[None]
        c = torch.from_numpy(chunks).to(self.device)[None]
        return np.stack([net(frames, c)[0].cpu().numpy() for net in self.nets]).astype(np.float64)

    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """The members' mean geometry ``[k, H + 1, 5]``."""
        return self.predict_members(history, chunks).mean(axis=0)
