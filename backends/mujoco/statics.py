"""Cantilever statics in MuJoCo: clamp by pins, ramp the tip load, let the discrete integrator settle.

MuJoCo has no static solver; the ``discrete`` integrator damps like backward Euler, so a ramped load
held until every velocity is below ``statics_tolerance`` reaches the equilibrium. The clamp edge is
centred on the clamp end (see :mod:`.discretisation`), so the free length is ``length - clamp``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rodforesight.core.backend import StaticsProblem, StaticsResult
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import frame_from_tangent, matrix_to_rotvec

from .discretisation import clamped_arc_lengths
from .mjcf import RodModel, rod_xml
from .model import flex_reader, rod_path


def solve_statics(problem: StaticsProblem, options: Any) -> StaticsResult:
    """Tip position, displacement and section rotation of the loaded cantilever."""
    import mujoco

    t0 = time.perf_counter()
    if problem.clamp_mm <= 0:
        raise UserError(f"clamp_mm={problem.clamp_mm} must be > 0 for the mujoco backend (pinned edge)")
    s, pinned = clamped_arc_lengths(problem.length_mm, problem.elements, (0.0, problem.clamp_mm))
    pts = np.zeros((len(s), 3))
    pts[:, 1] = s * 1e-3
    gravity = (0.0, 0.0, -9.81) if problem.gravity else (0.0, 0.0, 0.0)
    timestep = max(options.timestep, 1e-3)
    if rod_path() == "flexcomp":
        spec = RodModel(
            pts,
            tuple(pinned),
            problem.material,
            0.5e-3 * problem.diameter_mm,
            timestep=timestep,
            gravity=gravity,
            in_gripper=False,
            hole=None,
        )
        model = mujoco.MjModel.from_xml_string(rod_xml(spec))
        read = flex_reader(model)
        tip_body = int(model.flex_vertbodyid[model.flex_vertadr[0] + len(s) - 1])
        prev_body = int(model.flex_vertbodyid[model.flex_vertadr[0] + len(s) - 2])
    else:
        from .legacy import cable_statics_model

        model, read, tip_body = cable_statics_model(problem, pts, pinned, timestep, gravity)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    F = np.asarray(problem.tip_force_n, dtype=float)
    M = np.asarray(problem.tip_moment_nm, dtype=float)
    ramp = max(1, problem.load_steps) * 50
    steps, converged = 0, False
    legacy = rod_path() != "flexcomp"
    for steps in range(1, options.statics_max_steps + 1):
        f = min(1.0, steps / ramp)
        if legacy:  # cable bodies: apply at the tip point, not at the segment's centre of mass
            data.qfrc_applied[:] = 0.0
            mujoco.mj_kinematics(model, data)
            tip_point = read(model, data)[-1]
            mujoco.mj_applyFT(model, data, f * F, f * M, tip_point, tip_body, data.qfrc_applied)
        else:  # vertices are points: a tip moment is a couple on the last edge (its twist part is lost)
            mujoco.mj_kinematics(model, data)
            pts = read(model, data)
            e = pts[-1] - pts[-2]
            fc = np.cross(f * M, e) / float(np.dot(e, e))
            data.xfrc_applied[tip_body, :3] = f * F + fc
            data.xfrc_applied[prev_body, :3] = -fc
        mujoco.mj_step(model, data)
        if not np.all(np.isfinite(data.qpos)):
            break
        if f >= 1.0 and np.abs(data.qvel).max() < options.statics_tolerance:
            converged = True
            break
    mujoco.mj_kinematics(model, data)
    if hasattr(mujoco, "mj_flex"):
        mujoco.mj_flex(model, data)
    centre = read(model, data) * 1e3
    tip = centre[-1]
    t = centre[-1] - centre[-2]
    rot = np.degrees(matrix_to_rotvec(frame_from_tangent(t / np.linalg.norm(t))))
    return StaticsResult(
        tip_position_mm=tip,
        tip_displacement_mm=tip - np.array([0.0, problem.length_mm, 0.0]),
        tip_rotation_deg=rot,
        converged=converged,
        iterations=steps,
        wall_s=time.perf_counter() - t0,
        centreline_mm=centre,
        reason=None if converged else f"mujoco: not at rest after {steps} steps",
    )
