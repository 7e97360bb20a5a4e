"""Compiled backward-Euler Newton solve of one substep for a batch of rods (the dynamics hot path).

The same algorithm as :func:`.solver.newton` (which stays the reference and serves statics and the
numpy path): residual and banded Newton matrix from the kernels of :mod:`.kernels`, a banded LU solve
with partial pivoting, the feasibility-preserving backtracking line search with Levenberg–Marquardt
fallback, and the same convergence test, but per member and entirely inside numba, so one substep of a
whole batch is one Python→numba call. Members are independent; ``solve_batch_parallel`` spreads them
over numba threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .kernels import band_matrix, contact, elements, expm3, inertia, logm3

# model parameters packed into one float array (index names)
P_E, P_H, P_SY, P_GA, P_GJ, P_HT, P_HR, P_DT, P_DAMP = 0, 1, 2, 3, 4, 5, 6, 7, 8
P_G0 = 9  # gravity 9, 10, 11
P_RH, P_DEPTH, P_HW, P_R, P_K, P_GHAT, P_KT, P_MUS, P_MUD = 12, 13, 14, 15, 16, 17, 18, 19, 20
P_LEN, P_ELL, P_TOL, P_MINALPHA = 21, 22, 23, 24
NPAR = 25

# reason codes of a member that did not converge
OK, START_INFEASIBLE, START_NONFINITE, SINGULAR, NO_FEASIBLE, BAND_PENDING, MAX_ITER = 0, 1, 2, 3, 4, 5, 6


@njit(cache=True)
def banded_solve(ab, rhs, bw):
    """Solve A y = rhs for A in LAPACK band storage ab[bw + i − j, j] (bw sub- and superdiagonals).

    Gaussian elimination with partial pivoting (as ``gbsv``); returns (y, ok) with ok False for a
    non-finite or exactly singular matrix.
    """
    n = rhs.shape[0]
    w = 3 * bw + 1
    A = np.zeros((n, w))  # A[i, j − i + bw] = A_ij for j in [i − bw, i + 2 bw]
    for j in range(n):
        for i in range(max(0, j - bw), min(n, j + bw + 1)):
            v = ab[bw + i - j, j]
            if not np.isfinite(v):
                return rhs.copy(), False
            A[i, j - i + bw] = v
    y = rhs.copy()
    for i in range(n):
        if not np.isfinite(y[i]):
            return y, False
    for k in range(n):
        last = min(n - 1, k + bw)
        p = k
        big = abs(A[k, bw])
        for i in range(k + 1, last + 1):
            v = abs(A[i, k - i + bw])
            if v > big:
                big, p = v, i
        if big == 0.0:
            return y, False
        jend = min(n - 1, k + 2 * bw)
        if p != k:
            for j in range(k, jend + 1):
                t = A[k, j - k + bw]
                A[k, j - k + bw] = A[p, j - p + bw]
                A[p, j - p + bw] = t
            t = y[k]
            y[k] = y[p]
            y[p] = t
        piv = A[k, bw]
        for i in range(k + 1, last + 1):
            lik = A[i, k - i + bw] / piv
            if lik != 0.0:
                for j in range(k + 1, jend + 1):
                    A[i, j - i + bw] -= lik * A[k, j - k + bw]
                y[i] -= lik * y[k]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for j in range(i + 1, min(n - 1, i + 2 * bw) + 1):
            acc -= A[i, j - i + bw] * y[j]
        y[i] = acc / A[i, bw]
    return y, True


@njit(cache=True)
def _evaluate(x, R, M, want_K, project):
    """Residual [6n], band matrix (or a dummy), energy, feasibility, free gaps [S], force scale and the
    diagnostics (plastic strains, normal forces, sliding, normals, points, anchors, contact force sum,
    minimum gap, active count) of one rod; the dynamics case of :meth:`.assembly.RodModel.evaluate`.

    ``M`` = (xh, Rh, vh, wh, eps_p, stretch, nl, slip, fixed, ell, xi0, fx, fz, fw, mass, rot_inertia, par,
    plastic, friction, has_hole, bw): the committed state, prescribed nodes and model of the rod.
    """
    xh, Rh, vh, wh, eps_p, stretch, nl, slip, fixed = M[0], M[1], M[2], M[3], M[4], M[5], M[6], M[7], M[8]
    ell, xi0, fx, fz, fw, mass, rot_inertia, par = M[9], M[10], M[11], M[12], M[13], M[14], M[15], M[16]
    plastic, friction, has_hole, bw = M[17], M[18], M[19], M[20]
    n = x.shape[0]
    ne = n - 1
    S = n + ne
    x1 = x.reshape((1, n, 3))
    R1 = R.reshape((1, n, 3, 3))
    fe, Ke, _, _, eps_new, e_el, scale = elements(
        x1, R1, ell, xi0, eps_p.reshape((1, ne, eps_p.shape[1])), fx, fz, fw, par[P_E], par[P_H], par[P_SY],
        par[P_GA], par[P_GJ], plastic, want_K, par[P_HT], par[P_HR],
    )  # fmt: skip
    dt, damp = par[P_DT], par[P_DAMP]
    F = np.zeros((n, 6))
    for e in range(ne):
        for i in range(6):
            F[e, i] += fe[0, e, i]
            F[e + 1, i] += fe[0, e, 6 + i]
    energy = e_el[0]
    for k in range(n):
        for i in range(3):
            energy -= mass[k] * x[k, i] * par[P_G0 + i]
            F[k, i] -= mass[k] * par[P_G0 + i]
    Fi, ei, Is = inertia(
        x1, R1, xh.reshape((1, n, 3)), Rh.reshape((1, n, 3, 3)), vh.reshape((1, n, 3)), wh.reshape((1, n, 3)),
        mass, rot_inertia, dt, damp,
    )  # fmt: skip
    for k in range(n):
        for i in range(6):
            F[k, i] += Fi[0, k, i]
    energy += ei[0]
    feasible = True
    gfree = np.full(S, np.inf)
    fn = np.zeros(S)
    sliding = np.zeros(S, np.bool_)
    nrm = np.zeros((S, 3))
    pts = np.zeros((S, 3))
    anchors = np.zeros((S, 3))
    fsum = np.zeros(3)
    gmin = np.inf
    count = 0
    if has_hole:
        Fn, Kc, ec, g_o, fn_o, sl_o, n_o, p_o, a_o, fs_o, gm_o, fe_o, cnt = contact(
            x1, xh.reshape((1, n, 3)), stretch.reshape((1, S, 3)), nl.reshape((1, S)), slip.reshape((1, S)),
            fixed.reshape((1, n)), par[P_RH], par[P_DEPTH], par[P_HW], par[P_R], par[P_K], par[P_GHAT],
            par[P_KT], par[P_MUS], par[P_MUD], friction, project, want_K,
        )  # fmt: skip
        energy += ec[0]
        for k in range(n):
            for i in range(3):
                F[k, i] -= Fn[0, k, i]
        gfree, fn, sliding, nrm, pts, anchors = g_o[0], fn_o[0], sl_o[0], n_o[0], p_o[0], a_o[0]
        fsum, gmin, feasible, count = fs_o[0], gm_o[0], fe_o[0], cnt[0]
        if want_K:
            Ke += Kc
    for k in range(n):
        if fixed[k]:
            for i in range(6):
                F[k, i] = 0.0
    res = F.reshape(6 * n)
    if want_K:
        c = 1.0 / dt**2 + damp / dt
        diag = np.zeros((1, n, 6))
        for k in range(n):
            for i in range(3):
                diag[0, k, i] = mass[k] * c
        ab = band_matrix(Ke, fixed.reshape((1, n)), diag, Is, True, bw)
    else:
        ab = np.zeros((1, 1))
    return res, ab, energy, feasible, gfree, scale[0], eps_new[0], fn, sliding, nrm, pts, anchors, fsum, gmin, count


@njit(cache=True)
def _scaled_norm(res, ell_mean):
    m = 0.0
    for i in range(res.shape[0]):
        v = abs(res[i]) if i % 6 < 3 else abs(res[i]) / ell_mean
        if not (v <= m):  # NaN propagates
            m = v
    return m


@njit(cache=True)
def _trial(x, R, d, alpha):
    n = x.shape[0]
    xt = np.empty_like(x)
    Rt = np.empty_like(R)
    v = np.empty(3)
    for k in range(n):
        for i in range(3):
            xt[k, i] = x[k, i] + alpha * d[6 * k + i]
            v[i] = alpha * d[6 * k + 3 + i]
        E = expm3(v)
        for i in range(3):
            for j in range(3):
                Rt[k, i, j] = E[i, 0] * R[k, 0, j] + E[i, 1] * R[k, 1, j] + E[i, 2] * R[k, 2, j]
    return xt, Rt


@njit(cache=True)
def _rot_err(Rt, R):
    """Rotation vector of Rt Rᵀ."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = Rt[i, 0] * R[j, 0] + Rt[i, 1] * R[j, 1] + Rt[i, 2] * R[j, 2]
    return logm3(M)


