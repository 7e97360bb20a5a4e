"""Static equilibrium of a clamped, tip-loaded Cosserat rod (the ``statics`` capability)."""

from __future__ import annotations

import time

import numpy as np

from ...core.backend import StaticsProblem, StaticsResult
from .assembly import History, Loads, RodModel
from .config import CosseratOptions
from .kinematics import logm
from .solver import newton


def cantilever_nodes(length_m: float, clamp_m: float, elements: int) -> np.ndarray:
    """Node arc lengths with a node exactly at the clamp edge; elements split by length share."""
    if clamp_m <= 0:
        return np.linspace(0.0, length_m, elements + 1)
    n_c = max(1, int(round(elements * clamp_m / length_m)))
    n_c = min(n_c, elements - 1)
    return np.concatenate([np.linspace(0.0, clamp_m, n_c + 1), np.linspace(clamp_m, length_m, elements - n_c + 1)[1:]])


def cantilever_model(problem: StaticsProblem, options: CosseratOptions) -> RodModel:
    """Rod along +y from the origin, clamped over [0, clamp]; no holder."""
    L, c = problem.length_mm * 1e-3, problem.clamp_mm * 1e-3
    return RodModel(
        problem.material,
        L,
        0.5e-3 * problem.diameter_mm,
        cantilever_nodes(L, c, problem.elements),
        hole=None,
        rings=options.fibre_rings,
        sectors=options.fibre_sectors,
        plastic=options.plasticity,
        gravity=(0.0, 0.0, -9.81) if problem.gravity else (0.0, 0.0, 0.0),
    )


def straight_history(model: RodModel) -> History:
    """The unstrained straight rod along +y, at rest, batch of one."""
    n = model.n
    x = np.zeros((1, n, 3))
    x[0, :, 1] = model.s
    R = np.tile(np.eye(3), (1, n, 1, 1))
    return History(
        x,
        R,
        np.zeros((1, n, 3)),
        np.zeros((1, n, 3)),
        np.zeros((1, model.E, model.nf)),
        np.zeros((1, model.S, 3)),
        np.zeros((1, model.S)),
    )


def solve_statics(
    problem: StaticsProblem,
    options: CosseratOptions | None = None,
    model: RodModel | None = None,
    history: History | None = None,
) -> tuple[StaticsResult, RodModel, History]:
    """Load-stepped Newton solve; returns the result, the model and the committed history (for unloading)."""
    options = options or CosseratOptions()
    t0 = time.perf_counter()
    model = model or cantilever_model(problem, options)
    hist = history or straight_history(model)
    x0 = hist.x.copy()
    fixed = (model.s <= problem.clamp_mm * 1e-3 + 1e-12)[None, :]
    if not fixed.any():
        fixed[0, 0] = True
    total = 0
    converged, reason = True, None
    x, R = hist.x.copy(), hist.R.copy()
    for k in range(1, problem.load_steps + 1):
        lam = np.array([k / problem.load_steps])
        loads = Loads(fixed, np.asarray([problem.tip_force_n], float), np.asarray([problem.tip_moment_nm], float), lam)
        out = newton(model, x, R, hist, loads, None, max_iter=options.max_newton * 2, tol=options.force_tol_n)
        total += int(out.iterations[0])
        if not out.converged[0]:
            converged, reason = False, f"load step {k}/{problem.load_steps}: {out.reason[0]}"
            break
        x, R = out.x, out.R
        hist = History(x.copy(), R.copy(), hist.v, hist.w, out.info["eps_p"].copy(), hist.stretch, hist.normal_lag)
    tip = hist.x[0, -1] * 1e3
    rot = np.degrees(logm(hist.R[0, -1]))
    res = StaticsResult(
        tip,
        tip - x0[0, -1] * 1e3,
        rot,
        converged,
        total,
        time.perf_counter() - t0,
        centreline_mm=hist.x[0] * 1e3,
        reason=reason,
    )
    return res, model, hist
