"""Builds a compiled MuJoCo model per (material, diameter, grasp); the one place that picks
the flexcomp rod (MuJoCo >= 4) or the legacy cable plugin (MuJoCo < 4).

The state vector is ``mj_getState`` with ``mjSTATE_INTEGRATION``: ``mjSTATE_FULLPHYSICS`` (time, qpos,
qvel, act, history, plugin state and ``mjSTATE_PLASTIC``, the rod's reference frames) plus mocap pose,
warm start and applied forces, so that a restored state replays bit-exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rodforesight.core.task import TaskSpec

from .discretisation import clamped_arc_lengths
from .mjcf import ContactParams, EndBody, RodModel, rod_xml


@dataclass(frozen=True)
class ModelKey:
    """What selects a compiled model: everything else is state."""

    material: str
    diameter_mm: float
    grasp: int


def mujoco_major() -> int:
    """Installed MuJoCo major version."""
    import mujoco

    return int(mujoco.__version__.split(".")[0])


def rod_path() -> str:
    """Which rod model the installed MuJoCo gets: ``flexcomp`` (>= 4) or ``cable`` (legacy plugin)."""
    return "flexcomp" if mujoco_major() >= 4 else "cable"


def state_spec() -> int:
    """The mj_getState signature used for committed states (always includes mjSTATE_PLASTIC)."""
    import mujoco

    S = mujoco.mjtState
    spec = int(S.mjSTATE_INTEGRATION)
    plastic = int(getattr(S, "mjSTATE_PLASTIC", 0))
    return spec | plastic | int(S.mjSTATE_FULLPHYSICS)


class BuiltModel:
    """A compiled model, its workspace data, and how to read rod vertices out of it."""

    def __init__(
        self, model: Any, data: Any, vertex_reader: Any, holder_geoms: set[int], qadr: int, vadr: int
    ) -> None:
        import mujoco

        self.model, self.data = model, data
        self.gripper_qadr, self.gripper_vadr = qadr, vadr
        self._read = vertex_reader
        self._holder = holder_geoms
        self.spec = state_spec()
        self.size = mujoco.mj_stateSize(model, self.spec)
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "rod_end")
        self.end_body = int(bid) if bid >= 0 else None
        self.end_length_m = 0.0  # distal section ahead of the end body's origin (flat end)
        grip = set(range(vadr, vadr + 6))
        lin, ang = [], []
        for j in range(model.njnt):
            t, adr = int(model.jnt_type[j]), int(model.jnt_dofadr[j])
            dofs = {0: (), 1: range(adr, adr + 3), 2: (adr,), 3: (adr,)}[t]
            if t == 0:
                continue
            (lin if t == 2 else ang).extend(d for d in dofs if d not in grip)
        self.linear_dofs = np.asarray(lin, int)  # vertex and end-body slides (m/s)
        self.angular_dofs = np.asarray(ang, int)  # edge twist hinges and the end body's ball (rad/s)

    def get_state(self) -> np.ndarray:
        """The full state vector of the workspace."""
        import mujoco

        out = np.empty(self.size)
        mujoco.mj_getState(self.model, self.data, out, self.spec)
        return out

    def set_state(self, vec: np.ndarray) -> None:
        """Load a state vector into the workspace (the vector itself is not kept)."""
        import mujoco

        mujoco.mj_setState(self.model, self.data, np.asarray(vec, dtype=float), self.spec)

    def set_gripper(
        self, position_m: np.ndarray, quat: np.ndarray, lin_vel: np.ndarray, ang_vel_body: np.ndarray
    ) -> None:
        """Prescribe the gripper's free joint: pose and velocity (angular velocity in its body frame)."""
        q, v = self.gripper_qadr, self.gripper_vadr
        self.data.qpos[q : q + 3] = position_m
        self.data.qpos[q + 3 : q + 7] = quat
        self.data.qvel[v : v + 3] = lin_vel
        self.data.qvel[v + 3 : v + 6] = ang_vel_body

    def centreline_mm(self) -> np.ndarray:
        """Rod centreline (mm, hole frame) after kinematics: the flex vertices and, with an end body, the
        centre of the distal section (the end face) on the end body's axis."""
        pts = self._read(self.model, self.data)
        if self.end_body is not None:
            pts = np.vstack([pts, self.end_face_m()])
        return pts * 1e3

    def end_axis(self) -> np.ndarray | None:
        """Unit rod axis of the end body (its body +y), or None for the flex's own round end."""
        if self.end_body is None:
            return None
        return np.array(self.data.xmat[self.end_body]).reshape(3, 3)[:, 1]

    def end_face_m(self) -> np.ndarray:
        """Centre of the end face (m): the end body's origin plus its length along its axis."""
        return np.array(self.data.xpos[self.end_body]) + self.end_length_m * self.end_axis()

    def max_speed(self, radius_m: float) -> float:
        """Fastest material speed of the rod relative to the gripper (m/s): vertex and end-body slides,
        and the rotational dofs (twist hinges, end-body ball) as the surface speed ω·r of the section."""
        v = self.data.qvel
        lin = float(np.abs(v[self.linear_dofs]).max()) if len(self.linear_dofs) else 0.0
        ang = float(np.abs(v[self.angular_dofs]).max()) * radius_m if len(self.angular_dofs) else 0.0
        return max(lin, ang)

    def is_holder_geom(self, gid: int) -> bool:
        """Whether a geom id belongs to the holder block."""
        return gid in self._holder


