"""The task's rulebook: what ends an episode of each stage, and why (after dm_control's ``Task``).

One place for the rules that :class:`~rodforesight.core.rollout.env.InsertionEnv` and the two-stage runner
(:mod:`rodforesight.core.rollout.runner`) both apply; the numbers live in
:class:`~rodforesight.core.task.Stage1Spec` and :class:`~rodforesight.core.task.Stage2Spec`.

Stage 1 (paper Sec. Stage 1)

* hand-off: ``stationary_frames`` (5) consecutive valid frames inside the tolerances (radial 1.5 mm,
  depth 1.5 mm about d* = -10 mm, tilt 3°) with zero commanded motion (:class:`StationaryCounter`);
* budget: ``budget`` (100) *motions*: a control with any non-zero component. Zero-motion controls
  (holding, settling, waiting for tracking) are not motions, but the controls of a stage are capped at
  ``2 × budget`` (200) so that a controller that never moves and never hands off still ends. A motion
  past the motion budget is refused (``motion_budget``); reaching the control cap ends the stage
  (``control_budget``); both are truncations.

Stage 2 (paper Sec. Stage 2, Table I)

* success: depth ≥ 15 mm, radial ≤ 0.5 mm, tilt ≤ 2° (:meth:`Stage2Spec.success`);
* budget: ``budget`` (160) controls, every control counted (holds included) -> ``control_budget``;
* recovery budget: ``recovery_budget`` (10) consecutive invalid observations -> ``recovery_budget``
  (terminal); a valid observation resets the count.

Observations (paper Sec. Stage 2: "execute H_e actions, re-observe, replan")

* stage 1 acts on every motion, so it observes after every control;
* stage 2 observes after the last action of each executed prefix (``execute``, H_e = 4) and after each
  hold; the controls inside a prefix carry the true geometry (for the success rule and the records) but no
  observation, and leave the recovery count as it is (:meth:`Stage2Rules.observes`). The two-stage runner
  names the prefix end; the env, which sees one control at a time, takes every ``execute``-th control since
  its last observation as one, and a zero control as a hold.

Both stages: a control whose solve does not converge ends the episode (``nonconvergence``, terminal;
the state stays the last committed one). Actions are clipped to the active stage's bounds and the
clipping is reported (:func:`clip`); non-finite components are an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rodforesight.core.errors import UserError

from .geometry import radial_error, tilt_error
from .task import Stage1Spec, Stage2Spec, TaskSpec

NONCONVERGENCE = "nonconvergence"
MOTION_BUDGET = "motion_budget"
CONTROL_BUDGET = "control_budget"
RECOVERY_BUDGET = "recovery_budget"
TRUNCATIONS = (MOTION_BUDGET, CONTROL_BUDGET)
_MESSAGES = {
    NONCONVERGENCE: "solver did not converge",
    MOTION_BUDGET: "motion budget exhausted",
    CONTROL_BUDGET: "control budget exhausted",
    RECOVERY_BUDGET: "recovery budget exhausted",
}


def is_motion(action: np.ndarray) -> bool:
    """Whether a control moves the gripper (any non-zero component); zero controls hold or settle."""
    return bool(np.any(np.asarray(action, dtype=float) != 0.0))


def clip(spec: Stage1Spec | Stage2Spec, action: np.ndarray) -> tuple[np.ndarray, bool]:
    """An action (or a batch ``[..., 6]``) clipped to the stage's bounds, and whether anything was clipped."""
    return spec.bounds.clip(action)


def within_handoff(spec: Stage1Spec, g: np.ndarray) -> bool:
    """The Stage 1 hand-off tolerances on a geometry g (true or estimated)."""
    g = np.asarray(g, dtype=float)
    return bool(radial_error(g) <= spec.handoff_radial_mm
                and abs(g[2] - spec.target_depth_mm) <= spec.handoff_depth_mm
                and tilt_error(g) <= spec.handoff_tilt_deg)


def inserted(spec: Stage2Spec, g: np.ndarray) -> bool:
    """The Stage 2 success rule on a true geometry g."""
    return spec.success(g)


@dataclass(frozen=True)
class Verdict:
    """What the rules say after a control: success, a failure code (see the module constants), or neither."""

    success: bool = False
    failure: str | None = None
    reason: str = ""  # the solver's reason on nonconvergence

    @property
    def done(self) -> bool:
        """The stage is over (success, failure or a budget)."""
        return self.success or self.failure is not None

    @property
    def terminated(self) -> bool:
        """Gymnasium ``terminated``: success or a terminal failure."""
        return self.success or (self.failure is not None and self.failure not in TRUNCATIONS)

    @property
    def truncated(self) -> bool:
        """Gymnasium ``truncated``: a budget ran out."""
        return self.failure in TRUNCATIONS

    def message(self, stage: int) -> str | None:
        """The runner's failure text, e.g. ``"stage1: motion budget exhausted"``; ``None`` without a failure."""
        if self.failure is None:
            return None
        text = f"stage{stage}: {_MESSAGES[self.failure]}"
        return f"{text} ({self.reason})" if self.failure == NONCONVERGENCE else text


