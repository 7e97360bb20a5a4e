"""Newton's method with a feasibility-preserving backtracking line search, for a batch of rods.

Every member of the batch is an independent system; they share one banded factorisation call per
iteration (block-diagonal matrix). Members that converge are frozen while the rest iterate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_banded

from .assembly import BW, History, Loads, RodModel
from .kinematics import expm


@dataclass
class NewtonResult:
    """Outcome of one batched solve."""

    x: np.ndarray
    R: np.ndarray
    converged: np.ndarray  # [b] bool
    iterations: np.ndarray  # [b] int
    reason: list[str | None]
    info: dict = field(default_factory=dict)


DEBUG = False


def _scaled(res: np.ndarray, ell: float) -> np.ndarray:
    r = res.reshape(res.shape[0], -1, 6).copy()
    r[..., 3:] /= ell
    return r.reshape(res.shape[0], -1)


def _take(loads: Loads, idx) -> Loads:
    return Loads(
        loads.fixed[idx],
        None if loads.tip_force is None else loads.tip_force[idx],
        None if loads.tip_moment is None else loads.tip_moment[idx],
        None if loads.load_factor is None else loads.load_factor[idx],
        None if loads.node_force is None else loads.node_force[idx],
    )


def newton(
    model: RodModel,
    x: np.ndarray,
    R: np.ndarray,
    hist: History,
    loads: Loads,
    dt: float | None,
    max_iter: int = 25,
    tol: float = 1e-7,
    min_alpha: float = 1.0 / 256,
) -> NewtonResult:
    """Solve residual(x, R) = 0 for every member, starting from (x, R) (which must be feasible)."""
    b = x.shape[0]
    x, R = x.copy(), R.copy()
    ell = float(np.mean(model.ell))
    conv = np.zeros(b, bool)
    failed = np.zeros(b, bool)
    iters = np.zeros(b, int)
    reason: list[str | None] = [None] * b
    res, _, info = model.evaluate(x, R, hist, loads, dt, tangent=False)
    bad0 = ~info["feasible"] | ~np.all(np.isfinite(res), -1)
    for i in np.nonzero(bad0)[0]:
        failed[i] = True
        reason[i] = (
            "initial configuration penetrates the holder"
            if not info["feasible"][i]
            else "non-finite residual at the start of the step"
        )
    last_info = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in info.items()}
    norm = np.abs(_scaled(res, ell)).max(-1)
    tol = tol + 1e-10 * info["force_scale"]  # round-off floor of large internal forces
    conv |= (norm <= tol) & ~failed
    for _it in range(max_iter):
        act = np.nonzero(~conv & ~failed)[0]
        if len(act) == 0:
            break
        la = _take(loads, act)
        ha = hist.take(act)
        ra, ab, inf_a = model.evaluate(x[act], R[act], ha, la, dt, tangent=True)
        e0 = inf_a["energy"]
        try:
            dq = -solve_banded((BW, BW), ab, ra.ravel(), check_finite=True)
        except (np.linalg.LinAlgError, ValueError) as exc:
            for i in act:
                failed[i] = True
                reason[i] = f"singular or non-finite Newton matrix: {exc}"
            break
        dq = dq.reshape(len(act), model.n, 6)
        iters[act] += 1
        n0 = norm[act]
        slope = np.einsum("bi,bi->b", dq.reshape(len(act), -1), ra)  # dΠ/dα at α = 0 (< 0: descent)
        alpha = np.ones(len(act))
        pending = np.ones(len(act), bool)
        best = {}
        while np.any(pending):
            sub = np.nonzero(pending)[0]
            idx = act[sub]
            xt = x[idx] + alpha[sub, None, None] * dq[sub, :, :3]
            Rt = expm(alpha[sub, None, None] * dq[sub, :, 3:]) @ R[idx]
            rt, _, it_info = model.evaluate(xt, Rt, hist.take(idx), _take(loads, idx), dt, tangent=False)
            nt = np.abs(_scaled(rt, ell)).max(-1)
            ok_f = it_info["feasible"] & np.all(np.isfinite(rt), -1)
            et = it_info["energy"]
            armijo = (slope[sub] < 0) & (et <= e0[sub] + 1e-4 * alpha[sub] * slope[sub])
            accept = ok_f & ((nt <= (1.0 - 1e-4 * alpha[sub]) * n0[sub]) | armijo)
            for j, k in enumerate(sub):
                if accept[j] or (ok_f[j] and (k not in best or nt[j] < best[k][0])):
                    best[k] = (
                        nt[j],
                        alpha[k],
                        xt[j],
                        Rt[j],
                        {kk: (vv[j] if isinstance(vv, np.ndarray) else vv) for kk, vv in it_info.items()},
                    )
                if accept[j] or alpha[k] <= min_alpha:
                    pending[k] = False
                else:
                    alpha[k] *= 0.5
        for k, i in enumerate(act):
            if k not in best:
                failed[i] = True
                reason[i] = f"line search found no feasible point (iteration {iters[i]})"
                continue
            nt, a, xt, Rt, inf = best[k]
            if DEBUG:
                print(f"it {iters[i]} member {i}: |r| {n0[k]:.3e} -> {nt:.3e} alpha {a:.4f}")
            x[i], R[i] = xt, Rt
            norm[i] = nt
            for kk, vv in inf.items():
                if isinstance(vv, np.ndarray) and kk in last_info and isinstance(last_info[kk], np.ndarray):
                    last_info[kk][i] = vv
            step = np.abs(dq[k]).max(0)
            small = a * max(step[:3].max() / model.length, step[3:].max()) < 1e-13
            if nt <= tol[i] or (small and nt <= 1e3 * tol[i]):
                conv[i] = True
    for i in range(b):
        if not conv[i] and reason[i] is None:
            reason[i] = f"Newton did not converge in {max_iter} iterations (residual {norm[i]:.3g} N)"
    return NewtonResult(x, R, conv, iters, reason, last_info)
