"""Compiled (numba) element kernel: Eq. (1) strain, its variation, fibre section law and element tangent.

The same mathematics as :mod:`.kinematics` and :mod:`.section` (which stay as the readable numpy
reference and are tested against this kernel), written as scalar loops so that one call handles a
whole batch of rods without numpy's per-operation overhead. ``cache=True`` keeps the compiled code
between processes.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _mm(A, B):
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@njit(cache=True)
def _mtm(A, B):  # Aᵀ B
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]
    return C


@njit(cache=True)
def _skew(v):
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2] = -v[2], v[1]
    K[1, 0], K[1, 2] = v[2], -v[0]
    K[2, 0], K[2, 1] = -v[1], v[0]
    return K


@njit(cache=True)
def _coeffs(th):
    t2 = th * th
    if th < 1e-4:
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    s, c = np.sin(th), np.cos(th)
    return s / th, (1.0 - c) / t2, (th - s) / (t2 * th)


@njit(cache=True)
def expm3(v):
    """Rodrigues' formula for one rotation vector."""
    th = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    a, b, _ = _coeffs(th)
    K = _skew(v)
    K2 = _mm(K, K)
    R = a * K + b * K2
    for i in range(3):
        R[i, i] += 1.0
    return R


@njit(cache=True)
def logm3(R):
    """Rotation vector of one rotation matrix (angle below π)."""
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5
    cos = min(1.0, max(-1.0, cos))
    th = np.arccos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-4:
        f = 0.5 + th * th / 12.0
    elif th > np.pi - 1e-3:
        # axis from the symmetric part (w is ill-conditioned near π)
        B = (R + np.eye(3)) * 0.5
        k = 0
        for i in range(1, 3):
            if B[i, i] > B[k, k]:
                k = i
        ax = B[:, k] / np.sqrt(B[0, k] ** 2 + B[1, k] ** 2 + B[2, k] ** 2)
        sg = 1.0 if ax[0] * w[0] + ax[1] * w[1] + ax[2] * w[2] >= 0 else -1.0
        return ax * th * sg
    else:
        f = th / (2.0 * np.sin(th))
    return f * w


@njit(cache=True)
def section(strain, eps_p, fx, fz, fw, E, H, sy, GA, GJ, plastic, want_D=True):
    """Stress resultants [6], tangent [6, 6] (if ``want_D``), updated fibre plastic strains, energy density."""
    nf = fx.shape[0]
    sig = np.zeros(6)
    D = np.zeros((6, 6))
    ep_new = np.empty(nf)
    Et_ = E * H / (E + H)
    energy = 0.5 * GA * (strain[0] ** 2 + strain[2] ** 2) + 0.5 * GJ * strain[4] ** 2
    sig[0] = GA * strain[0]
    sig[2] = GA * strain[2]
    sig[4] = GJ * strain[4]
    D[0, 0] = GA
    D[2, 2] = GA
    D[4, 4] = GJ
    for f in range(nf):
        b0, b1, b2 = 1.0, -fz[f], fx[f]
        eps = strain[1] + strain[5] * fx[f] - strain[3] * fz[f]
        s_tr = E * (eps - eps_p[f])
        et = E
        dep = 0.0
        if plastic:
            xi = s_tr - H * eps_p[f]
            over = abs(xi) - sy
            if over > 1e-9 * sy:  # on the yield surface at the start of a step: elastic tangent
                dep = over / (E + H) * (1.0 if xi > 0 else -1.0)
                et = Et_
        s = s_tr - E * dep
        ep = eps_p[f] + dep
        ep_new[f] = ep
        w = fw[f]
        energy += w * (0.5 * E * (eps - ep) ** 2)
        if plastic:
            energy += w * (0.5 * H * ep * ep + sy * abs(dep))
        sig[1] += w * s * b0
        sig[3] += w * s * b1
        sig[5] += w * s * b2
        if want_D:
            we = w * et
            D[1, 1] += we
            D[1, 3] += we * b1
            D[1, 5] += we * b2
            D[3, 3] += we * b1 * b1
            D[3, 5] += we * b1 * b2
            D[5, 5] += we * b2 * b2
    if want_D:
        D[3, 1], D[5, 1], D[5, 3] = D[1, 3], D[1, 5], D[3, 5]
    return sig, D, ep_new, energy


