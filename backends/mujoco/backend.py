"""The MuJoCo rod backend: quasi-static insertion of a discrete elastic rod into a box-built blind hole.

Model: MuJoCo >= 4 ``flexcomp dim=1`` rod (discrete elastic rod: bending + twist from ``young`` and
``poisson``, stretching held by an edge equality), ``integrator="discrete"``. The grasp band's vertices
are pinned to a massive, gravity-compensated gripper body on a free joint whose pose and velocity are
prescribed before every substep (linear interpolation across the control interval).
Contact: MuJoCo's soft constraints (solref/solimp on both rod and holder), elliptic Coulomb cone with the
task's dynamic friction coefficient (MuJoCo has a single coefficient). No plasticity, no barrier.
A flat (or chamfered) rod end, the task's default, is a rigid end body over the last rod diameter held
on the flex's last edge by two connects (:class:`.mjcf.EndBody`); a hemispherical end is the flex's own.
On ``mujoco < 4`` the legacy cable plugin builds the same rod (see :mod:`.legacy`), chosen in
:func:`.model.build_model` alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from rodforesight.core.backend import (
    Capabilities,
    RodBackend,
    StaticsProblem,
    StaticsResult,
    StepInfo,
    nonfinite_action,
)
from rodforesight.core.cases import InsertionCase
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import Geometry, g_from_tip, peak_bending_strain, straight_pose
from rodforesight.core.physics.limit import control_motion, limit_reason
from rodforesight.core.task import TaskSpec

from .gripper import GripperPose, check_action, quat_from_matrix
from .model import BuiltModel, ModelKey, build_model
from .reaction import grasp_wrench, rod_contacts


@dataclass(frozen=True)
class MujocoOptions:
    """Solver settings of the MuJoCo backend (validated; errors name the field)."""

    timestep: float = 2e-4
    solref_timeconst: float = 4e-4
    solimp: tuple[float, float, float] = (0.99, 0.9999, 1e-4)
    friction: str = "dynamic"  # which task coefficient MuJoCo's single Coulomb coefficient takes
    max_penetration_mm: float = 0.5
    max_speed_mps: float = 5.0
    bore_segments: int = 24
    statics_tolerance: float = 1e-10  # max |qvel| (m/s) at which a static solve counts as settled
    statics_max_steps: int = 40000
    end_solref: float = 2e-4  # s, time constant of the two connects that hold a flat end on the last edge
    limit_pieces: int = 5  # shares of a control after which a force-limited robot's reaction is checked
    require: tuple[str, ...] = ()  # capabilities the run needs; a missing one raises CapabilityError

    def __post_init__(self) -> None:
        known = {f.name for f in fields(Capabilities)}
        for cap in self.require:
            if cap not in known:
                raise UserError(f"mujoco.require has {cap!r}; allowed: {', '.join(sorted(known))}")
        if not (0 < self.timestep <= 5e-3):
            raise UserError(f"mujoco.timestep={self.timestep!r} must lie in (0, 5e-3] s")
        if self.solref_timeconst < 2 * self.timestep:
            raise UserError(
                f"mujoco.solref_timeconst={self.solref_timeconst!r} must be >= 2 × timestep={self.timestep}"
            )
        if self.friction not in ("dynamic", "static"):
            raise UserError(f"mujoco.friction={self.friction!r} is not allowed; allowed: dynamic, static")
        if isinstance(self.limit_pieces, bool) or not (isinstance(self.limit_pieces, int) and self.limit_pieces >= 1):
            raise UserError(f"mujoco.limit_pieces={self.limit_pieces!r} must be an integer >= 1")
        if not self.end_solref > 0:
            raise UserError(f"mujoco.end_solref={self.end_solref!r} must be > 0")
        if self.max_penetration_mm <= 0 or self.max_speed_mps <= 0:
            raise UserError("mujoco.max_penetration_mm and max_speed_mps must be > 0")
        if len(self.solimp) != 3:
            raise UserError(f"mujoco.solimp={self.solimp!r} must have three values")

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> MujocoOptions:
        """Build from a backend options table; unknown keys are an error listing the allowed ones."""
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise UserError(f"unknown mujoco option {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        opts = dict(options)
        if "require" in opts:
            opts["require"] = tuple(str(v) for v in opts["require"])
        if "solimp" in opts:
            opts["solimp"] = tuple(float(v) for v in opts["solimp"])
        return cls(**opts)


@dataclass
class MujocoState:
    """A committed MuJoCo state: the full physics vector (incl. mjSTATE_PLASTIC) plus the gripper pose."""

    time: float
    key: ModelKey
    physics: np.ndarray
    gripper: GripperPose
    meta: dict[str, Any] = field(default_factory=dict)
    grasp_force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N the grasp applies, last step
    grasp_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N·m about the band centre
    # the last step's contacts: holder forces on the rod (N), points and distances (m)
    contacts: tuple[np.ndarray, np.ndarray, np.ndarray] = field(
        default_factory=lambda: (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    )

    def copy(self) -> MujocoState:
        """Deep, independent copy."""
        return MujocoState(
            self.time,
            self.key,
            self.physics.copy(),
            GripperPose(self.gripper.position_mm.copy(), self.gripper.rotation.copy()),
            dict(self.meta),
            self.grasp_force.copy(),
            self.grasp_torque.copy(),
            tuple(c.copy() for c in self.contacts),
        )


@dataclass
class _Piece:
    """The end of a run of time steps inside a control: state vector, the largest penetration on the way
    (mm), the last step's contacts (forces on the rod, points, distances; SI) and the grasp wrench."""

    physics: np.ndarray
    max_penetration_mm: float
    forces: np.ndarray
    points: np.ndarray
    distances: np.ndarray
    grasp_force: np.ndarray
    grasp_torque: np.ndarray