@njit(cache=True)
def solve_member(x0, R0, xtar, Rtar, M, project_default, max_iter):
    """Newton with line search for one rod (``M`` as in :func:`_evaluate`); returns (x, R, converged,
    iterations, reason code, residual). Mirrors :func:`.solver.newton` for a single member."""
    fixed, par, has_hole, bw = M[8], M[16], M[19], M[20]
    n = x0.shape[0]
    x, R = x0.copy(), R0.copy()
    ell_mean, length, ghat = par[P_ELL], par[P_LEN], par[P_GHAT]
    min_alpha = par[P_MINALPHA]
    r0 = _evaluate(x, R, M, False, project_default)
    res, feas, scale = r0[0], r0[3], r0[5]
    allfin = True
    for i in range(res.shape[0]):
        if not np.isfinite(res[i]):
            allfin = False
    if not feas:
        return x, R, False, 0, START_INFEASIBLE, np.inf
    if not allfin:
        return x, R, False, 0, START_NONFINITE, np.inf
    norm = _scaled_norm(res, ell_mean)
    tol = par[P_TOL] + 1e-8 * scale
    err = 0.0
    for k in range(n):
        if fixed[k]:
            dx = np.sqrt(((x[k] - xtar[k]) ** 2).sum())
            dr = np.sqrt((_rot_err(Rtar[k], R[k]) ** 2).sum())
            err = max(err, dx, dr * 1e-3)
    band_pending = err > 1e-13
    if norm <= tol and not band_pending:
        return x, R, True, 0, OK, norm
    iters = 0
    nd = 6 * n
    for _it in range(max_iter):
        near = norm < 1e-1 and not band_pending
        ev = _evaluate(x, R, M, True, False if near else project_default)
        ra, ab, e0, g0 = ev[0], ev[1], ev[2], ev[4]
        rhs = -ra
        for k in range(n):
            if fixed[k]:
                rot = _rot_err(Rtar[k], R[k])
                for i in range(3):
                    rhs[6 * k + i] = xtar[k, i] - x[k, i]
                    rhs[6 * k + 3 + i] = rot[i]
        dq, ok = banded_solve(ab, rhs, bw)
        if not ok:
            return x, R, False, iters, SINGULAR, norm
        iters += 1
        n0 = norm
        have, b_acc = False, False
        b_nt, b_alpha = np.inf, 0.0
        b_x, b_R, b_dq = x.copy(), R.copy(), dq.copy()
        for attempt in range(4):  # the Newton step, then Levenberg–Marquardt damping 1e-4, 1e-2, 1
            if attempt > 0:
                if b_acc or (have and b_nt < n0):
                    break
                mu = 1e-4 if attempt == 1 else (1e-2 if attempt == 2 else 1.0)
                abd = ab.copy()
                dmax = 0.0
                for j in range(nd):
                    dmax = max(dmax, abs(ab[bw, j]))
                for j in range(nd):
                    abd[bw, j] += mu * max(abs(ab[bw, j]), 1e-12 * dmax)
                d, ok = banded_solve(abd, rhs, bw)
                if not ok:
                    break
            else:
                d = dq
            # backtracking line search along d
            slope = 0.0
            for i in range(nd):
                slope += d[i] * ra[i]
            alpha = 1.0
            l_ok, l_acc = False, False
            l_nt, l_alpha = np.inf, 0.0
            l_x, l_R = x, R
            while True:
                xt, Rt = _trial(x, R, d, alpha)
                ev_t = _evaluate(xt, Rt, M, False, project_default)
                rt, et, feas_t, gt = ev_t[0], ev_t[2], ev_t[3], ev_t[4]
                nt = _scaled_norm(rt, ell_mean)
                ok_f = feas_t
                for i in range(nd):
                    if not np.isfinite(rt[i]):
                        ok_f = False
                if has_hole and ok_f:  # fraction to the boundary: no gap may shrink below 10 % in one step
                    for s in range(gt.shape[0]):
                        if not (gt[s] >= 0.1 * g0[s] or g0[s] > 10 * ghat):
                            ok_f = False
                            break
                armijo = slope < 0 and et <= e0 + 1e-4 * alpha * slope
                accept = ok_f and (nt <= (1.0 - 1e-4 * alpha) * n0 or (armijo and nt <= 10.0 * n0))
                accept = accept or (ok_f and band_pending)
                if not ok_f:
                    l_ok = False
                if accept or (ok_f and ((not l_ok) or nt < l_nt)):
                    l_nt, l_alpha, l_x, l_R = nt, alpha, xt, Rt
                    l_ok = True
                    l_acc = accept
                if accept or alpha <= min_alpha:
                    break
                alpha *= 0.5
            if l_ok and (l_acc or ((not b_acc) and ((not have) or l_nt < b_nt))):
                b_nt, b_alpha, b_x, b_R, b_dq = l_nt, l_alpha, l_x, l_R, d
                b_acc = l_acc
                have = True
        if not have:
            return x, R, False, iters, NO_FEASIBLE, norm
        x, R = b_x.copy(), b_R.copy()
        if band_pending and b_alpha == 1.0:
            for k in range(n):
                if fixed[k]:
                    x[k] = xtar[k]
                    R[k] = Rtar[k]
            band_pending = False
        norm = b_nt
        st, sr = 0.0, 0.0
        for k in range(n):
            for i in range(3):
                st = max(st, abs(b_dq[6 * k + i]))
                sr = max(sr, abs(b_dq[6 * k + 3 + i]))
        small = b_alpha * max(st / length, sr) < 1e-10
        if not band_pending and (norm <= tol or (small and norm <= 1e4 * tol)):
            return x, R, True, iters, OK, norm
    return x, R, False, iters, BAND_PENDING if band_pending else MAX_ITER, norm


