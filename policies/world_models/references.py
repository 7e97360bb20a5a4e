"""Reference world models a learned one must beat: ``static`` (nothing changes) and ``rigid-lever``.

Both start from the perception estimate of the latest valid frame (never the true geometry): ``static``
predicts that the geometry stays as it is; ``rigid-lever`` moves a rigid rod held at the grasp centre by
each action (tip += Δp + Δr × lever, tangent rotated by Δr), ignoring the hole, contact and bending.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import g_from_tip, rotvec_to_matrix, tangent_from_tilt
from rodforesight.core.policy import Frame


def _source(history: Sequence[Frame]) -> np.ndarray:
    for frame in reversed(history):
        if frame.estimate is not None:
            return np.asarray(frame.estimate, dtype=float)
    raise UserError("the world model needs at least one frame with a perception estimate")


class StaticWorldModel:
    """Predicts no change: every step keeps the latest estimated geometry."""

    privileged = False

    def reset(self, context: dict[str, Any]) -> None:
        """Nothing to reset."""

    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """``[k, H + 1, 5]``: the source geometry repeated."""
        k, h = np.asarray(chunks).shape[:2]
        return np.broadcast_to(_source(history), (k, h + 1, 5)).copy()


class RigidLeverWorldModel:
    """Rigid-rod kinematics about the grasp centre; the lever length comes from the task and grasp."""

    privileged = False

    def __init__(self, lever_mm: float = 75.0) -> None:
        if not lever_mm > 0:
            raise UserError(f"rigid-lever.lever_mm={lever_mm!r} must be > 0")
        self.lever_mm = float(lever_mm)

    def reset(self, context: dict[str, Any]) -> None:
        """Take the grasp lever (tip to grasp centre, mm) of the episode."""
        if context.get("lever_mm") is not None:
            self.lever_mm = float(context["lever_mm"])

    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Roll every chunk through the rigid-lever model from the estimated geometry."""
        chunks = np.asarray(chunks, dtype=float)
        g0 = _source(history)
        k, h = chunks.shape[:2]
        out = np.empty((k, h + 1, 5))
        for i in range(k):
            tip = np.array([g0[0], g0[2], g0[1]])
            tangent = tangent_from_tilt(g0[3], g0[4])
            out[i, 0] = g0
            for j in range(h):
                a = chunks[i, j]
                lever = self.lever_mm * tangent
                R = rotvec_to_matrix(np.radians(a[3:]))
                tip = tip + a[:3] + (R @ lever - lever)
                tangent = R @ tangent
                out[i, j + 1] = g_from_tip(tip, tangent)
        return out
