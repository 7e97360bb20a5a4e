"""Rod–holder contact: surface gap to bore, entry edge, hole bottom and holder face; log barrier; friction.

The holder is axisymmetric near the hole, so the gap of a rod sample point p (a sphere of the rod
radius) follows from its meridional coordinates (ρ = ‖(x, z)‖, y): inside the hole (y ≥ 0, ρ < R) the
nearest surface is the bore (R − ρ) or the bottom (depth − y); in front of the hole (y < 0, ρ < R) it is
the entry-edge circle; in front of the face (y < 0, ρ ≥ R, inside the block's x/z extent) it is the
face (−y). The distance is continuous with a continuous gradient across these regions.

Barrier: the IPC log barrier E(g) = −k_c (g − ĝ)² ln(g/ĝ) for 0 < g < ĝ (ĝ the activation distance),
zero beyond; E → ∞ as g → 0, so a converged state never penetrates.

Contact points: every node (a sphere of the rod radius; the distal one is the rod's rounded end) and,
per element, the chord point closest to the entry-edge circle (u* by Newton along the chord). Each
term is continuous in the configuration, so the summed barrier is too (no bumps between samples). For
chords inside the bore or in front of the face or bottom, the nodes are the closest points (the free
region is convex), so nodes suffice there.

Friction: Coulomb as an elastoplastic tangential spring per contact point. The spring stretch
(stored in the state; anchor a = committed position of the same material point − stretch) and the
normal force N are lagged from the last committed substep; the tangential slip
δ = P(p − a) sticks while k_t‖δ‖ ≤ μ N and otherwise slides with force μ N, where μ = μ_s for a point
that stuck at the last commit (break-away) and μ_d for one that slid (so a sliding point keeps sliding
at μ_d N until it stops, and a stuck one holds up to μ_s N; the law stays single-valued). Both
branches are gradients of convex potentials, so Newton sees a consistent (symmetric) tangent.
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
    axis = rho < 1e-12  # on the hole axis every radial direction is nearest; pick +x
    rs = np.maximum(rho, 1e-9)
    cx, cz = (
        np.where(axis, 1.0, x / np.maximum(rho, 1e-300)),
        np.where(axis, 0.0, z / np.maximum(rho, 1e-300)),
    )
    er = np.stack([cx, np.zeros_like(x), cz], -1)
    ephi = np.stack([-cz, np.zeros_like(x), cx], -1)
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
        H[m] = (I - np.einsum("...i,...j->...ij", nq, nq) - (R / rs[m])[:, None, None] * pp[m]) / dq[:, None, None]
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


def edge_gap(p: np.ndarray, h: HoleGeometry):
    """Surface gap of points to the entry-edge circle (ρ = R, y = 0), with its unit gradient and Hessian."""
    x, z = p[..., 0], p[..., 2]
    rho = np.sqrt(x * x + z * z)
    axis = rho < 1e-12
    rs = np.maximum(rho, 1e-9)
    cx = np.where(axis, 1.0, x / np.maximum(rho, 1e-300))
    cz = np.where(axis, 0.0, z / np.maximum(rho, 1e-300))
    er = np.stack([cx, np.zeros_like(x), cz], -1)
    ephi = np.stack([-cz, np.zeros_like(x), cx], -1)
    q = p - h.hole_radius * er
    dq = np.maximum(np.linalg.norm(q, axis=-1), 1e-12)
    nq = q / dq[..., None]
    pp = np.einsum("...i,...j->...ij", ephi, ephi)
    H = (np.eye(3) - np.einsum("...i,...j->...ij", nq, nq) - (h.hole_radius / rs)[..., None, None] * pp) / dq[
        ..., None, None
    ]
    return dq - h.rod_radius, nq, H


def edge_closest(xa: np.ndarray, xb: np.ndarray, h: HoleGeometry, iterations: int = 6) -> np.ndarray:
    """Parameter u* ∈ [0, 1] of the point of each chord [xa, xb] closest to the entry-edge circle.

    Newton on the squared distance (ρ(u) − R)² + y(u)², started where the chord crosses y = 0.
    """
    dy = xb[..., 1] - xa[..., 1]
    safe = np.where(np.abs(dy) > 1e-15, dy, 1e-15)
    u = np.clip(-xa[..., 1] / safe, 0.0, 1.0)
    qa = xa[..., [0, 2]]
    dq = xb[..., [0, 2]] - qa
    dq2 = np.einsum("...i,...i->...", dq, dq)
    for _ in range(iterations):
        q = qa + u[..., None] * dq
        rho = np.maximum(np.linalg.norm(q, axis=-1), 1e-12)
        r1 = np.einsum("...i,...i->...", q, dq) / rho
        r2 = (dq2 - r1 * r1) / rho
        y = xa[..., 1] + u * dy
        f1 = (rho - h.hole_radius) * r1 + y * dy
        f2 = r1 * r1 + (rho - h.hole_radius) * r2 + dy * dy
        step = np.where(f2 > 1e-18, f1 / np.where(f2 > 1e-18, f2, 1.0), 0.0)
        u = np.clip(u - step, 0.0, 1.0)
    return u


def contact_forces(
    p, g, n, Hg, anchors, normal_lag, slipping, k: float, ghat: float, k_t: float, mu_s: float, mu_d: float
):
    """Force on each contact point (−∇ of barrier + friction potentials), its Hessian, and diagnostics.

    ``g, n, Hg`` are the surface gap, its unit gradient and Hessian at the points ``p``; ``anchors``
    the friction anchors. Returns (force [..., 3], hessian [..., 3, 3], normal force [...], sliding
    [...] bool, potential energy [...], barrier derivative dE/dg [...]).
    """
    energy, d1, d2 = barrier(g, k, ghat)
    force = -d1[..., None] * n
    hess = d2[..., None, None] * np.einsum("...i,...j->...ij", n, n) + d1[..., None, None] * Hg
    fn = -d1
    fr = normal_lag > 0
    sliding = np.zeros(g.shape, bool)
    if np.any(fr):
        P = np.eye(3) - np.einsum("...i,...j->...ij", n, n)
        delta = np.einsum("...ij,...j->...i", P, p - anchors)
        dn = np.linalg.norm(delta, axis=-1)
        # a point that stuck at the last commit breaks away at μ_s N; one that slid keeps sliding at μ_d N
        mu = np.full(dn.shape, mu_s) if slipping is None else np.where(slipping, mu_d, mu_s)
        stick = k_t * dn <= mu * normal_lag
        sliding = fr & ~stick
        dh = delta / np.maximum(dn, 1e-30)[..., None]
        f_st = -k_t * delta
        f_sl = -(mu * normal_lag)[..., None] * dh
        h_st = k_t * P
        h_sl = (mu * normal_lag / np.maximum(dn, 1e-30))[..., None, None] * (P - np.einsum("...i,...j->...ij", dh, dh))
        e_fr = np.where(stick, 0.5 * k_t * dn**2, mu * normal_lag * dn - 0.5 * (mu * normal_lag) ** 2 / k_t)
        energy = energy + np.where(fr, e_fr, 0.0)
        ff = np.where(stick[..., None], f_st, f_sl)
        hf = np.where(stick[..., None, None], h_st, h_sl)
        force = force + np.where(fr[..., None], ff, 0.0)
        hess = hess + np.where(fr[..., None, None], hf, 0.0)
    return force, hess, fn, sliding, energy, d1


def commit_friction(p, anchors, normal_lag, n, fn, k_t: float, mu_s: float, mu_d: float, sliding, slipping):
    """Spring stretches p − anchor, lagged normal forces and slip flags for the next substep."""
    P = np.eye(3) - np.einsum("...i,...j->...ij", n, n)
    delta = np.einsum("...ij,...j->...i", P, p - anchors)
    dn = np.linalg.norm(delta, axis=-1)
    mu = np.full(dn.shape, mu_s) if slipping is None else np.where(slipping, mu_d, mu_s)
    slip_len = mu * normal_lag / k_t
    moved = p - (slip_len / np.maximum(dn, 1e-30))[..., None] * delta
    new = np.where(sliding[..., None], moved, anchors)
    fresh = (normal_lag <= 0) | (fn <= 0)
    new = np.where(fresh[..., None], p, new)
    return p - new, np.where(fn > 0, fn, 0.0), sliding & (fn > 0)
