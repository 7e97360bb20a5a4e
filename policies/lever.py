"""Rigid-lever kinematics of a grasped rod: how a gripper motion moves the tip, and its inverse.

A gripper translation Δp with a rotation Δr about the grasp centre moves a rigid rod's tip by
Δp + Δr × lever (lever = tip − gripper). Controllers use it to predict and to plan; the rod's bending
is left to the closed loop.
"""

from __future__ import annotations

import numpy as np


def tip_motion(d_pos: np.ndarray, d_rot_deg: np.ndarray, lever: np.ndarray) -> np.ndarray:
    """Tip displacement caused by a gripper translation ``d_pos`` and rotation ``d_rot_deg``."""
    return np.asarray(d_pos) + np.cross(np.radians(d_rot_deg), lever)


def lever_compensation(d_tip: np.ndarray, d_rot_deg: np.ndarray, lever: np.ndarray) -> np.ndarray:
    """Gripper translation that moves the tip by ``d_tip`` while the gripper turns by ``d_rot_deg``."""
    return np.asarray(d_tip) - np.cross(np.radians(d_rot_deg), lever)


def bounded(vec: np.ndarray, limit: float) -> np.ndarray:
    """Scale a vector uniformly so that no component exceeds ``limit`` (keeps its direction)."""
    m = float(np.max(np.abs(vec)))
    return vec if m <= limit else vec * (limit / m)