@njit(cache=True)
def elements(x, R, ell, xi0, eps_p, fx, fz, fw, E, H, sy, GA, GJ, plastic, want_K, h_t, h_r):
    """Forces [b, E, 12], tangents [b, E, 12, 12] (if ``want_K``), strains, stresses, plastic strains
    and the stored + dissipated energy [b] of every element of a batch of rods.

    K = ℓ Bᵀ D B (D the consistent section tangent) + the geometric part ∂(ℓ Bᵀ)/∂q σ, analytic in
    the translation columns and by forward differences of the exact B in the rotation columns.
    """
    nb, n = x.shape[0], x.shape[1]
    ne = n - 1
    nf = fx.shape[0]
    fe = np.zeros((nb, ne, 12))
    Ke = np.zeros((nb, ne, 12, 12)) if want_K else np.zeros((1, 1, 12, 12))
    strain_out = np.zeros((nb, ne, 6))
    stress_out = np.zeros((nb, ne, 6))
    ep_out = np.zeros((nb, ne, nf))
    energy = np.zeros(nb)
    scale = np.zeros(nb)
    xi = np.empty(6)
    B = np.empty((6, 12))
    C = np.empty((3, 3))
    Hc = np.empty((3, 3))
    xi2 = np.empty(6)
    B2 = np.empty((6, 12))
    C2 = np.empty((3, 3))
    H2 = np.empty((3, 3))
    W = np.empty((8, 3, 3))
    Ep = np.empty((3, 3))
    Rp = np.empty((3, 3))
    for ib in range(nb):
        ft, fr = 0.0, 0.0
        for e in range(ne):
            L = ell[e]
            strain_and_B_into(x[ib, e], x[ib, e + 1], R[ib, e], R[ib, e + 1], L, xi, B, C, Hc, W)
            st = xi - xi0[e]
            sig, D, ep, en = section(st, eps_p[ib, e], fx, fz, fw, E, H, sy, GA, GJ, plastic, want_K)
            strain_out[ib, e] = st
            stress_out[ib, e] = sig
            ep_out[ib, e] = ep
            energy[ib] += en * L
            for p in range(12):
                acc = 0.0
                for k in range(6):
                    acc += B[k, p] * sig[k]
                fe[ib, e, p] = acc * L
                if p % 6 < 3:
                    ft = max(ft, abs(fe[ib, e, p]))
                else:
                    fr = max(fr, abs(fe[ib, e, p]))
            if want_K:
                # material part ℓ Bᵀ D B
                DB = np.zeros((6, 12))
                for i in range(6):
                    for q in range(12):
                        acc = 0.0
                        for k in range(6):
                            acc += D[i, k] * B[k, q]
                        DB[i, q] = acc
                for p in range(12):
                    for q in range(12):
                        acc = 0.0
                        for k in range(6):
                            acc += B[k, p] * DB[k, q]
                        Ke[ib, e, p, q] = acc * L
                # geometric part, translation columns (analytic): f_θa = (I − Hc)ᵀ (n × dr), f_θb = Hcᵀ (n × dr)
                # with n = C σ_Γ, so ∂/∂x_b = [(I − Hc)ᵀ; Hcᵀ] [n]× and ∂/∂x_a is its negative
                nvec = np.zeros(3)
                for i in range(3):
                    nvec[i] = C[i, 0] * sig[0] + C[i, 1] * sig[1] + C[i, 2] * sig[2]
                Nx = _skew(nvec)
                Ga = _mtm(-Hc, Nx) + Nx  # (I − Hc)ᵀ [n]×
                Gb = _mtm(Hc, Nx)
                for i in range(3):
                    for j in range(3):
                        Ke[ib, e, 3 + i, 6 + j] += Ga[i, j]
                        Ke[ib, e, 3 + i, j] -= Ga[i, j]
                        Ke[ib, e, 9 + i, 6 + j] += Gb[i, j]
                        Ke[ib, e, 9 + i, j] -= Gb[i, j]
                # geometric part, θ_b columns: forward differences of Bᵀσ at fixed σ (exact B)
                Gb_fd = np.zeros((12, 3))
                for c in range(3):
                    _expm_i(h_r if c == 0 else 0.0, h_r if c == 1 else 0.0, h_r if c == 2 else 0.0, Ep)
                    _mm_i(Ep, R[ib, e + 1], Rp)
                    strain_and_B_into(x[ib, e], x[ib, e + 1], R[ib, e], Rp, L, xi2, B2, C2, H2, W)
                    for p in range(12):
                        acc = 0.0
                        for k in range(6):
                            acc += (B2[k, p] - B[k, p]) * sig[k]
                        Gb_fd[p, c] = acc * L / h_r
                # θ_a columns from the rotation of both frames together (analytic): the strain is unchanged
                # and C → e^ω C, Jinv → Jinv e^{−ω}, Hc → e^ω Hc e^{−ω}; with n = Cσ_Γ, m = n × dr and
                # j = Jinvᵀσ_κ the derivative of f = ℓBᵀσ along ω is, per row block,
                #   x_a: [n]×,  x_b: −[n]×,
                #   θ_a: (I − Hcᵀ)[dr]×[n]× + [Hcᵀm]× − Hcᵀ[m]× + [j]×,  θ_b: the Hc terms negated, −[j]×
                # and ∂f/∂θ_a = (that) − ∂f/∂θ_b.
                d0 = x[ib, e + 1, 0] - x[ib, e, 0]
                d1 = x[ib, e + 1, 1] - x[ib, e, 1]
                d2 = x[ib, e + 1, 2] - x[ib, e, 2]
                m = np.array([nvec[1] * d2 - nvec[2] * d1, nvec[2] * d0 - nvec[0] * d2, nvec[0] * d1 - nvec[1] * d0])
                jv = np.zeros(3)
                for i in range(3):
                    jv[i] = B[3, 9 + i] * L * sig[3] + B[4, 9 + i] * L * sig[4] + B[5, 9 + i] * L * sig[5]
                Dx = _skew(np.array([d0, d1, d2]))
                DN = _mm(Dx, Nx)  # [dr]×[n]×
                HtDN = _mtm(Hc, DN)  # Hcᵀ[dr]×[n]×
                Hm = np.zeros(3)
                for i in range(3):
                    Hm[i] = Hc[0, i] * m[0] + Hc[1, i] * m[1] + Hc[2, i] * m[2]
                HmX = _skew(Hm)
                HtMx = _mtm(Hc, _skew(m))
                Jx = _skew(jv)
                for i in range(3):
                    for c in range(3):
                        Ke[ib, e, i, 3 + c] += Nx[i, c] - Gb_fd[i, c]
                        Ke[ib, e, 6 + i, 3 + c] += -Nx[i, c] - Gb_fd[6 + i, c]
                        hc_terms = HmX[i, c] - HtMx[i, c]
                        rig_a = DN[i, c] - HtDN[i, c] + hc_terms + Jx[i, c]
                        rig_b = HtDN[i, c] - hc_terms - Jx[i, c]
                        Ke[ib, e, 3 + i, 3 + c] += rig_a - Gb_fd[3 + i, c]
                        Ke[ib, e, 9 + i, 3 + c] += rig_b - Gb_fd[9 + i, c]
                for p in range(12):
                    for c in range(3):
                        Ke[ib, e, p, 9 + c] += Gb_fd[p, c]
        scale[ib] = ft + fr / (ell.sum() / ne)
    return fe, Ke, strain_out, stress_out, ep_out, energy, scale


