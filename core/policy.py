"""Decision-maker interfaces: Stage 1 controllers, Stage 2 chunk policies, world models, chunk selectors.

They see a history of :class:`Frame` objects. A frame carries the observation (semantic frames,
depth, validity) and the perception estimate. Only a decision maker that declares ``privileged = True``
(the geometry expert, oracles) gets the true geometry and physics state in ``Frame.info`` and the case
(hole offset, initial pose) in its reset context; every other one gets :func:`public_frame` copies with an
empty ``info`` and :func:`public_context` (task spec, grasp lever, rod diameter), so a learned component
that tried to read the truth fails instead of silently cheating.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rodforesight.core.errors import UserError

from .geometry import radial_error, tilt_error


@dataclass
class Frame:
    """One control-time observation and its bookkeeping.

    ``observed`` is False for a control the rulebook takes no observation after (inside a Stage 2
    executed prefix): it then holds no observation and is not valid; ``info`` still has the truth.
    """

    observation: Any
    valid: bool
    estimate: np.ndarray | None = None  # g estimated from perception, if an estimator ran
    info: dict[str, Any] = field(default_factory=dict)  # privileged: true geometry etc.
    step: int = 0
    observed: bool = True


PUBLIC_CONTEXT = ("task", "lever_mm", "diameter_mm")


def is_privileged(component: Any) -> bool:
    """Whether a decision maker declares that it may read the truth (``privileged = True``)."""
    return getattr(component, "privileged", False) is True


def is_full_task(policy: Any) -> bool:
    """Whether a chunk policy drives the whole task from the initial pose as the only stage (declares
    ``full_task = True``: the one-stage baselines and their demonstrator); it then runs under the one-stage
    task (:data:`~rodforesight.core.task.ONE_STAGE_TASK`), with no Stage 1 and no hand-off."""
    return getattr(policy, "full_task", False) is True


def public_frame(frame: Frame) -> Frame:
    """The frame as a non-privileged component sees it: observation, validity, estimate, step; no ``info``."""
    return Frame(frame.observation, frame.valid, frame.estimate, {}, frame.step, frame.observed)


def public_context(context: dict[str, Any]) -> dict[str, Any]:
    """The reset context without the case: only the task spec, the grasp lever and the rod diameter."""
    return {k: context[k] for k in PUBLIC_CONTEXT if k in context}


def frames_for(component: Any, frames: Sequence[Frame]) -> list[Frame]:
    """``frames`` as ``component`` may see them (unchanged for a privileged one)."""
    return list(frames) if is_privileged(component) else [public_frame(f) for f in frames]


def context_for(component: Any, context: dict[str, Any]) -> dict[str, Any]:
    """The reset context as ``component`` may see it (unchanged for a privileged one)."""
    return dict(context) if is_privileged(component) else public_context(context)


@runtime_checkable
class Stage1Controller(Protocol):
    """Maps perception estimates to bounded motions until a stationary hand-off.

    It may declare ``privileged = True`` to receive the truth; the built-in servo does not.
    """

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
    """Predicts the distal geometry after each action of each candidate chunk.

    Non-privileged unless it declares ``privileged = True`` (an oracle model may).
    """

    def reset(self, context: dict[str, Any]) -> None:
        """Start an episode (context as for a policy)."""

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
    tilt = tilt_error(g)
    radial = radial_error(g)
    best = [i for i in range(len(g)) if tilt[i] <= tilt.min() + tol]
    rmin = min(radial[i] for i in best)
    best = [i for i in best if radial[i] <= rmin + tol]
    return int(min(best))


@runtime_checkable
class ChunkSelector(Protocol):
    """Stage 2: picks the chunk to execute from the world model's predictions (a registered ``selectors`` part).

    ``uses_members``: whether :meth:`select` also reads every member's prediction. When it is True and the
    world model is an :class:`EnsembleWorldModel`, ``select`` gets ``members`` ``[M, k, H + 1, 5]`` beside
    their mean; otherwise it is called without ``members``.
    """

    uses_members: bool

    def select(self, predicted: np.ndarray, chunks: np.ndarray, execute: int,
               members: np.ndarray | None = None) -> int:
        """Index of the chunk to execute, from ``predicted`` ``[k, H + 1, 5]`` and ``chunks`` ``[k, H, 6]``."""


@runtime_checkable
class EnsembleWorldModel(Protocol):
    """A world model of several members that offers each member's prediction (for member-aware selectors)."""

    def predict_members(self, history: list[Frame], chunks: np.ndarray) -> np.ndarray:
        """Every member's predicted geometry ``[M, k, H + 1, 5]``."""


@dataclass(frozen=True)
class PaperSelectorOptions:
    """Options of the ``paper`` selector: the tolerance within which predicted errors tie."""

    tol: float = 1e-9

    def __post_init__(self) -> None:
        if not self.tol >= 0:
            raise UserError(f"tol={self.tol!r} must be >= 0 (predicted errors within tol tie)")


class PaperSelector:
    """The paper's rule (the default ``paper`` selector): smallest tilt, then radial error, then index."""

    uses_members = False

    def __init__(self, tol: float = 1e-9) -> None:
        self.tol = float(PaperSelectorOptions(tol).tol)

    def select(self, predicted: np.ndarray, chunks: np.ndarray, execute: int) -> int:
        """:func:`select_chunk` on the geometry predicted after ``execute`` actions."""
        return select_chunk(predicted, execute, self.tol)
