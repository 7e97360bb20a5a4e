"""The same rod for MuJoCo < 4: ``composite type="cable"`` with the ``mujoco.elasticity.cable`` plugin.

Chosen only by :func:`.model.rod_path` (never for MuJoCo >= 4, which removed the plugin). The cable is
a chain of capsule bodies on ball joints; its plugin forces are explicit, so the joints carry damping
(the measured stable setting at dt 1e-4 is ~0.5, over-damped: fine for quasi-static insertion). The
cable starts at the last held edge of the :mod:`.discretisation` layout, which is its first body, fixed
to the gripper (or the world, for statics) by ``initial="none"``: weld equalities were far too soft for
such light bodies (+26 % tip deflection). The held band and the proximal overhang ride rigidly on the
gripper (an approximation: the overhang behind the band does not sag). Composite geoms ignore
``<default>``: the contact settings go on the composite's own geom.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rodforesight.core.backend import StaticsProblem
from rodforesight.core.task import TaskSpec

from .mjcf import ContactParams, _fmt, holder_geoms

JOINT_DAMPING = 0.5


def _cable_xml(
    points_m: np.ndarray,
    material,
    radius_m: float,
    contact: ContactParams,
    timestep: float,
    gravity,
    holder: str,
    parent_open: str,
    parent_close: str,
) -> str:
    n = len(points_m)
    length = float(np.sum(np.linalg.norm(np.diff(points_m, axis=0), axis=1)))
    mass_per_seg = material.density * math.pi * radius_m**2 * length / (n - 1)
    verts = " ".join(_fmt(p) for p in points_m)
    c = contact
    return f"""<mujoco model="rodforesight-cable">
  <compiler angle="radian"/>
  <extension><plugin plugin="mujoco.elasticity.cable"/></extension>
  <option timestep="{timestep:.9g}" gravity="{_fmt(gravity)}" cone="elliptic" integrator="implicitfast"/>
  <default>
    <default class="holder">
      <geom condim="3" friction="{c.friction:.9g} 0.005 0.0001" solref="{_fmt(c.solref)}"
            solimp="{_fmt(c.solimp)}" rgba="0.6 0.6 0.65 1"/>
    </default>
  </default>
  <worldbody>
    {holder}
    {parent_open}
      <composite prefix="rod" type="cable" vertex="{verts}" initial="none">
        <plugin plugin="mujoco.elasticity.cable">
          <config key="twist" value="{material.shear_modulus:.9g}"/>
          <config key="bend" value="{material.young:.9g}"/>
          <config key="vmax" value="0"/>
        </plugin>
        <joint kind="main" damping="{JOINT_DAMPING}"/>
        <geom type="capsule" size="{radius_m:.9g}" mass="{mass_per_seg:.9g}" condim="3"
              friction="{c.friction:.9g} 0.005 0.0001" solref="{_fmt(c.solref)}" solimp="{_fmt(c.solimp)}"/>
      </composite>
    {parent_close}
  </worldbody>
  EQUALITY
</mujoco>
"""


def _body_names(model) -> list[str]:
    import mujoco

    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or "" for i in range(model.nbody)]
    return [n for n in names if n.startswith("rod")]


def _vertex_reader(model, n_vertices: int):
    """Cable vertices: each segment body's origin, plus the end of the last segment."""
    import mujoco

    names = _body_names(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in names]
    gid = [int(np.where(model.geom_bodyid == b)[0][0]) for b in ids]

    def read(m, d) -> np.ndarray:
        pts = [np.array(d.xpos[b]) for b in ids]
        last = gid[-1]
        half = float(m.geom_size[last][1])
        axis = np.array(d.geom_xmat[last]).reshape(3, 3)[:, 2]
        pts.append(np.array(d.geom_xpos[last]) + half * axis * np.sign(np.dot(axis, pts[-1] - pts[-2]) or 1))
        return np.asarray(pts[:n_vertices])

    return read, names


def _rigid_prefix_reader(model, local_points_m: np.ndarray, cable_read, body_name: str | None):
    """Full centreline: the rigidly held points (in ``body_name``'s frame, or world) then the cable."""
    import mujoco

    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name) if body_name else 0

    def read(m, d) -> np.ndarray:
        R = np.array(d.xmat[bid]).reshape(3, 3)
        rigid = np.array(d.xpos[bid]) + local_points_m @ R.T
        return np.concatenate([rigid, cable_read(m, d)], axis=0)

    return read


def cable_model(
    task: TaskSpec,
    material,
    local_points_m: np.ndarray,
    held: list[int],
    contact: ContactParams,
    options: Any,
):
    """Insertion scene: the cable starts at the last held edge, which is its first body, fixed in the
    gripper (``initial="none"``); the held band and the proximal overhang ride rigidly on the gripper."""
    import mujoco

    holder = holder_geoms(task.hole, task.rod.diameter_mm * 1e-3, options.bore_segments)
    gm = 1e3
    k = held[-2]
    rigid = local_points_m[:k]
    open_ = (
        f'<body name="gripper" gravcomp="1"><freejoint name="gripper"/>'
        f'<inertial pos="0 0 0" mass="{gm}" diaginertia="{_fmt([gm * 1e-2] * 3)}"/>'
    )
    xml = _cable_xml(
        local_points_m[k:],
        material,
        task.rod.radius_mm * 1e-3,
        contact,
        min(options.timestep, 1e-4),
        task.gravity_mps2,
        holder,
        open_,
        "</body>",
    )
    model = mujoco.MjModel.from_xml_string(xml.replace("EQUALITY", ""))
    cable_read, _ = _vertex_reader(model, len(local_points_m) - k)
    return model, _rigid_prefix_reader(model, rigid, cable_read, "gripper")


def cable_statics_model(
    problem: StaticsProblem, points_m: np.ndarray, pinned: list[int], timestep: float, gravity
):
    """Cantilever: the cable starts at the last pinned edge, its first body welded to the world
    (``initial="none"``); returns (model, full-centreline reader, tip body id)."""
    import mujoco

    contact = ContactParams()
    k = pinned[-2]
    xml = _cable_xml(
        points_m[k:],
        problem.material,
        0.5e-3 * problem.diameter_mm,
        contact,
        min(timestep, 1e-4),
        gravity,
        "",
        "",
        "",
    )
    model = mujoco.MjModel.from_xml_string(xml.replace("EQUALITY", ""))
    cable_read, names = _vertex_reader(model, len(points_m) - k)
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names[-1])
    return model, _rigid_prefix_reader(model, points_m[:k], cable_read, None), tip