# ---------------------------------------------------------------------------------------------- contact
@njit(cache=True)
def _outer(a, b):
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = a[i] * b[j]
    return M


@njit(cache=True)
def _radial(p):
    rho = np.sqrt(p[0] * p[0] + p[2] * p[2])
    if rho < 1e-12:
        er = np.array([1.0, 0.0, 0.0])
    else:
        er = np.array([p[0] / rho, 0.0, p[2] / rho])
    ephi = np.array([-er[2], 0.0, er[0]])
    return rho, er, ephi


@njit(cache=True)
def _edge_gap(p, Rh, r):
    rho, er, ephi = _radial(p)
    q = p - Rh * er
    dq = max(np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2), 1e-12)
    nq = q / dq
    H = -_outer(nq, nq) - (Rh / max(rho, 1e-9)) * _outer(ephi, ephi)
    for i in range(3):
        H[i, i] += 1.0
    # Hessian = (t tᵀ + (1 − R/ρ) e_φ e_φᵀ)/|q|; its negative semidefinite part (see _point)
    Hn = (min(0.0, 1.0 - Rh / max(rho, 1e-9)) / dq) * _outer(ephi, ephi)
    return dq - r, nq, H / dq, Hn


@njit(cache=True)
def _surface_gap(p, Rh, depth, hw, r):
    """Same regions as contact.surface_gap, for one point."""
    rho, er, ephi = _radial(p)
    y = p[1]
    n = np.zeros(3)
    H = np.zeros((3, 3))
    inside_r = rho < Rh
    front = y < 0
    in_block = abs(p[0]) <= hw and abs(p[2]) <= hw
    if inside_r and not front:
        gb, gd = Rh - rho, depth - y
        if gb <= gd:
            n = -er
            H = -_outer(ephi, ephi) / max(rho, 1e-9)
            return gb - r, n, H, H
        n[1] = -1.0
        return gd - r, n, H, H
    if inside_r and front:
        return _edge_gap(p, Rh, r)
    if in_block and front:
        n[1] = -1.0
        return -y - r, n, H, H
    if in_block:
        n[1] = -1.0
        return -min(rho - Rh, y) - 1e-9 - r, n, H, H
    return np.inf, n, H, H


