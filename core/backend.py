"""The physics seam: one rod transition, behind a short abstract surface (dm_control's ``Physics``).

A backend turns a committed :class:`RodState` and a relative gripper motion into the next committed
state. States are values: ``state.copy()`` and stepping the copy never touches the original, which is
what lets matched branches start from the same committed state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rodforesight.core.errors import UserError

from .cases import InsertionCase
from .geometry import Geometry
from .materials import Material
from .task import TaskSpec


@runtime_checkable
class RodState(Protocol):
    """A committed physical state: everything the next transition needs, and nothing shared."""

    time: float

    def copy(self) -> RodState:
        """A deep, independent copy."""
        ...


@dataclass
class StepInfo:
    """What one transition did: convergence, effort, contact, the robot's limits, and why it failed if it did.

    ``limited``: the robot limit (``"force"`` or ``"torque"``, :class:`~rodforesight.core.task.RobotSpec`)
    at which the arm stopped inside this control, ``None`` when the whole motion ran; a limited step is a
    converged, normal step whose ``reason`` says where it stopped. ``executed_fraction``: the share of the
    commanded motion the grasp executed (1 unless limited; the executed motion is that fraction of the
    action). ``grasp_force_n`` / ``grasp_torque_nm``: magnitude of the force the grasp applies to the rod
    and of its moment about the band centre at the end of the control (NaN where a backend does not
    report them).
    """

    converged: bool
    substeps: int = 1
    newton_iterations: int = 0
    contact_force_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    contact_count: int = 0
    min_gap_mm: float = float("inf")
    reason: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    limited: str | None = None
    executed_fraction: float = 1.0
    grasp_force_n: float = float("nan")
    grasp_torque_nm: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        return {
            "converged": self.converged,
            "substeps": self.substeps,
            "newton_iterations": self.newton_iterations,
            "contact_force_n": [float(v) for v in self.contact_force_n],
            "contact_count": self.contact_count,
            "min_gap_mm": None if not np.isfinite(self.min_gap_mm) else float(self.min_gap_mm),
            "reason": self.reason,
            "limited": self.limited,
            "executed_fraction": float(self.executed_fraction),
            "grasp_force_n": None if not np.isfinite(self.grasp_force_n) else float(self.grasp_force_n),
            "grasp_torque_nm": None if not np.isfinite(self.grasp_torque_nm) else float(self.grasp_torque_nm),
        }


@dataclass(frozen=True)
class Capabilities:
    """What a backend honestly supports; a run that needs more gets :class:`CapabilityError`."""

    statics: bool = False
    plasticity: bool = False
    barrier_contact: bool = False
    friction: bool = False
    batch: bool = False
    exact_copy: bool = True
    force_limit: bool = False  # honours task.robot's force/torque limits (mode "limited")

    def require(self, backend: str, **needed: bool) -> None:
        """Raise if any capability asked for is missing."""
        missing = [k for k, v in needed.items() if v and not getattr(self, k)]
        if missing:
            raise CapabilityError(f"backend {backend!r} lacks {', '.join(missing)}")


class CapabilityError(RuntimeError):
    """A run asked a backend for something it does not support."""


@dataclass(frozen=True)
class StaticsProblem:
    """A cantilever: the rod clamped over [0, clamp] along +y, loaded at the free tip."""

    material: Material
    length_mm: float = 100.0
    diameter_mm: float = 4.0
    elements: int = 20
    clamp_mm: float = 10.0
    tip_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tip_moment_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    load_steps: int = 10
    gravity: bool = False

    def __post_init__(self) -> None:
        if not (0 <= self.clamp_mm < self.length_mm):
            raise UserError(f"clamp_mm={self.clamp_mm} must lie in [0, length_mm={self.length_mm})")
        if self.elements < 1 or self.load_steps < 1:
            raise UserError("elements and load_steps must be >= 1")
        for name in ("tip_force_n", "tip_moment_nm"):
            v = getattr(self, name)
            if len(v) != 3 or not all(np.isfinite(v)):
                raise UserError(f"{name}={v!r} must be three finite numbers")

    @property
    def free_length_mm(self) -> float:
        """Length beyond the clamp."""
        return self.length_mm - self.clamp_mm


@dataclass
class StaticsResult:
    """Static equilibrium of a :class:`StaticsProblem`."""

    tip_position_mm: np.ndarray
    tip_displacement_mm: np.ndarray
    tip_rotation_deg: np.ndarray  # rotation vector of the tip section, degrees
    converged: bool
    iterations: int
    wall_s: float
    centreline_mm: np.ndarray | None = None
    reason: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        return {
            "tip_position_mm": [float(v) for v in self.tip_position_mm],
            "tip_displacement_mm": [float(v) for v in self.tip_displacement_mm],
            "tip_rotation_deg": [float(v) for v in self.tip_rotation_deg],
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "wall_s": float(self.wall_s),
            "reason": self.reason,
        }


NONFINITE_ACTION = "non-finite action"


def nonfinite_action(action: Any) -> str | None:
    """The contract's reason for an action with a NaN or infinite component (``None`` for a finite one):
    ``"non-finite action [...]"``. A wrong shape is a caller error: ``ValueError``."""
    a = np.asarray(action, dtype=float)
    if a.shape != (6,):
        raise UserError(f"action must have shape (6,) [dx, dy, dz (mm), rx, ry, rz (deg)], got {a.shape}")
    return None if np.all(np.isfinite(a)) else f"{NONFINITE_ACTION} {a.tolist()}"


class RodBackend(ABC):
    """A rod simulator behind the paper's transition interface.

    ``action`` is a relative gripper motion [dx, dy, dz (mm), rx, ry, rz (deg)] in the hole frame,
    rotations about the grasp-band centre, executed over ``dt`` seconds. ``step`` never raises for a
    physical failure: it returns ``StepInfo(converged=False, reason=...)`` and the input state.

    The action contract, the same on every backend (``tests/backends/test_action_contract.py``):

    - an action of the wrong shape, or a non-positive / non-finite ``dt``, is a caller error:
      ``ValueError``;
    - an action with a NaN or infinite component is a recorded failure, never an exception:
      ``(state, StepInfo(converged=False, substeps=0, reason="non-finite action [...]"))`` with the input
      state itself returned unchanged (:func:`nonfinite_action` gives the reason);
    - bounds are the env's: :class:`~rodforesight.core.rollout.env.InsertionEnv` clips to the active
      stage's bounds and passes a non-finite action through to be recorded; a backend steps whatever
      finite action it is given, or, for a motion too large for its solver (huge, alternating extremes),
      returns a recorded failure with a reason and the input state; it never raises for one;
    - a converged step returns a finite state (no NaN or inf in the geometry); :meth:`step_batch` keeps
      the same contract per member.
    """

    name: str = "abstract"
    capabilities: Capabilities = Capabilities()

    def __init__(self, task: TaskSpec | None = None) -> None:
        self.task = task or TaskSpec()

    @abstractmethod
    def reset(self, case: InsertionCase) -> RodState:
        """The committed state at the case's initial configuration: straight, unstrained, at rest."""

    @abstractmethod
    def step(self, state: RodState, action: np.ndarray, dt: float = 0.05) -> tuple[RodState, StepInfo]:
        """One control interval from ``state``; ``state`` itself is left untouched."""

    @abstractmethod
    def geometry(self, state: RodState) -> Geometry:
        """Distal geometry and centreline in the hole frame."""

    def step_batch(
        self, states: Sequence[RodState], actions: np.ndarray, dt: float = 0.05
    ) -> list[tuple[RodState, StepInfo]]:
        """Step several independent states (e.g. the matched branches of one decision)."""
        actions = np.asarray(actions, dtype=float)
        if len(states) != len(actions):
            raise UserError(f"{len(states)} states but {len(actions)} actions")
        return [self.step(s, a, dt) for s, a in zip(states, actions, strict=True)]

    def statics(self, problem: StaticsProblem) -> StaticsResult:
        """Static equilibrium of a clamped, tip-loaded rod (capability ``statics``)."""
        raise CapabilityError(f"backend {self.name!r} lacks statics")

    def describe(self) -> dict[str, Any]:
        """Name, capabilities, the robot model in force and solver settings, written beside every run's outputs."""
        r = self.task.robot
        honoured = r.mode == "displacement" or self.capabilities.force_limit
        robot = (f"{r.mode}: force {r.force_limit_n:g} N, torque {r.torque_limit_nm:g} N·m" if r.limited
                 else "displacement: the grasp follows every commanded motion")
        if not honoured:
            robot += " (not modelled by this backend: its grasp is displacement-controlled)"
        return {"name": self.name, "capabilities": self.capabilities.__dict__, "robot": robot}
