"""Builds a compiled MuJoCo model per (material, diameter, grasp); the one place that picks
the flexcomp rod (MuJoCo >= 4) or the legacy cable plugin (MuJoCo < 4).

The state vector is ``mj_getState`` with ``mjSTATE_INTEGRATION``: ``mjSTATE_FULLPHYSICS`` (time, qpos,
qvel, act, history, plugin state and ``mjSTATE_PLASTIC``, the rod's reference frames) plus mocap pose,
warm start and applied forces, so that a restored state replays bit-exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rodforesight.core.task import TaskSpec

from .discretisation import clamped_arc_lengths
from .mjcf import ContactParams, RodModel, rod_xml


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
        """Rod vertex positions (mm, hole frame) after kinematics."""
        return self._read(self.model, self.data) * 1e3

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
    s, held = clamped_arc_lengths(rod.length_mm, rod.elements, (s0, s1))
    local = np.zeros((len(s), 3))
    local[:, 1] = (s - sc) * 1e-3  # gripper body +y is the rod axis, origin at the band centre
    cp = contact_params(task, options)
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
        )
        model = mujoco.MjModel.from_xml_string(rod_xml(spec))
        reader = flex_reader(model)
    else:
        from .legacy import cable_model

        model, reader = cable_model(task, material, local, held, cp, options)
    data = mujoco.MjData(model)
    holder = {i for i in range(model.ngeom) if model.geom_bodyid[i] == 0}
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "gripper")
    return BuiltModel(model, data, reader, holder, int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid]))


def flex_reader(model: Any):
    """Vertex positions of the (only) flex, in metres."""
    adr, num = int(model.flex_vertadr[0]), int(model.flex_vertnum[0])

    def read(m: Any, d: Any) -> np.ndarray:
        return np.array(d.flexvert_xpos[adr : adr + num])

    return read