@njit(cache=True)
def _edge_closest(xa, xb, Rh):
    dy = xb[1] - xa[1]
    u = -xa[1] / dy if abs(dy) > 1e-15 else -xa[1] / 1e-15
    u = min(1.0, max(0.0, u))
    qa0, qa1 = xa[0], xa[2]
    d0, d1 = xb[0] - xa[0], xb[2] - xa[2]
    dq2 = d0 * d0 + d1 * d1
    for _ in range(6):
        q0, q1 = qa0 + u * d0, qa1 + u * d1
        rho = max(np.sqrt(q0 * q0 + q1 * q1), 1e-12)
        r1 = (q0 * d0 + q1 * d1) / rho
        r2 = (dq2 - r1 * r1) / rho
        y = xa[1] + u * dy
        f1 = (rho - Rh) * r1 + y * dy
        f2 = r1 * r1 + (rho - Rh) * r2 + dy * dy
        step = f1 / f2 if f2 > 1e-18 else 0.0
        u = min(1.0, max(0.0, u - step))
    return u


@njit(cache=True)
def _barrier(g, k, ghat):
    if g <= 0:
        return np.inf, 0.0, 0.0
    if g >= ghat:
        return 0.0, 0.0, 0.0
    d = g - ghat
    lg = np.log(g / ghat)
    return -k * d * d * lg, -k * (2.0 * d * lg + d * d / g), -k * (2.0 * lg + 4.0 * d / g - d * d / (g * g))


