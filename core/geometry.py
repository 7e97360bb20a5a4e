"""Hole-frame geometry: rotations, the distal geometry g = [x, z, d, θx, θz], and rod poses.

Tilt convention: θx is the rotation about +x that tilts the rod axis toward +z, θz the rotation
about +z that tilts it toward -x, so a distal tangent t has θx = atan2(t_z, t_y) and
θz = atan2(-t_x, t_y). An aligned rod (t = +y) has zero tilt.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

G_NAMES = ("x_mm", "z_mm", "d_mm", "theta_x_deg", "theta_z_deg")


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices of vectors ``[..., 3] -> [..., 3, 3]``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, vectorised: rotation vectors ``[..., 3]`` to matrices ``[..., 3, 3]``."""
    v = np.asarray(v, dtype=float)
    th = np.linalg.norm(v, axis=-1)[..., None, None]
    K = skew(v)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * K + b * (K @ K)


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Logarithm of rotation matrices ``[..., 3, 3] -> [..., 3]`` (robust near 0 and π)."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) * 0.5, -1.0, 1.0)
    th = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(th)
    small = th < 1e-6
    factor = np.where(small, 0.5 + th**2 / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    out = factor[..., None] * w
    near_pi = th > np.pi - 1e-4
    if np.any(near_pi):
        B = (R[near_pi] + np.eye(3)) * 0.5
        idx = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = B[np.arange(len(idx)), :, idx]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        out[near_pi] = axis * th[near_pi][..., None]
    return out


def tilt_from_tangent(t: np.ndarray) -> np.ndarray:
    """(θx, θz) in degrees from distal tangents ``[..., 3]``."""
    t = np.asarray(t, dtype=float)
    return np.degrees(np.stack([np.arctan2(t[..., 2], t[..., 1]), np.arctan2(-t[..., 0], t[..., 1])], -1))


def tangent_from_tilt(theta_x_deg: float, theta_z_deg: float) -> np.ndarray:
    """Unit rod axis with the given tilt angles (inverse of :func:`tilt_from_tangent`)."""
    t = np.array([-np.tan(np.radians(theta_z_deg)), 1.0, np.tan(np.radians(theta_x_deg))])
    return t / np.linalg.norm(t)


def frame_from_tangent(t: np.ndarray) -> np.ndarray:
    """A rotation whose second column (the rod axis, body +y) is ``t``, with minimal rotation from +y."""
    t = np.asarray(t, dtype=float) / np.linalg.norm(t)
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, t)
    s, c = np.linalg.norm(axis), float(np.dot(y, t))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return rotvec_to_matrix(axis / s * np.arctan2(s, c))


def g_from_tip(tip_mm: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """g = [x, z, d, θx, θz] from the tip position (hole frame, mm) and distal tangent."""
    tip = np.asarray(tip_mm, dtype=float)
    tx, tz = tilt_from_tangent(tangent)[..., 0], tilt_from_tangent(tangent)[..., 1]
    return np.stack([tip[..., 0], tip[..., 2], tip[..., 1], tx, tz], -1)


def radial_error(g: np.ndarray) -> np.ndarray:
    """r = ‖(x, z)‖ in mm."""
    g = np.asarray(g, dtype=float)
    return np.hypot(g[..., 0], g[..., 1])


def tilt_error(g: np.ndarray) -> np.ndarray:
    """φ = ‖(θx, θz)‖ in degrees."""
    g = np.asarray(g, dtype=float)
    return np.hypot(g[..., 3], g[..., 4])


@dataclass
class Geometry:
    """What a backend reports of a state, in the hole frame (mm, degrees).

    ``g`` is the paper's distal geometry; ``centreline`` the rod's nodal positions from proximal to
    distal end, for rendering; ``gripper_position``/``gripper_rotation`` the gripper pose.
    """

    g: np.ndarray
    centreline: np.ndarray
    radius_mm: float
    gripper_position: np.ndarray
    gripper_rotation: np.ndarray
    time_s: float = 0.0
    extras: dict = field(default_factory=dict)

    @property
    def radial(self) -> float:
        """Radial error r in mm."""
        return float(radial_error(self.g))

    @property
    def tilt(self) -> float:
        """Tilt error φ in degrees."""
        return float(tilt_error(self.g))

    @property
    def tip(self) -> np.ndarray:
        """Distal end position (mm)."""
        return self.centreline[-1]


@dataclass(frozen=True)
class RodPose:
    """A straight rod's pose in the hole frame: where each arc length sits, and where the gripper is."""

    tip_mm: np.ndarray
    axis: np.ndarray
    length_mm: float

    def point(self, s_mm: float | np.ndarray) -> np.ndarray:
        """Position of arc length s (mm from the proximal end)."""
        s = np.asarray(s_mm, dtype=float)[..., None]
        return self.tip_mm - (self.length_mm - s) * self.axis

    @property
    def rotation(self) -> np.ndarray:
        """Section frame: body +y along the rod axis."""
        return frame_from_tangent(self.axis)


def straight_pose(initial_g: np.ndarray, length_mm: float) -> RodPose:
    """The straight rod whose distal geometry is ``initial_g`` = [x, z, d, θx, θz]."""
    x, z, d, tx, tz = (float(v) for v in initial_g)
    return RodPose(np.array([x, d, z]), tangent_from_tilt(tx, tz), float(length_mm))


def peak_bending_strain(points_mm: np.ndarray, radius_mm: float) -> float:
    """Peak surface bending strain κ·r of a discrete centreline (turning angle over the Voronoi length).

    Elastic-only backends report steps whose peak exceeds the yield strain rather than trust them.
    """
    e = np.diff(np.asarray(points_mm, dtype=float), axis=0)
    ln = np.linalg.norm(e, axis=1)
    t = e / ln[:, None]
    cos = np.clip(np.sum(t[1:] * t[:-1], axis=1), -1.0, 1.0)
    kappa = np.arccos(cos) / (0.5 * (ln[1:] + ln[:-1]))
    return float(kappa.max() * radius_mm) if len(kappa) else 0.0
