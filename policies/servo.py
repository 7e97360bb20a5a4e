"""Stage 1: the paper's bounded visual servo to a stationary hand-off in front of the hole.

It acts on perception estimates only. Estimates are propagated with the commanded motion and
smoothed (position gain 0.65, tilt gain 0.35, tilt innovation capped at 1°; beyond the paper, a
position innovation above ``position_gate_mm`` is rejected as an outlier unless ``gate_patience``
consecutive measurements agree on it, since a single mis-segmented frame can put the tip 15 mm off and
restart the hand-off count); the servo is
proportional (gain 0.65) on each component with axial attenuation α = exp[−(ρ/σ_r)² − (ψ/σ_φ)²]
and a 0.5° tilt deadband; commands are bounded to [−1, 1] mm and [−1, 1]°. Hand-off: radial
≤ 1.5 mm, |d − d*| ≤ 1.5 mm, tilt ≤ 3°, then five consecutive valid frames with zero motion.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, tangent_from_tilt, tilt_error
from rodforesight.core.policy import Frame
from rodforesight.core.rules import StationaryCounter, within_handoff
from rodforesight.core.task import Stage1Spec, TaskSpec

from .lever import tip_motion


def lever_from_estimate(g: np.ndarray, lever_mm: float) -> np.ndarray:
    """Tip − gripper for a straight rod with the estimated tilt (hole frame, mm)."""
    return lever_mm * tangent_from_tilt(g[3], g[4])


class Stage1Servo:
    """The bounded visual servo (a Stage 1 controller)."""

    def __init__(self, spec: Stage1Spec | None = None, **options: Any) -> None:
        if options:
            raise UserError(f"stage1 servo takes no options, got {sorted(options)}")
        self.spec = spec or Stage1Spec()
        self.reset({})

    def reset(self, context: dict[str, Any]) -> None:
        """Clear the filter; ``context['lever_mm']`` is the gripper-to-tip distance along the rod."""
        task: TaskSpec | None = context.get("task")
        if task is not None:
            self.spec = task.stage1
        self.lever_mm = float(context.get("lever_mm", 80.0))
        self.estimate: np.ndarray | None = None
        self._last_tip_motion = np.zeros(3)  # predicted (x, d, z) change of the tip, hole frame
        self._last_rotation = np.zeros(3)
        self.stationary = StationaryCounter(self.spec)  # the rulebook's hand-off count, on the estimate
        self.rejected = 0  # consecutive measurements rejected by the position gate
        self.outliers = 0  # measurements rejected in this episode
        self.motions = 0
        self._handed_off = False

    @property
    def settled(self) -> int:
        """Consecutive valid frames inside the tolerances at which the servo has commanded zero motion."""
        return self.stationary.count

    @property
    def handed_off(self) -> bool:
        """Whether five stationary valid frames inside the tolerances have been seen."""
        return self._handed_off

    def within_tolerance(self, g: np.ndarray) -> bool:
        """Hand-off tolerances (the rulebook's) on an estimate."""
        return within_handoff(self.spec, g)

    def _filter(self, meas: np.ndarray) -> np.ndarray:
        s = self.spec
        if self.estimate is None:
            return meas.copy()
        prev = self.estimate
        tip = self._last_tip_motion
        pos_pred = prev[:3] + np.array([tip[0], tip[2], tip[1]])
        tilt_pred = prev[3:] + np.array([self._last_rotation[0], self._last_rotation[2]])
        if float(np.linalg.norm(meas[:3] - pos_pred)) > s.position_gate_mm:
            if self.rejected < s.gate_patience:
                self.rejected += 1
                self.outliers += 1
                return np.concatenate([pos_pred, tilt_pred])
            self.rejected = 0
            return meas.copy()  # the prediction, not the measurement, was wrong: restart from it
        self.rejected = 0
        pos = pos_pred + s.position_gain * (meas[:3] - pos_pred)
        innov = meas[3:] - tilt_pred
        n = float(np.linalg.norm(innov))
        if n > s.tilt_innovation_cap_deg:
            innov *= s.tilt_innovation_cap_deg / n
        return np.concatenate([pos, tilt_pred + s.tilt_gain * innov])

    def act(self, frame: Frame) -> np.ndarray:
        """Filter the new estimate, then command the bounded servo motion (zero to hold/settle)."""
        zero = np.zeros(6)
        if not frame.valid or frame.estimate is None or not np.all(np.isfinite(frame.estimate)):
            if self.estimate is not None:  # dead-reckon the motion just executed
                tip = self._last_tip_motion
                self.estimate[:3] += np.array([tip[0], tip[2], tip[1]])
                self.estimate[3:] += self._last_rotation[[0, 2]]
            self._last_tip_motion, self._last_rotation = np.zeros(3), np.zeros(3)
            self.stationary.update(None, valid=False, moving=False)
            return zero
        self.estimate = self._filter(np.asarray(frame.estimate, dtype=float))
        self._last_tip_motion, self._last_rotation = np.zeros(3), np.zeros(3)
        g = self.estimate
        inside = self.within_tolerance(g)
        # inside the tolerances the servo holds still: the frame counts as a stationary one
        self._handed_off = self.stationary.update(g, valid=True, moving=not inside)
        return zero if inside else self._command(g)

    def _command(self, g: np.ndarray) -> np.ndarray:
        s = self.spec
        rho, psi = float(radial_error(g)), float(tilt_error(g))
        alpha = np.exp(-((rho / s.sigma_r_mm) ** 2) - (psi / s.sigma_phi_deg) ** 2)
        d_tip = s.servo_gain * np.array([-g[0], alpha * (s.target_depth_mm - g[2]), -g[1]])
        d_rot = np.zeros(3)
        if psi > s.tilt_deadband_deg:
            d_rot = s.servo_gain * np.array([-g[3], 0.0, -g[4]])
        d_rot = np.clip(d_rot, s.bounds.low_array[3:], s.bounds.high_array[3:])
        lever = lever_from_estimate(g, self.lever_mm)
        # The translation is the tip correction itself, not compensated for the tip motion the rotation
        # causes: compensation spends the 1 mm translation bound on undoing the rotation and ran out of the
        # 100-motion budget on broad initial poses (the 256-case set: 95.7 % hand-offs with it, 97.7 % without).
        # The filter still predicts the full rigid motion, rotation included.
        d_pos = np.clip(d_tip, s.bounds.low_array[:3], s.bounds.high_array[:3])
        self._last_rotation = d_rot
        self._last_tip_motion = tip_motion(d_pos, d_rot, lever)
        self.motions += 1
        return np.concatenate([d_pos, d_rot])