@njit(cache=True)
def _point(p, pn, stretch, nl, slipping, g, n, Hg, k, ghat, kt, mus, mud, friction):
    """Force, Hessian, energy, normal force, sliding flag, barrier slope and anchor of one contact point.

    ``Hg`` is the gap Hessian used in the Newton matrix: its negative semidefinite part when contact
    Hessians are projected (E' ≤ 0 and E'' ≥ 0, so the barrier Hessian is then positive semidefinite).
    """
    e, d1, d2 = _barrier(g, k, ghat)
    f = -d1 * n
    H = d2 * _outer(n, n) + d1 * Hg
    anchor = pn - stretch
    sliding = False
    if friction and nl > 0:
        P = -_outer(n, n)
        for i in range(3):
            P[i, i] += 1.0
        dpa = p - anchor
        delta = np.zeros(3)
        for i in range(3):
            delta[i] = P[i, 0] * dpa[0] + P[i, 1] * dpa[1] + P[i, 2] * dpa[2]
        dn = np.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
        mu = mud if slipping else mus
        if kt * dn <= mu * nl:
            f = f - kt * delta
            H = H + kt * P
            e += 0.5 * kt * dn * dn
        else:
            sliding = True
            dh = delta / max(dn, 1e-30)
            f = f - mu * nl * dh
            H = H + (mu * nl / max(dn, 1e-30)) * (P - _outer(dh, dh))
            e += mu * nl * dn - 0.5 * (mu * nl) ** 2 / kt
    return f, H, e, -d1, sliding, d1, anchor