class StationaryCounter:
    """Consecutive valid frames inside the hand-off tolerances with zero commanded motion."""

    def __init__(self, spec: Stage1Spec) -> None:
        self.spec = spec
        self.count = 0

    def reset(self) -> None:
        """Start counting afresh."""
        self.count = 0

    def update(self, g: np.ndarray | None, valid: bool, moving: bool) -> bool:
        """Count one frame (``g`` true or estimated, ``None`` when there is none); whether the hand-off is met."""
        still = valid and not moving and g is not None and within_handoff(self.spec, g)
        self.count = self.count + 1 if still else 0
        return self.done

    @property
    def done(self) -> bool:
        """``stationary_frames`` consecutive stationary frames have been seen."""
        return self.count >= self.spec.stationary_frames


class Stage1Rules:
    """Stage 1 bookkeeping: motions, controls, the stationary hand-off count."""

    stage = 1

    def __init__(self, spec: Stage1Spec) -> None:
        self.spec = spec
        self.stationary = StationaryCounter(spec)
        self.reset()

    @property
    def control_cap(self) -> int:
        """The cap on all controls of the stage: twice the motion budget."""
        return 2 * self.spec.budget

    def reset(self) -> None:
        """A new Stage 1 episode."""
        self.motions = self.controls = 0
        self.stationary.reset()

    def refuse(self, action: np.ndarray) -> Verdict | None:
        """Before a control: the verdict that forbids it (a motion past the motion budget), else ``None``."""
        if is_motion(action) and self.motions >= self.spec.budget:
            return Verdict(failure=MOTION_BUDGET)
        return None

    def after(self, action: np.ndarray, converged: bool, reason: str = "", g: np.ndarray | None = None,
              valid: bool = False) -> Verdict:
        """After a control: count it; ``g``/``valid`` of the frame it led to feed the stationary hand-off test.

        The env passes the true g (the rule's hand-off ends its episode); the runner passes none, since its
        hand-off is the controller's own declaration on estimates under the same :class:`StationaryCounter`.
        """
        moving = is_motion(action)
        self.controls += 1
        self.motions += int(moving)
        if not converged:
            return Verdict(failure=NONCONVERGENCE, reason=reason)
        if g is not None and self.stationary.update(g, valid, moving):
            return Verdict(success=True)
        if self.controls >= self.control_cap:
            return Verdict(failure=CONTROL_BUDGET)
        return Verdict()


class Stage2Rules:
    """Stage 2 bookkeeping: controls, consecutive invalid observations, controls since the last observation."""

    stage = 2

    def __init__(self, spec: Stage2Spec) -> None:
        self.spec = spec
        self.reset()

    def reset(self) -> None:
        """A new Stage 2 episode."""
        self.controls = self.invalid = self.unobserved = 0

    def observes(self, hold: bool, prefix_end: bool | None = None) -> bool:
        """Whether the control about to be made is followed by an observation.

        A hold always is; a motion is when it ends the executed prefix: ``prefix_end`` when the caller knows
        the prefix (the runner), else when it is the ``execute``-th control since the last observation.
        """
        if hold:
            return True
        if prefix_end is not None:
            return bool(prefix_end)
        return self.unobserved + 1 >= self.spec.execute

    def after(self, g: np.ndarray, valid: bool, converged: bool = True, reason: str = "",
              observed: bool = True) -> Verdict:
        """After a control: the verdict on the true geometry ``g`` and, if the control was followed by an
        observation (``observed``), on that observation's validity; an unobserved control leaves the
        recovery count unchanged."""
        self.controls += 1
        self.unobserved = 0 if observed else self.unobserved + 1
        if not converged:
            return Verdict(failure=NONCONVERGENCE, reason=reason)
        if inserted(self.spec, g):
            return Verdict(success=True)
        if observed:
            self.invalid = 0 if valid else self.invalid + 1
        if self.invalid >= self.spec.recovery_budget:
            return Verdict(failure=RECOVERY_BUDGET)
        if self.controls >= self.spec.budget:
            return Verdict(failure=CONTROL_BUDGET)
        return Verdict()


def rules_for(task: TaskSpec, stage: int) -> Stage1Rules | Stage2Rules:
    """The rules of a stage of a task."""
    if stage == 1:
        return Stage1Rules(task.stage1)
    if stage == 2:
        return Stage2Rules(task.stage2)
    raise UserError(f"stage={stage!r} is not allowed; allowed: 1, 2")
