"""Cantilever statics with Exudyn's static Newton solver: nodes over [0, clamp] fixed, tip force/moment
applied in ``load_steps`` increments. The finite elements clamp exactly at the last fixed node."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rodforesight.core.backend import StaticsProblem, StaticsResult
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import matrix_to_rotvec

from .rod import Section, add_rod, node_positions, node_rotation


def solve_statics(problem: StaticsProblem, options: Any) -> StaticsResult:
    """Tip position, displacement and section rotation of the loaded cantilever."""
    import exudyn as exu
    from exudyn.itemInterface import (
        LoadForceVector,
        LoadTorqueVector,
        MarkerNodeCoordinate,
        MarkerNodePosition,
        MarkerNodeRigid,
        NodePointGround,
        ObjectConnectorCoordinate,
    )

    t0 = time.perf_counter()
    L = problem.length_mm * 1e-3
    s = np.linspace(0.0, L, problem.elements + 1)
    pts = np.stack([np.zeros_like(s), s, np.zeros_like(s)], 1)
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    sec = Section.circle(problem.material, 0.5e-3 * problem.diameter_mm)
    nodes, _, _ = add_rod(mbs, pts, np.eye(3), sec)
    ground = mbs.AddNode(NodePointGround())
    mg = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    clamp = problem.clamp_mm * 1e-3
    fixed = [i for i, v in enumerate(s) if v <= clamp + 1e-12] or [0]
    if clamp > 0 and s[fixed[-1]] < clamp - 1e-9:
        raise UserError(
            f"clamp_mm={problem.clamp_mm} must fall on a node "
            f"(element length {L / problem.elements * 1e3} mm)"
        )
    for i in fixed:
        for c in range(6):
            mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[i], coordinate=c))
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mg, mc]))
    tip = nodes[-1]
    if problem.gravity:
        from exudyn.itemInterface import LoadMassProportional, MarkerBodyMass

        for o in range(problem.elements):
            mm = mbs.AddMarker(MarkerBodyMass(bodyNumber=o))
            mbs.AddLoad(LoadMassProportional(markerNumber=mm, loadVector=[0.0, 0.0, -9.81]))
    mbs.AddLoad(
        LoadForceVector(
            markerNumber=mbs.AddMarker(MarkerNodePosition(nodeNumber=tip)),
            loadVector=list(problem.tip_force_n),
        )
    )
    if any(problem.tip_moment_nm):
        mbs.AddLoad(
            LoadTorqueVector(
                markerNumber=mbs.AddMarker(MarkerNodeRigid(nodeNumber=tip)),
                loadVector=list(problem.tip_moment_nm),
            )
        )
    mbs.Assemble()
    sim = exu.SimulationSettings()
    sim.staticSolver.numberOfLoadSteps = problem.load_steps
    sim.staticSolver.newton.relativeTolerance = 1e-6  # 1e-8 hits round-off (stalls at ~1e-7)
    sim.staticSolver.newton.absoluteTolerance = 1e-8
    sim.staticSolver.verboseMode = 0
    sim.solution.file.write = False
    sim.linearSolver.solverType = exu.LinearSolverType.EigenDense  # small system; sparse stalled here
    try:
        ok = bool(mbs.SolveStatic(sim, showHints=False, showCausingItems=False))
    except Exception:  # SolverError on nonconvergence
        ok = False
    centre = node_positions(mbs, nodes) * 1e3
    rot = np.degrees(matrix_to_rotvec(node_rotation(mbs, tip)))
    return StaticsResult(
        tip_position_mm=centre[-1],
        tip_displacement_mm=centre[-1] - np.array([0.0, problem.length_mm, 0.0]),
        tip_rotation_deg=rot,
        converged=ok,
        iterations=problem.load_steps,
        wall_s=time.perf_counter() - t0,
        centreline_mm=centre,
        reason=None if ok else "exudyn: static Newton solver did not converge",
    )
