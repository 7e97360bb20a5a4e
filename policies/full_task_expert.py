"""Full-task geometry expert: privileged, drives the rod from the case's initial pose all the way in.

The demonstrator of the one-stage (direct) baselines (``rodforesight collect --full-task``). It acts as
one chunk policy from the first control, with no Stage 1 servo and no hand-off, in one action space:
the box of ``task.stage2.bounds`` that a full-task run configures (``collect --full-task``: translations
±1 mm with the axial one into the hole only, [0, 1] mm, rotations ±1°, i.e. the Stage 1 bounds with the
axial motion restricted to the insertion direction, as the diffusion policy's decoder has it).

The paper does not say which bounds its direct baselines act with; our choice (documented here and in
the collection's meta) is two modes inside that one box, picked per state from the true geometry:

* ``approach`` (far from the hole: outside the Stage 1 hand-off tolerances, radial 1.5 mm, depth
  1.5 mm about d* = -10 mm, tilt 3°, and not past that depth band): the Stage 1 servo law of
  :class:`~rodforesight.policies.servo.Stage1Servo` on the *true* geometry (gain 0.65, axial attenuation
  exp[-(ρ/σ_r)² - (ψ/σ_φ)²], 0.5° tilt deadband, target depth d*), within the Stage 1 magnitudes;
* ``insertion`` (inside the hand-off tolerances or deeper): the Stage 2 geometry expert
  (:class:`~rodforesight.policies.expert.GeometryExpert`) within the paper's Stage 2 bounds
  (±0.5 mm transverse, [0, 0.25] mm axial, ±1°), whatever the configured one-stage box.

Chunks are planned like the Stage 2 expert's: the rigid-lever model rolled forward from the true tip,
tangent and gripper pose, the mode re-picked at every rolled-forward state.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from rodforesight.core.geometry import g_from_tip, radial_error, tilt_error
from rodforesight.core.rules import within_handoff
from rodforesight.core.task import Stage1Spec, Stage2Spec, TaskSpec

from .expert import GeometryExpert

APPROACH = "approach"
INSERTION = "insertion"


class FullTaskExpert(GeometryExpert):
    """Privileged one-stage expert: Stage 1 servo law on the truth far from the hole, the Stage 2
    geometry expert near it (options: the Stage 2 expert's, :class:`~rodforesight.policies.expert.ExpertConfig`)."""

    privileged = True
    full_task = True  # a collection runs it from the initial pose as the only stage

    def __init__(self, spec: Stage2Spec | None = None, **options: Any) -> None:
        super().__init__(spec, **options)
        self.stage1 = Stage1Spec()
        self.near = GeometryExpert(replace(self.spec, bounds=Stage2Spec().bounds), **options)

    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task: its Stage 2 spec is the one-stage spec (horizon, box), its Stage 1 spec the
        approach law; the insertion mode keeps the paper's Stage 2 bounds."""
        task: TaskSpec | None = context.get("task")
        if task is not None:
            self.spec, self.stage1 = task.stage2, task.stage1
            self.near.spec = replace(task.stage2, bounds=Stage2Spec().bounds)

    def mode(self, g: np.ndarray) -> str:
        """``"approach"`` or ``"insertion"`` for a true geometry g = [x, z, d, θx, θz]."""
        s = self.stage1
        g = np.asarray(g, dtype=float)
        past = g[2] > s.target_depth_mm + s.handoff_depth_mm
        return INSERTION if past or within_handoff(s, g) else APPROACH

    def action(self, tip: np.ndarray, tangent: np.ndarray, lever: np.ndarray) -> np.ndarray:
        """One action inside the one-stage box from tip (x, y, z mm), distal tangent and lever."""
        g = g_from_tip(tip, tangent)
        if self.mode(g) == INSERTION:
            a = self.near.action(tip, tangent, lever)
        else:
            a = self._approach(g)
        a, _ = self.spec.bounds.clip(a)
        return a

    def _approach(self, g: np.ndarray) -> np.ndarray:
        """The Stage 1 servo command on the true geometry (no filter, no rotation compensation)."""
        s = self.stage1
        rho, psi = float(radial_error(g)), float(tilt_error(g))
        alpha = np.exp(-((rho / s.sigma_r_mm) ** 2) - (psi / s.sigma_phi_deg) ** 2)
        d_tip = s.servo_gain * np.array([-g[0], alpha * (s.target_depth_mm - g[2]), -g[1]])
        d_rot = np.zeros(3)
        if psi > s.tilt_deadband_deg:
            d_rot = s.servo_gain * np.array([-g[3], 0.0, -g[4]])
        low, high = s.bounds.low_array, s.bounds.high_array
        return np.concatenate([np.clip(d_tip, low[:3], high[:3]), np.clip(d_rot, low[3:], high[3:])])