@njit(cache=True)
def _member(b, a, o):
    """Solve member ``b`` of the batch inputs ``a`` and write its results into the outputs ``o``."""
    X0, R0, XT, RT, FIX, XH, RH, VH, WH, EP, ST, NL, SL = (
        a[0],
        a[1],
        a[2],
        a[3],
        a[4],
        a[5],
        a[6],
        a[7],
        a[8],
        a[9],
        a[10],
        a[11],
        a[12],
    )
    M = (XH[b], RH[b], VH[b], WH[b], EP[b], ST[b], NL[b], SL[b], FIX[b], a[13], a[14], a[15], a[16], a[17],
         a[18], a[19], a[20], a[21], a[22], a[23], a[24])  # fmt: skip
    x, R, c, it, cd, rn = solve_member(X0[b], R0[b], XT[b], RT[b], M, a[25], a[26])
    o[0][b], o[1][b] = x, R
    o[2][b], o[3][b], o[4][b], o[5][b] = c, it, cd, rn
    ev = _evaluate(x, R, M, False, a[25])
    o[6][b], o[7][b], o[8][b], o[9][b], o[10][b], o[11][b] = ev[6], ev[7], ev[8], ev[9], ev[10], ev[11]
    o[12][b], o[13][b], o[14][b] = ev[12], ev[13], ev[14]


