"""Rod–holder contact: surface gap to bore, entry edge, hole bottom and holder face; log barrier; friction.

The holder is axisymmetric near the hole, so the gap of a rod sample point p (a sphere of the rod
radius) follows from its meridional coordinates (ρ = ‖(x, z)‖, y): inside the hole (y ≥ 0, ρ < R) the
nearest surface is the bore (R − ρ) or the bottom (depth − y); in front of the hole (y < 0, ρ < R) it is
the entry-edge circle; in front of the face (y < 0, ρ ≥ R, inside the block's x/z extent) it is the
face (−y). The distance is continuous with a continuous gradient across these regions.

Barrier: the IPC log barrier E(g) = −k_c (g − ĝ)² ln(g/ĝ) for 0 < g < ĝ (ĝ the activation distance),
zero beyond; E → ∞ as g → 0, so a converged state never penetrates.

Friction: Coulomb as an elastoplastic tangential spring per sample point. The anchor a (stored in the
state) and the normal force N are lagged from the last committed substep; the tangential slip
δ = P(p − a) sticks while k_t‖δ‖ ≤ μ_s N and otherwise slides with force μ_d N. Both branches are
gradients of convex potentials, so Newton sees a consistent (symmetric) tangent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INFEASIBLE = -1.0


@dataclass(frozen=True)
class HoleGeometry:
    """Holder geometry in metres: hole radius, depth, block half-width; rod radius."""

    hole_radius: float
    depth: float
    half_width: float
    rod_radius: float


def surface_gap(p: np.ndarray, h: HoleGeometry):
    """Gap g [...], unit gradient n [..., 3] and Hessian [..., 3, 3] of the surface gap at points p.

    Points with no surface in reach get g = +inf; points inside the holder get g < 0.
    """
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    rho = np.sqrt(x * x + z * z)
    rs = np.maximum(rho, 1e-12)
    er = np.stack([x / rs, np.zeros_like(x), z / rs], -1)
    ephi = np.stack([-z / rs, np.zeros_like(x), x / rs], -1)
    ey = np.zeros(p.shape)
    ey[..., 1] = 1.0
    R = h.hole_radius
    inside_r = rho < R
    front = y < 0
    in_block = (np.abs(x) <= h.half_width) & (np.abs(z) <= h.half_width)
    g = np.full(x.shape, np.inf)
    n = np.zeros(p.shape)
    H = np.zeros(p.shape + (3,))
    pp = np.einsum("...i,...j->...ij", ephi, ephi)

    # bore and bottom (inside the hole)
    m = inside_r & ~front
    if np.any(m):
        gb = R - rho[m]
        gd = h.depth - y[m]
        use_b = gb <= gd
        g[m] = np.where(use_b, gb, gd)
        n[m] = np.where(use_b[:, None], -er[m], -ey[m])
        H[m] = np.where(use_b[:, None, None], -pp[m] / rs[m][:, None, None], 0.0)
    # entry edge (in front of the hole, within its radius)
    m = inside_r & front
    if np.any(m):
        q = p[m] - R * er[m]
        dq = np.maximum(np.linalg.norm(q, axis=-1), 1e-12)
        nq = q / dq[:, None]
        g[m] = dq
        n[m] = nq
        I = np.eye(3)
        H[m] = (I - np.einsum("...i,...j->...ij", nq, nq) - (R / rs[m])[:, None, None] * pp[m]) / dq[
            :, None, None
        ]
    # holder face
    m = ~inside_r & front & in_block
    if np.any(m):
        g[m] = -y[m]
        n[m] = -ey[m]
    # inside the solid
    m = ~inside_r & ~front & in_block
    if np.any(m):
        g[m] = -np.minimum(rho[m] - R, y[m]) - 1e-9
        n[m] = -ey[m]
    g = g - h.rod_radius
    return g, n, H


def barrier(g: np.ndarray, k: float, ghat: float):
    """Energy, first and second derivative of the log barrier in g (zero for g ≥ ĝ, inf for g ≤ 0)."""
    act = (g < ghat) & (g > 0)
    gs = np.where(act, g, ghat)
    d = gs - ghat
    lg = np.log(gs / ghat)
    e = np.where(act, -k * d * d * lg, 0.0)
    d1 = np.where(act, -k * (2.0 * d * lg + d * d / gs), 0.0)
    d2 = np.where(act, -k * (2.0 * lg + 4.0 * d / gs - d * d / (gs * gs)), 0.0)
    e = np.where(g <= 0, np.inf, e)
    return e, d1, d2


def contact_forces(
    p, anchors, normal_lag, h: HoleGeometry, k: float, ghat: float, k_t: float, mu_s: float, mu_d: float
):
    """Force on each sample point (−∇ of barrier + friction potentials), its Hessian, and diagnostics.

    Returns (force [..., 3], hessian [..., 3, 3], g [...], normal force [...], sliding [...] bool,
    normal unit vectors [..., 3]).
    """
    g, n, Hg = surface_gap(p, h)
    _, d1, d2 = barrier(g, k, ghat)
    force = -d1[..., None] * n
    hess = d2[..., None, None] * np.einsum("...i,...j->...ij", n, n) + d1[..., None, None] * Hg
    fn = -d1
    # friction (lagged normal force and anchors)
    fr = normal_lag > 0
    sliding = np.zeros(g.shape, bool)
    if np.any(fr):
        P = np.eye(3) - np.einsum("...i,...j->...ij", n, n)
        delta = np.einsum("...ij,...j->...i", P, p - anchors)
        dn = np.linalg.norm(delta, axis=-1)
        stick = k_t * dn <= mu_s * normal_lag
        sliding = fr & ~stick
        dh = delta / np.maximum(dn, 1e-30)[..., None]
        f_st = -k_t * delta
        f_sl = -(mu_d * normal_lag)[..., None] * dh
        h_st = k_t * P
        h_sl = (mu_d * normal_lag / np.maximum(dn, 1e-30))[..., None, None] * (
            P - np.einsum("...i,...j->...ij", dh, dh)
        )
        ff = np.where(stick[..., None], f_st, f_sl)
        hf = np.where(stick[..., None, None], h_st, h_sl)
        force = force + np.where(fr[..., None], ff, 0.0)
        hess = hess + np.where(fr[..., None, None], hf, 0.0)
    return force, hess, g, fn, sliding, n


def commit_anchors(p, anchors, normal_lag, n, fn, k_t: float, mu_d: float, sliding):
    """Anchors and lagged normal forces for the next substep after a converged one."""
    P = np.eye(3) - np.einsum("...i,...j->...ij", n, n)
    delta = np.einsum("...ij,...j->...i", P, p - anchors)
    dn = np.linalg.norm(delta, axis=-1)
    slip_len = mu_d * normal_lag / k_t
    moved = p - (slip_len / np.maximum(dn, 1e-30))[..., None] * delta
    new = np.where(sliding[..., None], moved, anchors)
    fresh = (normal_lag <= 0) | (fn <= 0)
    new = np.where(fresh[..., None], p, new)
    return new, np.where(fn > 0, fn, 0.0)
