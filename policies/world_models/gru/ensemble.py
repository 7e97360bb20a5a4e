"""``GRUEnsembleWorldModel``: the independently trained GRU replicas as one world model.

``train world-model`` trains three replicas with independent initialisation and data order and keeps the
best one as ``compact.safetensors``; this model keeps all of them. ``predict`` returns the members' mean,
``predict_members`` every member's prediction (an ``EnsembleWorldModel``), so a selector that declares
``uses_members`` (the ``disagreement`` selector) can penalise candidates the replicas disagree on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame
from rodforesight.sdk.options import check_device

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
        check_device(self.device, self.threads)
        if self.checkpoints and len(self.checkpoints) < 2:
            raise UserError(f"checkpoints={list(self.checkpoints)}: an ensemble needs at least 2 members")


class GRUEnsembleWorldModel:
    """Several GRU world models over the same frames: mean prediction, and every member's on request."""

    privileged = False

    def __init__(self, *, checkpoints: Sequence[str] = (), device: str = "cpu", threads: int = 0) -> None:
        paths = tuple(checkpoints) or shipped_replicas()
        if len(paths) < 2:
            raise UserError("the GRU ensemble needs at least 2 member checkpoints; none are shipped here: pass "
                             "checkpoints=[...] (the replica-N/best.safetensors of `rodforesight train world-model`)")
        self.members = [GRUWorldModel(checkpoint=str(Path(p)), device=device, threads=threads) for p in paths]
        archs = {str(sorted(m.config.architecture().items())) for m in self.members}
        if len(archs) != 1:
            raise UserError(f"ensemble members {list(paths)} have different architectures")
        self.config = self.members[0].config
        self.member_paths = paths

    @staticmethod
    def weight_files(options: dict[str, Any]) -> tuple[str, ...]:
        """The member checkpoints an ensemble built with ``options`` loads (the shipped replicas by default)."""
        return tuple(options.get("checkpoints") or ()) or shipped_replicas()

    def reset(self, context: dict[str, Any]) -> None:
        """Nothing episode-specific."""

    def predict_members(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Every member's geometry ``[M, k, H + 1, 5]`` (each member checks the chunks' shape)."""
        return np.stack([m.predict(history, chunks) for m in self.members])

    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """The members' mean geometry ``[k, H + 1, 5]``."""
        return self.predict_members(history, chunks).mean(axis=0)