@njit(cache=True)
def contact(
    x, xn, stretch, normal_lag, slipping, fixed, Rh, depth, hw, r, k, ghat, kt, mus, mud, friction, project, want_K
):
    """Contact at the nodes (spheres) and at each chord's point closest to the entry edge, for a batch.

    Returns the force on every node [b, n, 3], element Hessians [b, E, 12, 12], energy [b], and per
    contact point (nodes first, then one per element): gap, normal force, sliding flag, normal, position,
    anchor; plus per member the summed contact force, minimum gap, feasibility and active count.
    """
    nb, n = x.shape[0], x.shape[1]
    ne = n - 1
    S = n + ne
    Fn = np.zeros((nb, n, 3))
    Kc = np.zeros((nb, ne, 12, 12)) if want_K else np.zeros((1, 1, 12, 12))
    energy = np.zeros(nb)
    g_out = np.full((nb, S), np.inf)
    fn_out = np.zeros((nb, S))
    sl_out = np.zeros((nb, S), np.bool_)
    n_out = np.zeros((nb, S, 3))
    p_out = np.zeros((nb, S, 3))
    a_out = np.zeros((nb, S, 3))
    fsum = np.zeros((nb, 3))
    gmin = np.full(nb, np.inf)
    feas = np.ones(nb, np.bool_)
    count = np.zeros(nb, np.int64)
    for ib in range(nb):
        for s in range(S):
            if s < n:  # node sample, attached to element min(s, ne - 1)
                e = min(s, ne - 1)
                u = 0.0 if s < ne else 1.0
                p = x[ib, s].copy()
                pn = xn[ib, s].copy()
                g, nv, Hg, Hn = _surface_gap(p, Rh, depth, hw, r)
            else:
                e = s - n
                u = _edge_closest(x[ib, e], x[ib, e + 1], Rh)
                p = (1 - u) * x[ib, e] + u * x[ib, e + 1]
                pn = (1 - u) * xn[ib, e] + u * xn[ib, e + 1]
                g, nv, Hg, Hn = _edge_gap(p, Rh, r)
            free = not (fixed[ib, e] and fixed[ib, e + 1])
            p_out[ib, s] = p
            n_out[ib, s] = nv
            g_out[ib, s] = g if free else np.inf
            if not free:
                a_out[ib, s] = pn - stretch[ib, s]
                continue
            if g < gmin[ib]:
                gmin[ib] = g
            if not (g > 0):
                feas[ib] = False
                energy[ib] = np.inf
                continue
            if g >= ghat and normal_lag[ib, s] <= 0:
                a_out[ib, s] = pn - stretch[ib, s]
                continue
            f, H, en, fnv, sliding, d1, anchor = _point(
                p,
                pn,
                stretch[ib, s],
                normal_lag[ib, s],
                slipping[ib, s],
                g,
                nv,
                Hn if project else Hg,
                k,
                ghat,
                kt,
                mus,
                mud,
                friction,
            )
            a_out[ib, s] = anchor
            energy[ib] += en
            fn_out[ib, s] = fnv
            sl_out[ib, s] = sliding
            if g < ghat:
                count[ib] += 1
            for i in range(3):
                fsum[ib, i] += f[i]
                Fn[ib, e, i] += (1 - u) * f[i]
                Fn[ib, e + 1, i] += u * f[i]
            if want_K:
                for i in range(3):
                    for j in range(3):
                        Kc[ib, e, i, j] += (1 - u) * (1 - u) * H[i, j]
                        Kc[ib, e, i, 6 + j] += (1 - u) * u * H[i, j]
                        Kc[ib, e, 6 + i, j] += u * (1 - u) * H[i, j]
                        Kc[ib, e, 6 + i, 6 + j] += u * u * H[i, j]
                if s >= n and 0 < u < 1 and d1 != 0:
                    # the closest point slides along the chord: −E'(g) c cᵀ / (tᵀ H_d t)
                    t = x[ib, e + 1] - x[ib, e]
                    Ht = np.zeros(3)
                    for i in range(3):
                        Ht[i] = Hg[i, 0] * t[0] + Hg[i, 1] * t[1] + Hg[i, 2] * t[2]
                    kap = t[0] * Ht[0] + t[1] * Ht[1] + t[2] * Ht[2]
                    if kap > 1e-12 * (t[0] ** 2 + t[1] ** 2 + t[2] ** 2):
                        c = np.empty(6)
                        for i in range(3):
                            c[i] = (1 - u) * Ht[i] - nv[i]
                            c[3 + i] = u * Ht[i] + nv[i]
                        coef = -d1 / kap
                        for i in range(6):
                            ii = i if i < 3 else i + 3
                            for j in range(6):
                                jj = j if j < 3 else j + 3
                                Kc[ib, e, ii, jj] += coef * c[i] * c[j]
    return Fn, Kc, energy, g_out, fn_out, sl_out, n_out, p_out, a_out, fsum, gmin, feas, count


# ---------------------------------------------------------------------------------------------- assembly
@njit(cache=True)
def band_matrix(Ke, fixed, diag, Is, fixed_columns, bw):
    """Banded Newton matrix [2·bw+1, b·6n] of a batch: element blocks, diagonal terms, rotary inertia.

    Rows of prescribed nodes become identity rows; their columns are dropped unless ``fixed_columns``.
    ``Is`` [b, n, 3, 3] (rotary inertia blocks) may be empty (statics).
    """
    nb, ne = Ke.shape[0], Ke.shape[1]
    n = ne + 1
    dofs = 6 * n
    ab = np.zeros((2 * bw + 1, nb * dofs))
    for ib in range(nb):
        off = ib * dofs
        for e in range(ne):
            for p in range(12):
                node_p = e + p // 6
                if fixed[ib, node_p]:
                    continue
                i = off + 6 * e + p
                for q in range(12):
                    node_q = e + q // 6
                    if fixed[ib, node_q] and not fixed_columns:
                        continue
                    j = off + 6 * e + q
                    ab[bw + i - j, j] += Ke[ib, e, p, q]
        for k in range(n):
            for d in range(6):
                i = off + 6 * k + d
                if fixed[ib, k]:
                    ab[bw, i] += 1.0
                else:
                    ab[bw, i] += diag[ib, k, d]
            if Is.shape[0] > 0 and not fixed[ib, k]:
                for a in range(3):
                    for c in range(3):
                        i = off + 6 * k + 3 + a
                        j = off + 6 * k + 3 + c
                        ab[bw + i - j, j] += Is[ib, k, a, c]
    return ab


