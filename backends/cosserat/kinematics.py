"""SO(3) maps and the element strain of the paper's Eq. (1), with its first variation.

All functions are vectorised over leading axes. Rotations are updated by *spatial* increments,
R <- exp(θ) R, so the generalized velocities of a node are (δr, δθ) in the hole frame.
"""

from __future__ import annotations

import numpy as np

AXIS = np.array([0.0, 1.0, 0.0])  # body axis of the rod (section frame +y)


def skew(v: np.ndarray) -> np.ndarray:
    """[..., 3] -> [..., 3, 3] cross-product matrices."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _coeffs(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sin(θ)/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³ with series near 0."""
    small = th < 1e-4
    t = np.where(small, 1.0, th)
    t2 = th * th
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def expm(v: np.ndarray) -> np.ndarray:
    """Rotation vectors [..., 3] to matrices (Rodrigues)."""
    th = np.sqrt(np.einsum("...i,...i->...", v, v))
    a, b, _ = _coeffs(th)
    K = skew(v)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def logm(R: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] to rotation vectors, robust for angles up to close to π."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) * 0.5, -1.0, 1.0)
    th = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    small = th < 1e-4
    s = np.sin(np.where(small, 1.0, th))
    f = np.where(small, 0.5 + th * th / 12.0, th / (2.0 * s))
    out = f[..., None] * w
    near = th > np.pi - 1e-3
    if np.any(near):  # element relative rotations never get here in practice; keep it exact anyway
        B = (R[near] + np.eye(3)) * 0.5
        idx = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        ax = B[np.arange(len(idx)), :, idx]
        ax /= np.linalg.norm(ax, axis=-1, keepdims=True)
        sgn = np.sign(np.einsum("...i,...i->...", ax, w[near]))
        out[near] = ax * (th[near] * np.where(sgn == 0, 1.0, sgn))[..., None]
    return out


def jac_right(v: np.ndarray) -> np.ndarray:
    """Right Jacobian of exp: exp(v + δ) = exp(v) exp(J_r(v) δ)."""
    th = np.sqrt(np.einsum("...i,...i->...", v, v))
    _, b, c = _coeffs(th)
    K = skew(v)
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)


def jac_left_inv(v: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian: exp(v + J_l⁻¹(v) w) = exp(w) exp(v) to first order."""
    th = np.sqrt(np.einsum("...i,...i->...", v, v))
    small = th < 1e-3
    t = np.where(small, 1.0, th)
    d = np.where(small, 1.0 / 12.0 + th * th / 720.0, 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
    K = skew(v)
    return np.eye(3) - 0.5 * K + d[..., None, None] * (K @ K)


def element_strain(xa, xb, Ra, Rb, length):
    """Strain ξ = [Cᵀ(r_b − r_a)/ℓ ; φ/ℓ] (not yet minus ξ₀) and the pieces its variation needs.

    Shapes: xa, xb [..., 3]; Ra, Rb [..., 3, 3]; length [...] broadcastable. Returns
    (xi [..., 6], psi, C, dr).
    """
    Q = np.swapaxes(Ra, -1, -2) @ Rb
    psi = logm(Q)
    C = Ra @ expm(0.5 * psi)
    dr = xb - xa
    gam = np.einsum("...ji,...j->...i", C, dr) / length[..., None]
    kap = psi / length[..., None]
    return np.concatenate([gam, kap], -1), psi, C, dr


def strain_matrix(Ra, psi, C, dr, length):
    """B = ∂ξ/∂q [..., 6, 12] for q = (δr_a, δθ_a, δr_b, δθ_b), spatial rotation increments."""
    shape = psi.shape[:-1]
    L = length[..., None, None]
    Jinv = jac_left_inv(psi) @ np.swapaxes(Ra, -1, -2)  # δψ = Jinv (δθ_b − δθ_a)
    Ct = np.swapaxes(C, -1, -2)
    # ω_c = δθ_a + ½ C J_r(ψ/2) δψ
    Hc = 0.5 * C @ jac_right(0.5 * psi) @ Jinv
    Sdr = Ct @ skew(dr)  # δΓ = Cᵀ(δr_b − δr_a + [dr]× ω_c)/ℓ
    B = np.zeros(shape + (6, 12))
    B[..., 0:3, 0:3] = -Ct / L
    B[..., 0:3, 6:9] = Ct / L
    B[..., 0:3, 3:6] = Sdr @ (np.eye(3) - Hc) / L
    B[..., 0:3, 9:12] = Sdr @ Hc / L
    B[..., 3:6, 3:6] = -Jinv / L
    B[..., 3:6, 9:12] = Jinv / L
    return B
