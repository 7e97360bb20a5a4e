"""Decision-maker interfaces: Stage 1 controllers, Stage 2 chunk policies and world models.

They see a history of :class:`Frame` objects. A frame carries the observation (semantic frames,
depth, validity) and, for privileged decision makers only (the geometry expert, oracles), the true
geometry in ``info``; learned policies must not read ``info``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass
class Frame:
    """One control-time observation and its bookkeeping."""

    observation: Any
    valid: bool
    estimate: np.ndarray | None = None  # g estimated from perception, if an estimator ran
    info: dict[str, Any] = field(default_factory=dict)  # privileged: true geometry etc.
    step: int = 0


@runtime_checkable
class Stage1Controller(Protocol):
    """Maps perception estimates to bounded motions until a stationary hand-off."""

    def reset(self, context: dict[str, Any]) -> None:
        """Start an episode (context: task spec, grasp lever, ...)."""

    def act(self, frame: Frame) -> np.ndarray:
        """The next 6-D motion; zero while holding or settling."""

    @property
    def handed_off(self) -> bool:
        """Whether the hand-off condition has been met."""


@runtime_checkable
class ChunkPolicy(Protocol):
    """Stage 2 policy: proposes ``k`` action chunks of ``H`` steps from the observation history."""

    privileged: bool

    def reset(self, context: dict[str, Any]) -> None:
        """Start an episode."""

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """Candidate chunks ``[k, H, 6]`` in physical units, inside the Stage 2 bounds."""


@runtime_checkable
class WorldModel(Protocol):
    """Predicts the distal geometry after each action of each candidate chunk."""

    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Geometry ``[k, H + 1, 5]`` (index 0: the current geometry)."""


def policy_frames(observation: dict[str, np.ndarray], stride: int) -> np.ndarray:
    """Side and wrist label images ``[2, H, W]`` downsampled by ``stride`` (nearest: labels stay labels)."""
    return np.stack([np.asarray(observation[v], dtype=np.uint8)[::stride, ::stride] for v in ("side", "wrist")])


def select_chunk(predicted: np.ndarray, execute: int, tol: float = 1e-9) -> int:
    """The paper's selection rule after ``execute`` predicted actions.

    Smallest predicted tilt; ties (within ``tol``) by radial error; then by candidate index.
    """
    g = np.asarray(predicted)[:, execute]
    tilt = np.hypot(g[:, 3], g[:, 4])
    radial = np.hypot(g[:, 0], g[:, 1])
    best = [i for i in range(len(g)) if tilt[i] <= tilt.min() + tol]
    rmin = min(radial[i] for i in best)
    best = [i for i in best if radial[i] <= rmin + tol]
    return int(min(best))