@njit(cache=True)
def inertia(x, R, xn, Rn, vn, wn, mass, rot_inertia, dt, damping):
    """Backward-Euler inertia and mass-proportional damping: forces [b, n, 6], energy [b], the
    translational diagonal [b, n] and the rotary blocks [b, n, 3, 3] of the Newton matrix."""
    nb, n = x.shape[0], x.shape[1]
    F = np.zeros((nb, n, 6))
    energy = np.zeros(nb)
    c = 1.0 / dt**2 + damping / dt
    Is_out = np.zeros((nb, n, 3, 3))
    for ib in range(nb):
        for k in range(n):
            m = mass[k]
            for i in range(3):
                vnew = (x[ib, k, i] - xn[ib, k, i]) / dt
                F[ib, k, i] = m * ((vnew - vn[ib, k, i]) / dt + damping * vnew)
                dx = x[ib, k, i] - xn[ib, k, i] - dt * vn[ib, k, i]
                energy[ib] += 0.5 / dt**2 * m * dx * dx + 0.5 * damping / dt * m * (x[ib, k, i] - xn[ib, k, i]) ** 2
            Rk = R[ib, k]
            Rnk = Rn[ib, k]
            RRt = np.empty((3, 3))
            for i in range(3):
                for j in range(3):
                    RRt[i, j] = Rk[i, 0] * Rnk[j, 0] + Rk[i, 1] * Rnk[j, 1] + Rk[i, 2] * Rnk[j, 2]
            th = logm3(RRt)
            Is = np.zeros((3, 3))
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for a in range(3):
                        acc += Rnk[i, a] * rot_inertia[k, a] * Rnk[j, a]
                    Is[i, j] = acc
            for i in range(3):
                acc = 0.0
                acc2 = 0.0
                for j in range(3):
                    wnew = th[j] / dt
                    acc += Is[i, j] * ((wnew - wn[ib, k, j]) / dt + damping * wnew)
                    acc2 += Is[i, j] * (0.5 * c * th[j] - wn[ib, k, j] / dt)
                F[ib, k, 3 + i] = acc
                energy[ib] += th[i] * acc2
                for j in range(3):
                    Is_out[ib, k, i, j] = Is[i, j] * c
    return F, energy, Is_out


# ------------------------------------------------------------------ allocation-free strain variation
@njit(cache=True, inline="always")
def _mm_i(A, B, C):
    for i in range(3):
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        for j in range(3):
            C[i, j] = a0 * B[0, j] + a1 * B[1, j] + a2 * B[2, j]


@njit(cache=True, inline="always")
def _expm_i(v0, v1, v2, R):
    th = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    a, b, _ = _coeffs(th)
    # R = I + a K + b K², K² = v vᵀ − θ² I
    R[0, 0] = 1.0 + b * (v0 * v0 - th * th)
    R[1, 1] = 1.0 + b * (v1 * v1 - th * th)
    R[2, 2] = 1.0 + b * (v2 * v2 - th * th)
    R[0, 1] = -a * v2 + b * v0 * v1
    R[1, 0] = a * v2 + b * v0 * v1
    R[0, 2] = a * v1 + b * v0 * v2
    R[2, 0] = -a * v1 + b * v0 * v2
    R[1, 2] = -a * v0 + b * v1 * v2
    R[2, 1] = a * v0 + b * v1 * v2