class MujocoBackend(RodBackend):
    """Rod insertion in MuJoCo (see module docstring for the model and its limits)."""

    name = "mujoco"
    MODEL_CACHE = 16  # compiled scenes kept; older ones are rebuilt on demand
    capabilities = Capabilities(
        statics=True, plasticity=False, barrier_contact=False, friction=True, batch=False, exact_copy=True,
        force_limit=True,
    )

    def __init__(self, task: TaskSpec | None = None, **options: Any) -> None:
        super().__init__(task)
        self.options = MujocoOptions.from_options(options)
        self.capabilities.require(self.name, **{k: True for k in self.options.require})
        _install_warning_hook()
        self._models: dict[ModelKey, BuiltModel] = {}

    # -- model cache -------------------------------------------------------------------------------
    def _built(self, key: ModelKey) -> BuiltModel:
        if key not in self._models:
            if len(self._models) >= self.MODEL_CACHE:
                self._models.pop(next(iter(self._models)))
            self._models[key] = build_model(self.task, key, self.options)
        return self._models[key]

    def _key(self, case: InsertionCase) -> ModelKey:
        return ModelKey(case.material, float(case.diameter_mm), int(case.grasp))

    # -- RodBackend --------------------------------------------------------------------------------
    def reset(self, case: InsertionCase) -> MujocoState:
        """Straight rod at the case's initial distal geometry, at rest, gripper at the band centre."""
        import mujoco

        key = self._key(case)
        bm = self._built(key)
        task = self.task.with_diameter(case.diameter_mm)
        pose = straight_pose(case.initial_g, task.rod.length_mm)
        sc = task.grasp.centre(case.grasp, task.rod)
        grip = GripperPose(pose.point(sc), pose.rotation)
        mujoco.mj_resetData(bm.model, bm.data)
        self._set_gripper(bm, grip, np.zeros(6))
        mujoco.mj_forward(bm.model, bm.data)
        return MujocoState(0.0, key, bm.get_state(), grip, {"case": case.id})

    def step(self, state: MujocoState, action: np.ndarray, dt: float = 0.05) -> tuple[MujocoState, StepInfo]:
        """Advance one control interval; on instability or excess penetration return the input state.

        With a force-limited robot the control runs in ``limit_pieces`` shares of its motion; a share whose
        grasp reaction passes the limit is run again from its start (the saved state vector) over a
        bisected fraction (:func:`~rodforesight.core.physics.limit.control_motion`), the last partial
        time step shortened so that the gripper ends exactly at that fraction.
        """
        import mujoco

        if not (dt > 0 and np.isfinite(dt)):
            raise UserError(f"dt={dt!r} must be a positive finite number of seconds")
        bad = nonfinite_action(action)  # RodBackend contract: a recorded failure, the input state unchanged
        if bad:
            return state, StepInfo(False, substeps=0, reason=bad)
        a = check_action(action)
        bm = self._built(state.key)
        n = max(1, int(round(dt / bm.model.opt.timestep)))
        warned = _WARNING_COUNT[0]
        effort = {"steps": 0, "iterations": 0}
        start = _Piece(state.physics, 0.0, *state.contacts, state.grasp_force, state.grasp_torque)

        def advance(piece: _Piece, f0: float, f1: float):
            out = self._advance(bm, state, a, n, piece, f0, f1, effort)
            return (None, out) if isinstance(out, str) else (out, self._ratio(out))

        robot = self.task.robot
        run = control_motion(advance, start, self._ratio(start), robot, self.options.limit_pieces)
        end, fraction, stopped, reason = run.state, run.fraction, run.stopped, run.reason
        if end is None:
            return state, StepInfo(False, substeps=effort["steps"], reason=reason)
        info = self._contact_info(end, effort["steps"])
        info.newton_iterations = effort["iterations"]  # constraint-solver iterations summed over the substeps
        new = _WARNING_COUNT[0] - warned
        info.extras["engine_warnings"] = _ENGINE_WARNINGS[-min(new, len(_ENGINE_WARNINGS)) :] if new else []
        bm.set_state(end.physics)
        mujoco.mj_kinematics(bm.model, bm.data)
        if hasattr(mujoco, "mj_flex"):
            mujoco.mj_flex(bm.model, bm.data)
        strain = peak_bending_strain(bm.centreline_mm(), 0.5 * state.key.diameter_mm)
        info.extras["max_bending_strain"] = strain
        info.extras["beyond_yield"] = strain > self.task.material(state.key.material).yield_strain
        force, torque = float(np.linalg.norm(end.grasp_force)), float(np.linalg.norm(end.grasp_torque))
        info.executed_fraction, info.grasp_force_n, info.grasp_torque_nm = float(fraction), force, torque
        if stopped:
            info.limited = robot.binding(force, torque)
            info.reason = limit_reason(robot, info.limited, fraction)
            info.extras["lag_mm"] = float((1.0 - fraction) * np.linalg.norm(a[:3]))
            info.extras["lag_deg"] = float((1.0 - fraction) * np.linalg.norm(a[3:]))
        committed = MujocoState(
            state.time + dt, state.key, end.physics, state.gripper.moved(a, fraction), dict(state.meta),
            end.grasp_force.copy(), end.grasp_torque.copy(), (end.forces, end.points, end.distances),
        )
        return committed, info

    def _ratio(self, piece: _Piece) -> float:
        return self.task.robot.ratio(np.linalg.norm(piece.grasp_force), np.linalg.norm(piece.grasp_torque))

    def _advance(self, bm: BuiltModel, state: MujocoState, a: np.ndarray, n: int, piece: _Piece, f0: float,
                 f1: float, effort: dict) -> _Piece | str:
        """Time steps from ``piece`` (the gripper at fraction ``f0`` of the control) to fraction ``f1``: the
        gripper prescribed linearly, a last partial step shortened to end exactly at ``f1``. Returns the
        end piece, or why the motion failed."""
        import mujoco

        m, d = bm.model, bm.data
        h = m.opt.timestep
        rate = a / (n * h)  # per second
        bm.set_state(piece.physics)
        x, x1 = f0 * n, f1 * n
        max_pen = piece.max_penetration_mm
        k = 0
        try:
            while x < x1 - 1e-9:
                share = min(math.floor(x + 1e-9) + 1.0, x1) - x
                m.opt.timestep = share * h
                self._set_gripper(bm, state.gripper.moved(a, x / n), rate)
                mujoco.mj_step(m, d)
                x += share
                k += 1
                effort["iterations"] += int(d.solver_niter[0])
                if d.ncon:
                    max_pen = max(max_pen, float(-d.contact.dist[: d.ncon].min()) * 1e3)
                if k % 25 == 0 or x >= x1 - 1e-9:
                    bad = self._failure(bm, max_pen, state.key.diameter_mm)
                    if bad:
                        effort["steps"] += k
                        return bad
        finally:
            m.opt.timestep = h
        effort["steps"] += k
        grip = state.gripper.moved(a, f1)
        self._set_gripper(bm, grip, np.zeros(6))
        forces, points, dist = rod_contacts(bm)
        F, M = grasp_wrench(forces, points, grip.position_mm * 1e-3)
        return _Piece(bm.get_state(), max_pen, forces, points, dist, F, M)

    def _failure(self, bm: BuiltModel, max_pen_mm: float, bm_diameter_mm: float) -> str | None:
        d = bm.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return "mujoco: non-finite state (simulation diverged)"
        # material speed in m/s: twist hinges and the end body's ball carry rad/s, read as the surface
        # speed ω·r (a twist dof of this thin rod spins at tens of rad/s in frictional contact: cm/s)
        speed = bm.max_speed(0.5e-3 * bm_diameter_mm)
        if speed > self.options.max_speed_mps:
            return f"mujoco: rod speed {speed:.3g} m/s exceeds max_speed_mps (unstable)"
        if max_pen_mm > self.options.max_penetration_mm:
            return (
                f"mujoco: penetration {max_pen_mm:.3g} mm exceeds max_penetration_mm="
                f"{self.options.max_penetration_mm} (the motion cannot be resolved by contact)"
            )
        return None

    @staticmethod
    def _contact_info(piece: _Piece, substeps: int) -> StepInfo:
        gaps = piece.distances * 1e3
        return StepInfo(
            True,
            substeps=substeps,
            contact_force_n=piece.forces.sum(0) if len(piece.forces) else np.zeros(3),
            contact_count=len(gaps),
            min_gap_mm=float(gaps.min()) if len(gaps) else float("inf"),
            extras={"max_penetration_mm": piece.max_penetration_mm},
        )

    def geometry(self, state: MujocoState) -> Geometry:
        """Centreline (mm) and distal geometry: the centre of the distal section and the rod axis there.

        A flat end: the end face's centre and the end body's axis (the last edge's direction, which the
        end body is held on); the flex's round end: the tip vertex and the last edge. Both come from the
        rod's own configuration, never from contact points.
        """
        bm = self._built(state.key)
        bm.set_state(state.physics)
        import mujoco

        mujoco.mj_kinematics(bm.model, bm.data)
        if hasattr(mujoco, "mj_flex"):
            mujoco.mj_flex(bm.model, bm.data)
        pts = bm.centreline_mm()
        axis = bm.end_axis()
        if axis is not None:
            t = axis
        else:
            t = pts[-1] - pts[-2]
            t /= np.linalg.norm(t)
        return Geometry(
            g=g_from_tip(pts[-1], t),
            centreline=pts,
            radius_mm=0.5 * state.key.diameter_mm,
            gripper_position=state.gripper.position_mm.copy(),
            gripper_rotation=state.gripper.rotation.copy(),
            time_s=state.time,
        )

    def statics(self, problem: StaticsProblem) -> StaticsResult:
        """Cantilever equilibrium by damped dynamics to rest (see :mod:`.statics`)."""
        from .statics import solve_statics

        return solve_statics(problem, self.options)

    def describe(self) -> dict[str, Any]:
        """Name, capabilities, engine version and solver options."""
        import mujoco

        from .model import rod_path

        return {
            **super().describe(),
            "engine": f"mujoco {mujoco.__version__}",
            "rod_model": rod_path(),
            "rod_end": self._rod_end(),
            "options": {f.name: getattr(self.options, f.name) for f in fields(self.options)},
        }

    def _rod_end(self) -> str:
        end = self.task.rod.end
        if end.shape == "hemisphere" or rod_path_is_legacy():
            return "hemisphere of the rod radius (the flex capsule's round end)"
        return (
            f"{end.shape}: flat end face, rim rounded {end.rim_radius_mm():g} mm (rigid end body over the last "
            "rod diameter, held on the last edge by two connects: core and side cylinders + 32 rim balls)"
        )

    @staticmethod
    def _set_gripper(bm: BuiltModel, grip: GripperPose, rate: np.ndarray) -> None:
        """Prescribed gripper pose; ``rate`` = action per second (mm/s, deg/s) gives its velocity."""
        w_world = np.radians(rate[3:6])
        bm.set_gripper(
            grip.position_mm * 1e-3,
            quat_from_matrix(grip.rotation),
            rate[:3] * 1e-3,
            grip.rotation.T @ w_world,
        )


def rod_path_is_legacy() -> bool:
    """Whether the installed MuJoCo builds the legacy cable rod (no flat end body there)."""
    from .model import rod_path

    return rod_path() != "flexcomp"


_ENGINE_WARNINGS: list[str] = []
_WARNING_COUNT = [0]


def _record_warning(msg: str) -> None:
    _WARNING_COUNT[0] += 1
    _ENGINE_WARNINGS.append(str(msg).strip())
    del _ENGINE_WARNINGS[:-100]


def _install_warning_hook() -> None:
    """Collect MuJoCo warnings (instead of stderr and a MUJOCO_LOG.TXT in the working folder)."""
    import mujoco

    if hasattr(mujoco, "set_mju_user_warning"):
        mujoco.set_mju_user_warning(_record_warning)


def engine_warnings() -> list[str]:
    """The most recent MuJoCo warnings of this process (at most 100)."""
    return list(_ENGINE_WARNINGS)