def _outputs(X0, EP, S):
    nb, n = X0.shape[0], X0.shape[1]
    return (
        np.empty_like(X0),
        np.empty((nb, n, 3, 3)),
        np.zeros(nb, np.bool_),
        np.zeros(nb, np.int64),
        np.zeros(nb, np.int64),
        np.zeros(nb),
        np.empty_like(EP),
        np.zeros((nb, S)),
        np.zeros((nb, S), np.bool_),
        np.zeros((nb, S, 3)),
        np.zeros((nb, S, 3)),
        np.zeros((nb, S, 3)),
        np.zeros((nb, 3)),
        np.zeros(nb),
        np.zeros(nb, np.int64),
    )


@njit(cache=True)
def _batch_serial(a, o):
    for b in range(a[0].shape[0]):
        _member(b, a, o)


@njit(cache=True, parallel=True)
def _batch_parallel(a, o):
    for b in prange(a[0].shape[0]):
        _member(b, a, o)


def solve_batch(args: tuple, S: int, parallel: bool = False) -> tuple:
    """Newton for every member of a batch in one compiled call.

    ``args`` = (x0, R0, x_target, R_target, fixed, hist x, R, v, w, eps_p, stretch, normal_lag, slipping —
    each with a leading batch axis —, ell, xi0, fibre x, z, w, mass, rot_inertia, par, plastic, friction,
    has_hole, bw, project, max_iter). Returns (x, R, converged, iterations, reason code, residual, eps_p,
    fn, sliding, normal, points, anchors, contact force, minimum gap, contact count), batch axis first.
    """
    outs = _outputs(args[0], args[9], S)
    (_batch_parallel if parallel and args[0].shape[0] > 1 else _batch_serial)(args, outs)
    return outs