@njit(cache=True, inline="always")
def _lincomb_i(c0, c1, c2, v0, v1, v2, J):
    """J = c0 I + c1 K + c2 K² for K = [v]×."""
    t2 = v0 * v0 + v1 * v1 + v2 * v2
    J[0, 0] = c0 + c2 * (v0 * v0 - t2)
    J[1, 1] = c0 + c2 * (v1 * v1 - t2)
    J[2, 2] = c0 + c2 * (v2 * v2 - t2)
    J[0, 1] = -c1 * v2 + c2 * v0 * v1
    J[1, 0] = c1 * v2 + c2 * v0 * v1
    J[0, 2] = c1 * v1 + c2 * v0 * v2
    J[2, 0] = -c1 * v1 + c2 * v0 * v2
    J[1, 2] = -c1 * v0 + c2 * v1 * v2
    J[2, 1] = c1 * v0 + c2 * v1 * v2


@njit(cache=True)
def strain_and_B_into(xa, xb, Ra, Rb, ell, xi, B, C, Hc, W):
    """Eq. (1) strain ξ (not minus ξ₀) and B = ∂ξ/∂q of one element, written into ``xi`` [6], ``B`` [6, 12],
    the midpoint frame ``C`` and ``Hc`` = ½ C J_r(ψ/2) J_l⁻¹(ψ) R_aᵀ; W [8, 3, 3] is scratch space.

    Same mathematics as :func:`.kinematics.element_strain` / :func:`.kinematics.strain_matrix`.
    """
    Q, E2, JL, Jinv, T1, Sdr, A1, A2 = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7]
    for i in range(3):
        for j in range(3):
            Q[i, j] = Ra[0, i] * Rb[0, j] + Ra[1, i] * Rb[1, j] + Ra[2, i] * Rb[2, j]
    psi = logm3(Q)
    p0, p1, p2 = psi[0], psi[1], psi[2]
    _expm_i(0.5 * p0, 0.5 * p1, 0.5 * p2, E2)
    _mm_i(Ra, E2, C)
    d0, d1, d2 = xb[0] - xa[0], xb[1] - xa[1], xb[2] - xa[2]
    for i in range(3):
        xi[i] = (C[0, i] * d0 + C[1, i] * d1 + C[2, i] * d2) / ell
        xi[3 + i] = psi[i] / ell
    th = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if th < 1e-3:
        dl = 1.0 / 12.0 + th * th / 720.0
    else:
        dl = 1.0 / (th * th) - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th))
    _lincomb_i(1.0, -0.5, dl, p0, p1, p2, JL)  # J_l⁻¹(ψ)
    for i in range(3):
        for j in range(3):
            Jinv[i, j] = JL[i, 0] * Ra[j, 0] + JL[i, 1] * Ra[j, 1] + JL[i, 2] * Ra[j, 2]
    _, bh, ch = _coeffs(0.5 * th)
    _lincomb_i(1.0, -bh, ch, 0.5 * p0, 0.5 * p1, 0.5 * p2, E2)  # J_r(ψ/2)
    _mm_i(C, E2, T1)
    _mm_i(T1, Jinv, Hc)
    for i in range(3):
        for j in range(3):
            Hc[i, j] *= 0.5
    # Sdr = Cᵀ [dr]×
    for i in range(3):
        c0, c1, c2 = C[0, i], C[1, i], C[2, i]
        Sdr[i, 0] = c1 * d2 - c2 * d1
        Sdr[i, 1] = c2 * d0 - c0 * d2
        Sdr[i, 2] = c0 * d1 - c1 * d0
    _mm_i(Sdr, Hc, A2)
    inv = 1.0 / ell
    for i in range(3):
        for j in range(3):
            A1[i, j] = Sdr[i, j] - A2[i, j]
            B[i, j] = -C[j, i] * inv
            B[i, 6 + j] = C[j, i] * inv
            B[i, 3 + j] = A1[i, j] * inv
            B[i, 9 + j] = A2[i, j] * inv
            B[3 + i, j] = 0.0
            B[3 + i, 6 + j] = 0.0
            B[3 + i, 3 + j] = -Jinv[i, j] * inv
            B[3 + i, 9 + j] = Jinv[i, j] * inv
