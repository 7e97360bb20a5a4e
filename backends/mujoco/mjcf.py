"""MJCF text for the rod, the gripper and the holder with its blind hole (MuJoCo >= 4 ``flexcomp``).

The rod is a 1-D flexcomp (discrete elastic rod) with ``<elasticity young poisson>``; its stretching is
made stiff by an edge equality because the rod elasticity has no stretching term. The hole is built
from boxes: a ring of ``bore_segments`` boxes whose inner faces are tangent to the bore circle, four
face blocks around it and a bottom block. solref/solimp are set on both the flex and the geoms because
MuJoCo mixes the two. The grasp band's vertices are pinned to a gripper body: a massive,
gravity-compensated body on a free joint whose position and velocity the backend prescribes, so the
rod's world velocities include the gripper's and sliding friction acts. (Pinning to a mocap body moves
the rod kinematically with zero relative velocity: no sliding friction. Connect equalities to a mocap
body are soft for such light vertices: 20 µm band error at 1 N.)
Lengths are in metres here (MuJoCo's SI world); the hole frame is the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.materials import Material
from rodforesight.core.task import HoleSpec


@dataclass(frozen=True)
class ContactParams:
    """MuJoCo soft-contact settings shared by the rod and the holder geoms."""

    friction: float = 0.15
    solref: tuple[float, float] = (4e-4, 1.0)
    solimp: tuple[float, float, float] = (0.99, 0.9999, 1e-4)
    margin_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.friction >= 0:
            raise UserError(f"contact.friction={self.friction!r} must be >= 0")


@dataclass(frozen=True)
class EndBody:
    """A rigid flat end on the rod: a body held on the flex's last edge by two ``connect`` equalities.

    Body frame: origin at the flex's last vertex, +y along the last edge (the rod axis). Its surface is
    the native backend's end body: a core cylinder of radius ``radius_m − rim_m`` up to the end face at
    ``length_m``, the rod's side (radius ``radius_m``) up to ``length_m − rim_m``, and ``rim_points``
    balls of radius ``rim_m`` on the rim's tube-centre circle (the rounded rim). ``length_m`` ≥ the rod
    radius, so the flex capsule's round end lies inside it. ``edge_m``: the last edge's length (the
    second anchor sits on the last-but-one vertex).
    """

    length_m: float
    rim_m: float
    edge_m: float
    mass: float
    rim_points: int = 32
    solref: float = 2e-4

    def xml(self, radius_m: float, last: str, previous: str, pos: np.ndarray) -> tuple[str, str]:
        """(body MJCF under the gripper at ``pos``, the last vertex, and its two connect equalities)."""
        c, rho_e, r = self.length_m, self.rim_m, radius_m
        side = c - rho_e
        rim = []
        for k in range(self.rim_points):
            phi = 2 * math.pi * k / self.rim_points
            p = [(r - rho_e) * math.cos(phi), side, (r - rho_e) * math.sin(phi)]
            rim.append(f'<geom class="rod_end" type="sphere" size="{rho_e:.9g}" pos="{_fmt(p)}" mass="0"/>')
        rims = "\n        ".join(rim)
        body = f"""<body name="rod_end" pos="{_fmt(pos)}">
        <joint name="rod_end_x" type="slide" axis="1 0 0"/>
        <joint name="rod_end_y" type="slide" axis="0 1 0"/>
        <joint name="rod_end_z" type="slide" axis="0 0 1"/>
        <joint name="rod_end_rot" type="ball"/>
        <geom class="rod_end" name="rod_end_core" type="cylinder" size="{r - rho_e:.9g} {0.5 * c:.9g}"
              pos="0 {0.5 * c:.9g} 0" zaxis="0 1 0" mass="{self.mass:.9g}"/>
        <geom class="rod_end" name="rod_end_side" type="cylinder" size="{r:.9g} {0.5 * side:.9g}"
              pos="0 {0.5 * side:.9g} 0" zaxis="0 1 0" mass="0"/>
        {rims}
      </body>"""
        imp = 'solimp="0.9999 0.9999 0.001"'  # MuJoCo's default (0.9 0.95) lets the end hinge by degrees
        eq = f"""<connect body1="rod_end" body2="{last}" anchor="0 0 0" solref="{self.solref:.9g} 1" {imp}/>
    <connect body1="rod_end" body2="{previous}" anchor="0 {-self.edge_m:.9g} 0" solref="{self.solref:.9g} 1"
             {imp}/>"""
        return body, eq


@dataclass(frozen=True)
class RodModel:
    """Everything the MJCF needs: rod points (gripper-local or world, metres), pins, material, scene."""

    points_m: np.ndarray  # [N, 3]
    pinned: tuple[int, ...]
    material: Material
    radius_m: float
    timestep: float = 2e-4
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    in_gripper: bool = True  # points are gripper-local and the pinned vertices ride on the gripper
    gripper_mass: float = 1e3  # kg: massive, gravity-compensated, its free joint is prescribed
    hole: HoleSpec | None = field(default_factory=HoleSpec)
    contact: ContactParams = field(default_factory=ContactParams)
    bore_segments: int = 24
    edge_solref: float = 1e-5
    damping: float = 0.0
    end: EndBody | None = None  # None: the flex's own round end (hemisphere)

    def __post_init__(self) -> None:
        if self.timestep <= 0:
            raise UserError(f"timestep={self.timestep!r} must be > 0")
        if self.bore_segments < 8:
            raise UserError(f"bore_segments={self.bore_segments} must be >= 8")


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def holder_geoms(hole: HoleSpec, rod_diameter_m: float, segments: int, cls: str = "holder") -> str:
    """Box geoms of the holder block with a blind round hole along +y, entry face at y = 0."""
    rh = 0.5 * rod_diameter_m + hole.clearance_mm * 1e-3
    depth, width, block = hole.depth_mm * 1e-3, hole.holder_half_width_mm * 1e-3, hole.holder_depth_mm * 1e-3
    a = rh + 1e-3  # half side of the square opening in the face blocks
    t = a * math.sqrt(2.0) - rh + 2e-4  # radial box thickness: the ring fills the square's corners
    w = rh * math.tan(math.pi / segments) * 1.1 + 1e-5
    out = []
    for k in range(segments):
        ang = 2 * math.pi * k / segments
        cx, cz = (rh + t / 2) * math.cos(ang), (rh + t / 2) * math.sin(ang)
        # box local x is radial: rotate about -y by ang maps x to (cos, 0, sin)
        out.append(
            f'<geom class="{cls}" name="bore{k}" type="box" size="{_fmt([t / 2, depth / 2, w])}" '
            f'pos="{_fmt([cx, depth / 2, cz])}" axisangle="0 -1 0 {ang:.9g}"/>'
        )
    half = (width - a) / 2
    for name, pos, size in (
        ("face_px", [a + half, depth / 2, 0], [half, depth / 2, width]),
        ("face_nx", [-a - half, depth / 2, 0], [half, depth / 2, width]),
        ("face_pz", [0, depth / 2, a + half], [a, depth / 2, half]),
        ("face_nz", [0, depth / 2, -a - half], [a, depth / 2, half]),
        ("bottom", [0, (depth + block) / 2, 0], [width, (block - depth) / 2, width]),
    ):
        out.append(f'<geom class="{cls}" name="{name}" type="box" size="{_fmt(size)}" pos="{_fmt(pos)}"/>')
    return "\n    ".join(out)


def rod_xml(model: RodModel) -> str:
    """The whole MJCF document for MuJoCo >= 4 (flexcomp rod)."""
    m = model.material
    n = len(model.points_m)
    length = float(np.sum(np.linalg.norm(np.diff(model.points_m, axis=0), axis=1)))
    mass = m.density * math.pi * model.radius_m**2 * length
    c = model.contact
    pts = " ".join(_fmt(p) for p in model.points_m)
    elems = " ".join(f"{i} {i + 1}" for i in range(n - 1))
    pins = f'<pin id="{" ".join(str(i) for i in model.pinned)}"/>' if model.pinned else ""
    flex = f"""<flexcomp name="rod" type="direct" dim="1" radius="{model.radius_m:.9g}" point="{pts}"
        element="{elems}" mass="{mass:.9g}" rgba="0.8 0.5 0.2 1">
      <elasticity young="{m.young:.9g}" poisson="{m.poisson:.9g}" damping="{model.damping:.9g}"/>
      <edge equality="true" solref="{model.edge_solref:.9g} 1"/>
      <contact selfcollide="none" condim="3" friction="{c.friction:.9g} 0.005 0.0001"
               solref="{_fmt(c.solref)}" solimp="{_fmt(c.solimp)}" margin="{c.margin_m:.9g}"/>
      {pins}
    </flexcomp>"""
    body = flex
    end_body, equality = "", ""
    if model.end is not None:
        end_body, equality = model.end.xml(model.radius_m, f"rod_{n - 1}", f"rod_{n - 2}", model.points_m[-1])
        equality = f"<equality>\n    {equality}\n  </equality>"
        body = flex + "\n      " + end_body
    if model.in_gripper:
        gm = model.gripper_mass
        body = f"""<body name="gripper" gravcomp="1">
      <freejoint name="gripper"/>
      <inertial pos="0 0 0" mass="{gm:.9g}" diaginertia="{_fmt([gm * 1e-2] * 3)}"/>
      {body}
    </body>"""
    holder = (
        holder_geoms(model.hole, 2 * model.radius_m, model.bore_segments) if model.hole is not None else ""
    )
    return f"""<mujoco model="rodforesight">
  <compiler angle="radian"/>
  <option timestep="{model.timestep:.9g}" integrator="discrete" gravity="{_fmt(model.gravity)}"
          cone="elliptic" solver="Newton" iterations="50" tolerance="1e-10"/>
  <default>
    <default class="holder">
      <geom condim="3" friction="{c.friction:.9g} 0.005 0.0001" solref="{_fmt(c.solref)}"
            solimp="{_fmt(c.solimp)}" margin="{c.margin_m:.9g}" rgba="0.6 0.6 0.65 1"
            contype="1" conaffinity="3"/>
    </default>
    <default class="rod_end">
      <geom condim="3" friction="{c.friction:.9g} 0.005 0.0001" solref="{_fmt(c.solref)}"
            solimp="{_fmt(c.solimp)}" margin="{c.margin_m:.9g}" rgba="0.8 0.5 0.2 1"
            contype="2" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    {holder}
    {body}
  </worldbody>
  {equality}
</mujoco>
"""
