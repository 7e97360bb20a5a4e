"""Gripper kinematics shared by the MuJoCo model and its stepping: band placement and action interpolation.

An action [dx, dy, dz (mm), rx, ry, rz (deg)] moves the gripper reference point (the band centre) by Δp
and rotates it by exp(Δr) about that point; over a control interval the motion is linear in a fraction f.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import matrix_to_rotvec, rotvec_to_matrix


@dataclass(frozen=True)
class GripperPose:
    """Gripper reference point (mm, hole frame) and orientation (body +y along the held rod axis)."""

    position_mm: np.ndarray
    rotation: np.ndarray

    def moved(self, action: np.ndarray, fraction: float = 1.0) -> GripperPose:
        """The pose after ``fraction`` of the relative motion ``action``."""
        a = np.asarray(action, dtype=float)
        dR = rotvec_to_matrix(np.radians(a[3:6]) * fraction)
        return GripperPose(self.position_mm + fraction * a[:3], dR @ self.rotation)


def check_action(action: np.ndarray) -> np.ndarray:
    """A finite 6-vector, or a ValueError naming the problem (caller errors are not physical failures)."""
    a = np.asarray(action, dtype=float)
    if a.shape != (6,):
        raise UserError(f"action must have shape (6,) [dx, dy, dz, rx, ry, rz], got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise UserError(f"action has non-finite components: {a.tolist()}")
    return a


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    v = matrix_to_rotvec(R)
    th = float(np.linalg.norm(v))
    if th < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(th / 2)], np.sin(th / 2) * v / th])
