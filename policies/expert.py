"""Stage 2 geometry expert: privileged (reads the true geometry), smooth, within the Stage 2 bounds.

Each chunk is planned by rolling a rigid-lever model of the rod forward from the true tip, tangent
and gripper pose: transverse and tilt errors are reduced proportionally, with the gripper translation
compensating the tip motion that the rotation causes, and the rod advances into the hole at up to
0.25 mm per control, attenuated while it is outside the hole and still misaligned. Re-planning after
every executed prefix closes the loop over the bending that the rigid model ignores.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import (
    g_from_tip,
    radial_error,
    rotvec_to_matrix,
    tangent_from_tilt,
    tilt_error,
    tilt_from_tangent,
)
from rodforesight.core.policy import Frame
from rodforesight.core.task import Stage2Spec, TaskSpec

from .lever import bounded, lever_compensation


@dataclass(frozen=True)
class ExpertConfig:
    """Gains and attenuation scales of the expert."""

    position_gain: float = 0.5
    tilt_gain: float = 0.5
    radial_scale_mm: float = 0.4
    tilt_scale_deg: float = 1.5
    entry_margin_mm: float = 1.0

    def __post_init__(self) -> None:
        for name in ("position_gain", "tilt_gain"):
            if not 0 < getattr(self, name) <= 1:
                raise UserError(f"expert.{name}={getattr(self, name)} must lie in (0, 1]")


class GeometryExpert:
    """Privileged Stage 2 policy used for demonstrations and as the reference Stage 2."""

    privileged = True

    def __init__(self, spec: Stage2Spec | None = None, **options: Any) -> None:
        self.spec = spec or Stage2Spec()
        self.config = ExpertConfig(**options)

    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task's Stage 2 spec."""
        task: TaskSpec | None = context.get("task")
        if task is not None:
            self.spec = task.stage2

    def action(self, tip: np.ndarray, tangent: np.ndarray, lever: np.ndarray) -> np.ndarray:
        """One bounded action from tip (x, y, z mm), distal tangent and lever (tip − gripper, mm)."""
        c, s = self.config, self.spec
        tx, tz = tilt_from_tangent(tangent)
        g = g_from_tip(tip, tangent)
        r, phi = float(radial_error(g)), float(tilt_error(g))
        d_rot = np.array([-c.tilt_gain * tx, 0.0, -c.tilt_gain * tz])
        d_rot = bounded(d_rot, float(s.bounds.high[3]))
        if tip[1] < -c.entry_margin_mm:
            advance = np.exp(-((r / c.radial_scale_mm) ** 2) - (phi / c.tilt_scale_deg) ** 2)
        else:
            advance = 1.0
        d_tip = np.array([-c.position_gain * tip[0], float(s.bounds.high[1]) * advance,
                          -c.position_gain * tip[2]])
        d_pos = lever_compensation(d_tip, d_rot, lever)
        a = np.concatenate([d_pos, d_rot])
        a, _ = s.bounds.clip(a)
        return a

    def plan(self, tip: np.ndarray, tangent: np.ndarray, lever: np.ndarray, horizon: int) -> np.ndarray:
        """Open-loop chunk ``[horizon, 6]`` by rolling the rigid-lever model forward."""
        tip, tangent, lever = (np.array(v, dtype=float) for v in (tip, tangent, lever))
        out = np.zeros((horizon, 6))
        for k in range(horizon):
            a = self.action(tip, tangent, lever)
            out[k] = a
            R = rotvec_to_matrix(np.radians(a[3:]))
            new_lever = R @ lever
            tip = tip + a[:3] + (new_lever - lever)
            lever, tangent = new_lever, R @ tangent
        return out

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` identical expert chunks from the latest frame's true geometry."""
        geom = history[-1].info["geometry"]
        g = np.asarray(geom.g, dtype=float)
        tip = np.array([g[0], g[2], g[1]])
        tangent = tangent_from_tilt(g[3], g[4])
        lever = tip - np.asarray(geom.gripper_position, dtype=float)
        chunk = self.plan(tip, tangent, lever, self.spec.horizon)
        return np.repeat(chunk[None], k, axis=0)