def contact_params(task: TaskSpec, options: Any) -> ContactParams:
    """MuJoCo contact settings from the task's friction and the backend options."""
    mu = task.contact.mu_dynamic if options.friction == "dynamic" else task.contact.mu_static
    return ContactParams(friction=mu, solref=(options.solref_timeconst, 1.0), solimp=tuple(options.solimp))


def build_model(task: TaskSpec, key: ModelKey, options: Any) -> BuiltModel:
    """Compile the insertion scene for one model key (rod held by the gripper, holder with hole)."""
    import mujoco

    task = task.with_diameter(key.diameter_mm)
    rod = task.rod
    material = task.material(key.material)
    s0, s1 = task.grasp.band(key.grasp, rod)
    sc = 0.5 * (s0 + s1)
    flat = rod.end.shape != "hemisphere" and rod_path() == "flexcomp"
    end_mm = 2 * rod.radius_mm if flat else 0.0  # a flat end: the last rod diameter is the rigid end body
    s, held = clamped_arc_lengths(rod.length_mm - end_mm, rod.elements, (s0, s1))
    local = np.zeros((len(s), 3))
    local[:, 1] = (s - sc) * 1e-3  # gripper body +y is the rod axis, origin at the band centre
    cp = contact_params(task, options)
    end = None
    if flat:
        r = rod.radius_mm * 1e-3
        end = EndBody(
            length_m=end_mm * 1e-3,
            rim_m=rod.end.rim_radius_mm() * 1e-3,
            edge_m=float(s[-1] - s[-2]) * 1e-3,
            mass=material.density * math.pi * r * r * end_mm * 1e-3,
            solref=options.end_solref,
        )
    if rod_path() == "flexcomp":
        spec = RodModel(
            local,
            tuple(held),
            material,
            rod.radius_mm * 1e-3,
            timestep=options.timestep,
            gravity=task.gravity_mps2,
            in_gripper=True,
            hole=task.hole,
            contact=cp,
            bore_segments=options.bore_segments,
            end=end,
        )
        model = mujoco.MjModel.from_xml_string(rod_xml(spec))
        reader = flex_reader(model)
    else:
        from .legacy import cable_model

        model, reader = cable_model(task, material, local, held, cp, options)
    data = mujoco.MjData(model)
    holder = {i for i in range(model.ngeom) if model.geom_bodyid[i] == 0}
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "gripper")
    bm = BuiltModel(model, data, reader, holder, int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid]))
    if end is not None:
        bm.end_length_m = end.length_m
    return bm


def flex_reader(model: Any):
    """Vertex positions of the (only) flex, in metres."""
    adr, num = int(model.flex_vertadr[0]), int(model.flex_vertnum[0])

    def read(m: Any, d: Any) -> np.ndarray:
        return np.array(d.flexvert_xpos[adr : adr + num])

    return read
