"""The insertion environment: a Gymnasium API over any registered backend and perception stack.

``InsertionEnv`` steps a :class:`~rodforesight.core.backend.RodBackend` (chosen by registry name) with
relative gripper motions and observes the result only through the cameras: a renderer and a segmenter,
also chosen by registry name, turn each committed state into side + wrist semantic label images, depth
and a validity flag. The true geometry is reported in ``info`` only, for evaluation. The core imports no
backend or perception module; both are reached through :mod:`rodforesight.core.registry`.

Stage rules (the rulebook :mod:`rodforesight.core.rules`, which the two-stage runner applies too; numbers
in :class:`~rodforesight.core.task.Stage1Spec`, :class:`~rodforesight.core.task.Stage2Spec`):

* stage 1 — success (hand-off) once the true geometry is within radial 1.5 mm, depth error 1.5 mm about
  d* = -10 mm and tilt 3° with zero motion for 5 consecutive valid frames; budget 100 motions (zero-motion
  controls are not motions; a motion past the budget is refused: the state is kept, ``truncated`` with
  ``info["failure"] = "motion_budget"``) and at most 200 controls in all (``"control_budget"``); bounds ±1 mm
  and ±1° per motion;
* stage 2 — success at depth ≥ 15 mm, radial ≤ 0.5 mm, tilt ≤ 2°; failure when the recovery budget (10)
  of consecutive invalid observations is used up (``"recovery_budget"``; a valid one resets the count);
  budget 160 controls (``"control_budget"``); bounds ±0.5 mm transverse, [0, 0.25] mm axial, ±1°.

Both stages fail on solver nonconvergence (``terminated``, ``info["failure"] = "nonconvergence"``); an
exhausted budget ends the episode with ``truncated``. A control the force-limited robot stopped at its force
or torque limit (``task.robot``) is a normal step: ``info["limited"]`` names the limit, ``info["reason"]``
says where it stopped, and ``info["executed_action"]`` is the motion the gripper made (``info["action"]``
the one commanded, after clipping). Actions are clipped to the active stage's bounds;
``info["clipped"]`` says whether. Observations follow the rulebook: every control in stage 1; in stage 2
after every ``execute``-th control since the last observation and after every zero control (a hold), or
where the caller says (``step(action, observe=...)``); an unobserved control returns the last observation
with ``info["observed"] = False``. The action space is the envelope of both stages' bounds, so one space
serves both. Importing this module registers it with Gymnasium as ``RodForesight/Insertion-v0``
(``gymnasium.make`` passes keyword arguments to the constructor).

Reward: ``-(r / r_tol + φ / φ_tol + e_d / d_tol) / budget`` per step with the stage's tolerances (e_d the
depth error about d* in stage 1, the depth shortfall below 15 mm in stage 2), +1 on success and -1 on a
failure; learning code is free to ignore it and use ``info``.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rodforesight.core.backend import RodBackend, RodState, StepInfo
from rodforesight.core.cases import InsertionCase, find_case, load_cases
from rodforesight.core.config import Component
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import Geometry, radial_error, tilt_error
from rodforesight.core.labels import LABEL_COLOURS, N_LABELS
from rodforesight.core.registry import get_registry
from rodforesight.core.rules import Stage1Rules, Stage2Rules, Verdict, clip, is_motion, rules_for
from rodforesight.core.task import ActionBounds, TaskSpec

ENV_ID = "RodForesight/Insertion-v0"
MAX_DEPTH_MM = 5000.0
DEFAULT_CASES = "in_distribution.json"


class Renderer(Protocol):
    """What the env needs of a renderer plugin."""

    def render(self, geometry: Geometry, hole_offset_mm: Any = ...) -> Any:
        """Frames (side and wrist views with labels and depth) of a geometry."""
        ...


class Segmenter(Protocol):
    """What the env needs of a segmenter plugin."""

    def reset(self, seed: int | None = None) -> None:
        """Forget the semantic history; reseed the error model."""
        ...

    def segment(self, frames: Any) -> Any:
        """An observation with ``side``/``wrist`` views (``labels``, ``depth``) and ``valid``."""
        ...


def _envelope(a: ActionBounds, b: ActionBounds) -> ActionBounds:
    lo, hi = np.minimum(a.low_array, b.low_array), np.maximum(a.high_array, b.high_array)
    return ActionBounds(tuple(lo), tuple(hi))


class InsertionEnv(gym.Env):
    """Vision-guided rod insertion, one stage per episode, over registered backend and perception parts.

    ``reset(seed, options={"case": InsertionCase | id, "stage": 1 | 2, "state": RodState})``: the case
    (default: drawn from ``cases`` with the env's RNG), the stage (default: the constructor's) and,
    optionally, a committed state to start from (e.g. a Stage 1 hand-off; it is copied, the semantic
    history starts fresh).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # one frame per 50 ms control

    def __init__(
        self,
        task: TaskSpec | None = None,
        backend: str = "cosserat",
        backend_options: dict | None = None,
        segmenter: str = "noisy",
        segmenter_options: dict | None = None,
        renderer: str = "raycast",
        resolution: int = 64,
        stage: int = 1,
        cases: list[InsertionCase] | None = None,
        registry: Any = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"render_mode={render_mode!r} is not allowed; allowed: None, 'rgb_array'")
        self.render_mode = render_mode
        if stage not in (1, 2):
            raise UserError(f"stage={stage!r} is not allowed; allowed: 1, 2")
        if not isinstance(resolution, int) or not 8 <= resolution <= 1024:
            raise UserError(f"resolution={resolution!r} must be an integer in [8, 1024]")
        self.task = task or TaskSpec()
        reg = registry or get_registry()
        # validated options, role checked: the registry's one option-building path
        self.backend: RodBackend = reg.create_from(
            "backends", Component(backend, dict(backend_options or {})), slot="backend", task=self.task
        )
        self.renderer: Renderer = reg.create_from("perception", renderer, slot="perception.renderer",
                                                  task=self.task, resolution=resolution)
        self.segmenter: Segmenter = reg.create_from(
            "perception", Component(segmenter, dict(segmenter_options or {})), slot="segmenter"
        )
        self.names = {"backend": backend, "segmenter": segmenter, "renderer": renderer}
        self.default_stage = stage
        self.cases = cases
        self.resolution = resolution
        img = (resolution, resolution)
        self.observation_space = spaces.Dict(
            {
                "side": spaces.Box(0, N_LABELS - 1, img, np.uint8),
                "wrist": spaces.Box(0, N_LABELS - 1, img, np.uint8),
                "side_depth": spaces.Box(0.0, MAX_DEPTH_MM, img, np.float32),
                "wrist_depth": spaces.Box(0.0, MAX_DEPTH_MM, img, np.float32),
                "valid": spaces.Discrete(2),
            }
        )
        env_bounds = _envelope(self.task.stage1.bounds, self.task.stage2.bounds)
        self.action_space = spaces.Box(
            env_bounds.low_array.astype(np.float32),
            env_bounds.high_array.astype(np.float32),
            (6,),
            np.float32,
        )
        self.case: InsertionCase | None = None
        self.state: RodState | None = None
        self.geometry: Geometry | None = None
        self.observation: Any = None
        self.stage = stage

    @classmethod
    def from_config(cls, config: Any, **kwargs: Any) -> InsertionEnv:
        """An env with the run config's task, backend, segmenter (in its sensing profile), renderer and resolution.

        ``kwargs`` override, e.g. ``stage`` or ``task`` (a case's diameter).
        """
        args = {
            "task": config.task,
            "backend": config.backend.type,
            "backend_options": dict(config.backend.options),
            "segmenter": config.segmenter.type,
            "segmenter_options": dict(config.segmenter.options),
            "renderer": config.perception.renderer,
            "resolution": config.perception.resolution,
        }
        args.update(kwargs)
        env = cls(**args)
        # the sensing profile (perception/sensing.py) wraps the segmenter; "clean" passes it through
        reg = kwargs.get("registry") or get_registry()
        sensing = getattr(config.perception, "sensing", "clean")
        options = dict(getattr(config.perception, "sensing_options", {}) or {})
        env.segmenter = reg.create_from("perception", "sensed", role="wrapper", segmenter=env.segmenter,
                                        profile=sensing, options=options)
        return env

    # --- stage rules
    @property
    def stage_spec(self):
        """The active stage's spec (bounds, budget, tolerances)."""
        return self.task.stage1 if self.stage == 1 else self.task.stage2

    def _cost(self, g: np.ndarray) -> float:
        r, phi = float(radial_error(g)), float(tilt_error(g))
        if self.stage == 1:
            s1 = self.task.stage1
            return (
                r / s1.handoff_radial_mm
                + phi / s1.handoff_tilt_deg
                + abs(g[2] - s1.target_depth_mm) / s1.handoff_depth_mm
            )
        s2 = self.task.stage2
        return (
            r / s2.success_radial_mm
            + phi / s2.success_tilt_deg
            + max(0.0, s2.success_depth_mm - g[2]) / s2.success_depth_mm
        )

    # --- perception
    def _workpiece_of(self, case: InsertionCase) -> dict[str, Any]:
        """Render arguments of the case's workpiece (its entry-face normal when the face is not square)."""
        args = self.task.hole.render_args(case.seed)
        params = inspect.signature(self.renderer.render).parameters.values()
        takes = {p.name for p in params} | ({"*"} if any(p.kind is p.VAR_KEYWORD for p in params) else set())
        if args and "*" not in takes and set(args) - takes:
            raise UserError(f"renderer {self.names['renderer']!r} does not draw a face out of square with the bore; "
                             "set task.hole.perpendicularity_mm=0 to run it")
        return args

    def _segment(self, frames: Any, elapsed: int) -> Any:
        """The segmenter's observation; one that takes ``elapsed`` is told the controls since its last one."""
        segment = self.segmenter.segment
        if getattr(self, "_takes_elapsed", (None,))[0] is not self.segmenter:  # checked once per segmenter
            self._takes_elapsed = (self.segmenter, "elapsed" in inspect.signature(segment).parameters)
        if elapsed != 1 and self._takes_elapsed[1]:
            return segment(frames, elapsed=elapsed)
        return segment(frames)

    def _observe(self, elapsed: int = 1) -> dict[str, np.ndarray]:
        frames = self.renderer.render(self.geometry, self.case.hole_offset_mm, **self._workpiece)
        self.observation = self._segment(frames, elapsed)
        self._elapsed = 0
        o = self.observation
        return {
            "side": np.asarray(o.side.labels, dtype=np.uint8),
            "wrist": np.asarray(o.wrist.labels, dtype=np.uint8),
            "side_depth": np.clip(np.asarray(o.side.depth, dtype=np.float32), 0.0, MAX_DEPTH_MM),
            "wrist_depth": np.clip(np.asarray(o.wrist.depth, dtype=np.float32), 0.0, MAX_DEPTH_MM),
            "valid": np.int64(1 if o.valid else 0),
        }

    def _pick_case(self, spec: Any) -> InsertionCase:
        if isinstance(spec, InsertionCase):
            return spec
        if self.cases is None:
            self.cases = load_cases(Path(__file__).parents[1] / "resources" / "cases" / DEFAULT_CASES)
        if spec is None:
            return self.cases[int(self.np_random.integers(len(self.cases)))]
        if isinstance(spec, str):
            return find_case(self.cases, spec)
        raise UserError(f"options['case']={spec!r} must be an InsertionCase or a case id")

    # --- Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; returns ``(observation, info)``."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"case", "stage", "state"}
        if unknown:
            raise UserError(f"reset options {sorted(unknown)} are unknown; allowed: case, stage, state")
        stage = options.get("stage", self.default_stage)
        if stage not in (1, 2):
            raise UserError(f"options['stage']={stage!r} is not allowed; allowed: 1, 2")
        self.stage = stage
        self.case = self._pick_case(options.get("case"))
        start = options.get("state")
        self.state = start.copy() if start is not None else self.backend.reset(self.case)
        self.geometry = self.backend.geometry(self.state)
        self._workpiece = self._workpiece_of(self.case)
        self.segmenter.reset(int(self.np_random.integers(2**31 - 1)))
        self.rules: Stage1Rules | Stage2Rules = rules_for(self.task, stage)
        self.steps = 0
        obs = self._observe()
        self._last_obs = obs
        info = self._info(StepInfo(converged=True), clipped=False, action=np.zeros(6))
        return obs, info

    def step(self, action, observe: bool | None = None):
        """Apply one clipped relative gripper motion: ``(obs, reward, terminated, truncated, info)``.

        ``observe``: whether the control ends an executed prefix (stage 2; ``None``: the rulebook's count
        decides). A hold (zero control) and every stage 1 control are always observed.
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        spec = self.stage_spec
        raw = np.asarray(action, dtype=float).reshape(6)
        if np.all(np.isfinite(raw)):
            applied, clipped = clip(spec, raw)
        else:  # RodBackend contract: the backend records a non-finite action as a failed step
            applied, clipped = raw, False
        refused = self.rules.refuse(applied) if self.stage == 1 else None
        if refused is not None:  # a motion past the Stage 1 motion budget is not executed
            g = np.asarray(self.geometry.g, dtype=float)
            reward = -self._cost(g) / spec.budget - 1.0
            info = self._info(StepInfo(converged=True), clipped, np.zeros(6), failure=refused.failure)
            return self._last_obs, float(reward), False, True, info
        observed = self.stage == 1 or self.rules.observes(not is_motion(applied), observe)
        new_state, sinfo = self.backend.step(self.state, applied, spec.dt_s)
        self.steps += 1
        self._elapsed += 1
        if sinfo.converged:
            self.state = new_state
            self.geometry = self.backend.geometry(self.state)
        obs = self._observe(self._elapsed) if observed else self._last_obs
        self._last_obs = obs
        g = np.asarray(self.geometry.g, dtype=float)
        valid = bool(obs["valid"])
        if self.stage == 1:
            verdict: Verdict = self.rules.after(applied, bool(sinfo.converged), sinfo.reason, g=g, valid=valid)
        else:
            verdict = self.rules.after(g, valid, bool(sinfo.converged), sinfo.reason, observed=observed)
        success, failure = verdict.success, verdict.failure
        reward = -self._cost(g) / spec.budget + (1.0 if success else 0.0) - (1.0 if failure else 0.0)
        info = self._info(sinfo, clipped, applied, success=success, failure=failure, observed=observed)
        return obs, float(reward), verdict.terminated, verdict.truncated, info

    def render(self):
        """``rgb_array``: the current side and wrist label images in colour, side by side ``[H, 2W, 3]``."""
        if self.render_mode != "rgb_array" or self.observation is None:
            return None
        colours = np.asarray(getattr(self.renderer, "label_colours", LABEL_COLOURS), dtype=np.uint8)
        o = self.observation
        return np.concatenate([colours[o.side.labels], colours[o.wrist.labels]], axis=1)

    def _info(
        self,
        sinfo: StepInfo,
        clipped: bool,
        action: np.ndarray,
        success: bool = False,
        failure: str | None = None,
        observed: bool = True,
    ) -> dict[str, Any]:
        return {
            "observed": bool(observed),
            "g": np.asarray(self.geometry.g, dtype=float).copy(),
            "converged": bool(sinfo.converged),
            "reason": sinfo.reason,
            "contacts": {
                "count": int(sinfo.contact_count),
                "force_n": np.asarray(sinfo.contact_force_n, dtype=float).copy(),
                "min_gap_mm": float(sinfo.min_gap_mm),
            },
            "clipped": bool(clipped),
            "action": np.asarray(action, dtype=float).copy(),
            "executed_action": float(sinfo.executed_fraction) * np.asarray(action, dtype=float),
            "executed_fraction": float(sinfo.executed_fraction),
            "limited": sinfo.limited,
            "grasp_force_n": float(sinfo.grasp_force_n),
            "grasp_torque_nm": float(sinfo.grasp_torque_nm),
            "stage": self.stage,
            "step": self.steps,
            "valid": bool(self.observation.valid),
            "stationary": self.rules.stationary.count if self.stage == 1 else 0,
            "invalid_count": self.rules.invalid if self.stage == 2 else 0,
            "motions": self.rules.motions if self.stage == 1 else 0,
            "success": bool(success),
            "failure": failure,
            "case": self.case.id,
            "time_s": float(self.geometry.time_s),
        }


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="rodforesight.core.rollout.env:InsertionEnv")
