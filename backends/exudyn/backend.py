"""The Exudyn rod backend: geometrically exact beams, prescribed grasp band, penalty contact, implicit.

Rod: 20 ``ObjectBeamGeometricallyExact`` elements (shear-deformable Cosserat beam, SE(3) interpolation)
on ``NodeRigidBodyRxyz`` nodes (Tait-Bryan angles, far from their singularity for the task's tilts;
the static solver does not converge with the Lie-group rotation-vector nodes). Grasp: the band's nodes
have all six coordinates prescribed by coordinate constraints whose offsets follow the gripper
(linear in time between exact end poses). Time integration: generalized-alpha (implicit, Newton).
Contact: penalty springs between the ground and rod points (nodes, element midpoints, and one point
per element that slides to where the element crosses the entry plane, for the entry edge), a Python
user function of the point's position and velocity giving the normal force against the holder surface
(face, entry edge, bore, bottom): 1e6 N/m with a C1 quadratic onset over 5 µm and damping that fades in
with it, and regularised Coulomb friction (dynamic coefficient, viscous below ``friction_velocity``).
A flat (or chamfered) rod end, the task's default, is the native backend's end body on the tip node
(:mod:`.end`: 32 rim balls and 128 entry-edge points, one rigid-body connector); a hemispherical end
is the tip node's sphere.
Why: GeneralContact was 100× slower than real time here and does not finish with friction on these
beams; user-function connectors are differentiated numerically by Exudyn, so Newton keeps converging.
Cost: ~60 Python calls per residual evaluation (about 0.4× real time in contact on 2 cores).
No plasticity, no barrier contact.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from rodforesight.core.backend import (
    Capabilities,
    RodBackend,
    StaticsProblem,
    StaticsResult,
    StepInfo,
    nonfinite_action,
)
from rodforesight.core.cases import InsertionCase
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import Geometry, g_from_tip, peak_bending_strain, straight_pose
from rodforesight.core.physics.limit import control_motion, limit_reason
from rodforesight.core.task import TaskSpec

from .end import FlatEnd
from .hole import hole_distance
from .rod import X_TO_Y, Section


@dataclass(frozen=True)
class ExudynOptions:
    """Solver settings of the Exudyn backend (validated; errors name the field)."""

    step_size: float = 1e-3
    spectral_radius: float = 0.6
    newton_tolerance: float = 1e-6
    contact_stiffness: float = 1e6  # N/m, penalty on the surface gap (C1 onset: see contact_smoothing)
    contact_damping: float = 50.0  # N s/m, on the normal approach velocity while in contact
    friction_velocity: float = 1e-3  # m/s, Coulomb regularisation (1e-4 stalls Newton near the entry: README)
    contact_smoothing: float = 5e-6  # m, quadratic onset of the penalty
    midpoints: bool = True  # contact points at element midpoints as well as nodes
    max_penetration_mm: float = 0.5
    beam_damping: float = 1e-4  # stiffness-proportional section damping (s)
    # Modified Newton (the fast default) stalls above the tolerance in some tight contact states; full
    # Newton reaches it there at ~5x the cost, so a failed control is solved again with it once.
    full_newton_retry: bool = True
    limit_pieces: int = 1  # time slices of a control after which a force-limited robot's reaction is checked
    require: tuple[str, ...] = ()  # capabilities the run needs; a missing one raises CapabilityError

    def __post_init__(self) -> None:
        known = {f.name for f in fields(Capabilities)}
        for cap in self.require:
            if cap not in known:
                raise UserError(f"exudyn.require has {cap!r}; allowed: {', '.join(sorted(known))}")
        if not (0 < self.step_size <= 0.05):
            raise UserError(f"exudyn.step_size={self.step_size!r} must lie in (0, 0.05] s")
        if not (0 <= self.spectral_radius <= 1):
            raise UserError(f"exudyn.spectral_radius={self.spectral_radius!r} must lie in [0, 1]")
        for name in (
            "newton_tolerance",
            "contact_stiffness",
            "friction_velocity",
            "max_penetration_mm",
            "contact_smoothing",
        ):
            if not getattr(self, name) > 0:
                raise UserError(f"exudyn.{name}={getattr(self, name)!r} must be > 0")
        if isinstance(self.limit_pieces, bool) or not (isinstance(self.limit_pieces, int) and self.limit_pieces >= 1):
            raise UserError(f"exudyn.limit_pieces={self.limit_pieces!r} must be an integer >= 1")
        if self.contact_damping < 0 or self.beam_damping < 0:
            raise UserError("exudyn.contact_damping and beam_damping must be >= 0")

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> ExudynOptions:
        """Build from a backend options table; unknown keys are an error listing the allowed ones."""
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise UserError(f"unknown exudyn option {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        opts = dict(options)
        if "require" in opts:
            opts["require"] = tuple(str(v) for v in opts["require"])
        return cls(**opts)


@dataclass(frozen=True)
class ModelKey:
    """What selects a built Exudyn system."""

    material: str
    diameter_mm: float
    grasp: int


@dataclass
class ExudynState:
    """Committed state: ODE2 coordinates and velocities, the gripper pose, and the time."""

    time: float
    key: ModelKey
    q: np.ndarray
    v: np.ndarray
    gripper_position_mm: np.ndarray
    gripper_rotation: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    grasp_force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N the grasp applies to the rod
    grasp_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N·m about the band centre

    def copy(self) -> ExudynState:
        """Deep, independent copy."""
        return ExudynState(
            self.time,
            self.key,
            self.q.copy(),
            self.v.copy(),
            self.gripper_position_mm.copy(),
            self.gripper_rotation.copy(),
            dict(self.meta),
            self.grasp_force.copy(),
            self.grasp_torque.copy(),
        )


@dataclass
class _Slice:
    """The end of a solve inside a control: coordinates, velocities, the grasp wrench (N, N·m about the band
    centre) and the largest penetrations on the way (mm, at solutions and over Newton trials)."""

    q: np.ndarray
    v: np.ndarray
    grasp_force: np.ndarray
    grasp_torque: np.ndarray
    penetration_mm: float
    trial_penetration_mm: float


def _short_reason(exc: Exception) -> str:
    """One line for StepInfo.reason out of Exudyn's multi-line error text."""
    text = str(exc)
    for line in text.splitlines():
        if "penetration" in line:
            return "exudyn: " + line.split("RuntimeError:")[-1].strip()
    first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
    return f"exudyn: {type(exc).__name__}: {first}"


def _rxyz(R: np.ndarray) -> np.ndarray:
    import exudyn.rigidBodyUtilities as rbu

    return np.asarray(rbu.RotationMatrix2RotXYZ(R))


class _Model:
    """One Exudyn system for a (material, diameter, grasp): rod, band drive, contact points."""

    def __init__(self, task: TaskSpec, key: ModelKey, opts: ExudynOptions) -> None:
        import exudyn as exu
        from exudyn.itemInterface import (
            LoadMassProportional,
            MarkerBodyMass,
            MarkerBodyPosition,
            MarkerBodyRigid,
            MarkerNodeCoordinate,
            MarkerNodePosition,
            MarkerNodeRigid,
            NodePointGround,
            NodeRigidBodyRxyz,
            ObjectBeamGeometricallyExact,
            ObjectConnectorCartesianSpringDamper,
            ObjectConnectorCoordinate,
            ObjectConnectorRigidBodySpringDamper,
            ObjectGround,
        )

        task = task.with_diameter(key.diameter_mm)
        self.task, self.key, self.opts = task, key, opts
        rod = task.rod
        self.material = task.material(key.material)
        self.L = rod.length_mm * 1e-3
        n = rod.elements
        self.s = np.linspace(0.0, self.L, n + 1)
        s0, s1 = task.grasp.band(key.grasp, rod)
        self.sc = 0.5 * (s0 + s1) * 1e-3
        self.band = [i for i, v in enumerate(self.s) if s0 * 1e-3 - 1e-12 <= v <= s1 * 1e-3 + 1e-12]
        self.SC = exu.SystemContainer()
        mbs = self.mbs = self.SC.AddSystem()
        sec = Section.circle(self.material, rod.radius_mm * 1e-3).exudyn(opts.beam_damping)
        self.ref_angles = _rxyz(X_TO_Y)
        self.ref_points = np.stack([np.zeros_like(self.s), self.s, np.zeros_like(self.s)], 1)
        self.nodes = [
            mbs.AddNode(NodeRigidBodyRxyz(referenceCoordinates=list(p) + list(self.ref_angles)))
            for p in self.ref_points
        ]
        self.elems = [
            mbs.AddObject(
                ObjectBeamGeometricallyExact(
                    nodeNumbers=[self.nodes[i], self.nodes[i + 1]],
                    length=float(self.s[i + 1] - self.s[i]),
                    sectionData=sec,
                )
            )
            for i in range(n)
        ]
        gvec = list(task.gravity_mps2)
        for o in self.elems:
            mbs.AddLoad(
                LoadMassProportional(
                    markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=o)), loadVector=gvec
                )
            )
        # band drive: all six coordinates of each band node follow offset user functions
        gnode = mbs.AddNode(NodePointGround())
        mg = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=gnode, coordinate=0))
        self.drive_rest = np.zeros((len(self.band), 6))
        self.drive_motion: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.drive_t = (0.0, 1.0)
        self._drive_cache: tuple[float, np.ndarray] | None = None
        for j, i in enumerate(self.band):
            for c in range(6):
                mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=self.nodes[i], coordinate=c))
                mbs.AddObject(
                    ObjectConnectorCoordinate(markerNumbers=[mg, mc], offsetUserFunction=self._drive_fn(j, c))
                )
        # contact points: ground marker at the origin and rod points
        ground = mbs.AddObject(ObjectGround())
        m0 = mbs.AddMarker(MarkerBodyPosition(bodyNumber=ground, localPosition=[0.0, 0.0, 0.0]))
        self.flat = rod.end.shape != "hemisphere"
        self.contact_markers = []
        for i in range(n if self.flat else n + 1):  # a flat end: the end body replaces the tip sphere
            self.contact_markers.append(mbs.AddMarker(MarkerNodePosition(nodeNumber=self.nodes[i])))
        if opts.midpoints:
            for o in self.elems:
                mk = mbs.AddMarker(MarkerBodyPosition(bodyNumber=o, localPosition=[0.0, 0.0, 0.0]))
                self.contact_markers.append(mk)
        hole = task.hole
        self.hole_dims = (
            (0.5 * rod.diameter_mm + hole.clearance_mm) * 1e-3,
            hole.depth_mm * 1e-3,
            hole.holder_half_width_mm * 1e-3,
            hole.holder_depth_mm * 1e-3,
        )
        self.radius = rod.radius_mm * 1e-3
        self.mu = task.contact.mu_dynamic
        self.max_pen = np.zeros(1)
        self.contact_objs = [
            mbs.AddObject(
                ObjectConnectorCartesianSpringDamper(
                    markerNumbers=[m0, mk],
                    stiffness=[0.0] * 3,
                    damping=[0.0] * 3,
                    springForceUserFunction=self._contact_fn,
                )
            )
            for mk in self.contact_markers
        ]
        # entry-edge contact: one sliding point per element, moved before every time step to where the
        # element crosses the entry plane y = 0 and active only there (fixed samples miss the edge:
        # the distance to a 2 mm-radius edge grows quadratically between samples)
        self.edge_markers, self.edge_objs = [], []
        self.edge_on = np.zeros(n, dtype=bool)
        for e, o in enumerate(self.elems):
            mk = mbs.AddMarker(MarkerBodyPosition(bodyNumber=o, localPosition=[0.0, 0.0, 0.0]))
            self.edge_markers.append(mk)
            self.edge_objs.append(
                mbs.AddObject(
                    ObjectConnectorCartesianSpringDamper(
                        markerNumbers=[m0, mk],
                        stiffness=[0.0] * 3,
                        damping=[0.0] * 3,
                        springForceUserFunction=self._edge_fn(e),
                    )
                )
            )
        self.end = None
        if self.flat:
            self.end = FlatEnd(
                self.radius,
                rod.end.rim_radius_mm() * 1e-3,
                *self.hole_dims,
                opts.contact_stiffness,
                opts.contact_damping,
                opts.contact_smoothing,
                self.mu,
                opts.friction_velocity,
            )
            mg_rigid = mbs.AddMarker(MarkerBodyRigid(bodyNumber=ground, localPosition=[0.0, 0.0, 0.0]))
            m_tip = mbs.AddMarker(MarkerNodeRigid(nodeNumber=self.nodes[-1]))
            self.end_obj = mbs.AddObject(
                ObjectConnectorRigidBodySpringDamper(
                    markerNumbers=[mg_rigid, m_tip], springForceTorqueUserFunction=self._end_fn
                )
            )
        mbs.SetPreStepUserFunction(self._pre_step)
        mbs.Assemble()
        self.n_ode2 = len(mbs.systemData.GetODE2Coordinates())
        self.sim = self._settings()

    # -- user functions ------------------------------------------------------------------------------
    def _drive_fn(self, j: int, c: int):
        def fn(mbs, t, itemNumber, lOffset):
            return float(self.drive_at(t)[j, c])

        return fn

    def drive(self, position_mm: np.ndarray, rotation: np.ndarray, action: np.ndarray, t0: float, dt: float) -> None:
        """Make the band follow one control: from the gripper pose, ``action[:3]`` mm and the rotation vector
        ``action[3:]`` degrees (world frame), at constant rate from time ``t0`` over ``dt``."""
        a = np.asarray(action, dtype=float)
        self.drive_motion = (np.asarray(position_mm, dtype=float), np.asarray(rotation, dtype=float), a[:3],
                             np.radians(a[3:]))
        self.drive_t = (float(t0), float(dt))
        self._drive_cache = None

    def drive_at(self, t: float) -> np.ndarray:
        """The band nodes' coordinates at time ``t``: :meth:`band_targets` of the gripper pose after the
        fraction of the control elapsed, so a control cut at any fraction leaves the band exactly where the
        committed gripper pose holds it (one evaluation per distinct time, shared by the 6 × band drives)."""
        if self.drive_motion is None:
            return self.drive_rest
        if self._drive_cache is None or self._drive_cache[0] != t:
            t0, dt = self.drive_t
            self._drive_cache = (t, self.band_targets(*self.gripper_at(min(1.0, max(0.0, (t - t0) / dt)))))
        return self._drive_cache[1]

    def gripper_at(self, fraction: float) -> tuple[np.ndarray, np.ndarray]:
        """The gripper pose (mm, rotation matrix) after ``fraction`` of the current control's motion."""
        from rodforesight.core.geometry import rotvec_to_matrix

        c0, R0, da, dR = self.drive_motion
        return c0 + fraction * da, rotvec_to_matrix(fraction * dR) @ R0

    def contact_points(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (m, m/s) of every contact point for coordinates ``q``."""
        pos = self.positions(q)
        vel = self.positions(v) - self.ref_points if v is not None else np.zeros_like(pos)
        k = len(pos) - 1 if self.flat else len(pos)  # a flat end: no tip sphere
        pts, vels = [pos[:k]], [vel[:k]]
        if self.opts.midpoints:
            pts.append(0.5 * (pos[1:] + pos[:-1]))
            vels.append(0.5 * (vel[1:] + vel[:-1]))
        for e, xl in self.edge_points(pos):
            w = xl / float(self.s[e + 1] - self.s[e]) + 0.5
            pts.append(((1 - w) * pos[e] + w * pos[e + 1])[None])
            vels.append(((1 - w) * vel[e] + w * vel[e + 1])[None])
        return np.concatenate(pts), np.concatenate(vels)

    def min_gap(self, q: np.ndarray) -> float:
        """Smallest surface gap (m) over the contact points (and the flat end body)."""
        pts, _ = self.contact_points(q)
        g = min(hole_distance(p, *self.hole_dims)[0] for p in pts) - self.radius
        if self.end is not None:
            g = min(g, self.end_contact(q, np.zeros_like(q))[2])
        return g

    def end_contact(self, q: np.ndarray, v: np.ndarray):
        """The flat end's (force, moment about the tip node, smallest gap, contact count) at ``q``, ``v``."""
        idx = self.mbs.GetNodeODE2Index(self.nodes[-1])
        x = self.ref_points[-1] + q[idx : idx + 3]
        A = self.tip_rotation(q) @ X_TO_Y  # node frame: beam axis on local x
        import exudyn as exu

        w = np.asarray(self.mbs.GetNodeOutput(self.nodes[-1], exu.OutputVariableType.AngularVelocity))
        if not np.any(v):
            w = np.zeros(3)
        return self.end.contacts(x, A, v[idx : idx + 3], w)

    def _end_fn(self, mbs, t, itemNumber, displacement, rotation, velocity, angularVelocity, stiffness, damping,
                rotJ0, rotJ1, offset):
        import exudyn.rigidBodyUtilities as rbu

        # ground marker at the origin with the identity frame: ``displacement`` is the tip node's position,
        # ``rotation`` its Tait-Bryan xyz angles (rotJ1 is the marker's joint frame, the identity here);
        # the returned wrench, negated, acts on the tip node in world coordinates (checked on a cantilever:
        # F L³/3EI and M L²/2EI to 0.1 %)
        A = np.asarray(rbu.RotXYZ2RotationMatrix(np.asarray(rotation)))
        f, m, gap, _ = self.end.contacts(np.asarray(displacement), A, np.asarray(velocity), np.asarray(angularVelocity))
        if -gap > self.max_pen[0]:
            self.max_pen[0] = -gap
        return list(-f) + list(-m)  # the connector applies minus the returned wrench to its second marker

    def edge_points(self, pos: np.ndarray) -> list[tuple[int, float]]:
        """(element, local x) where an element crosses the entry plane y = 0."""
        out = []
        for e in range(len(self.elems)):
            y0, y1 = pos[e, 1], pos[e + 1, 1]
            if (y0 < 0.0) != (y1 < 0.0):
                xi = y0 / (y0 - y1)
                ell = float(self.s[e + 1] - self.s[e])
                if self.flat and e == len(self.elems) - 1:
                    xi = min(xi, 1.0 - self.radius / ell)  # stop one rod radius before the end face
                out.append((e, (xi - 0.5) * ell))
        return out

    def update_edge_contacts(self, q: np.ndarray) -> None:
        """Place and (de)activate the sliding entry-edge contact points for coordinates ``q``."""
        pos = self.positions(q)
        active = dict(self.edge_points(pos))
        for e, mk in enumerate(self.edge_markers):
            on = e in active
            if on:
                self.mbs.SetMarkerParameter(mk, "localPosition", [active[e], 0.0, 0.0])
            self.edge_on[e] = on

    def _pre_step(self, mbs, t) -> bool:
        self.update_edge_contacts(np.asarray(mbs.systemData.GetODE2Coordinates()))
        return True

    def rod_contacts(self, q: np.ndarray, v: np.ndarray):
        """Per contact point: (holder force on the rod (N), point (m), surface gap (m)); the flat end body
        last, as its (force, moment about the tip node) with the tip node as its point."""
        pts, vels = self.contact_points(q, v)
        out = []
        for p, pv in zip(pts, vels, strict=True):
            f, gap = self.contact_force(p, pv)
            out.append((f, np.zeros(3), p, gap, int(gap < 0)))
        if self.end is not None:
            idx = self.mbs.GetNodeODE2Index(self.nodes[-1])
            f, mom, gap, k = self.end_contact(q, v)
            out.append((f, mom, self.ref_points[-1] + q[idx : idx + 3], gap, k))
        return out

    def contact_summary(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, int, float]:
        """Summed holder force on the rod (N), active contact count and smallest surface gap (m)."""
        force, count, gmin = np.zeros(3), 0, math.inf
        for f, _, _, gap, k in self.rod_contacts(q, v):
            gmin = min(gmin, gap)
            if k:
                force, count = force + f, count + k
        return force, count, gmin

    def grasp_wrench(self, q: np.ndarray, v: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force (N) and moment about ``centre`` (N·m) the grasp applies to the rod: minus the holder's contact
        force and its moment (quasi-statically the grasp balances them; weight and inertia are below 0.1 N),
        the same quantity as on the native backend."""
        force, moment = np.zeros(3), np.zeros(3)
        for f, mom, p, _, k in self.rod_contacts(q, v):
            if k:
                force += f
                moment += mom + np.cross(p - centre, f)
        return -force, -moment

    def contact_force(self, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, float]:
        """Force on the rod point at ``p`` moving with ``v`` (SI), and its surface gap (m)."""
        d, nrm = hole_distance(p, *self.hole_dims)
        gap = d - self.radius
        if gap >= 0.0:
            return np.zeros(3), gap
        vn = float(np.dot(v, nrm))
        pen, delta = -gap, self.opts.contact_smoothing
        # C1 penalty (quadratic over the first ``delta`` of penetration) and damping that fades in with it:
        # a kinked force-gap law stalled Newton at the entry edge for the light PA66 rod
        elastic = 0.5 * pen * pen / delta if pen < delta else pen - 0.5 * delta
        fn = self.opts.contact_stiffness * elastic - self.opts.contact_damping * vn * min(1.0, pen / delta)
        fn = max(fn, 0.0)
        vt = v - vn * nrm
        speed = math.sqrt(float(np.dot(vt, vt)) + self.opts.friction_velocity**2)
        return fn * nrm - self.mu * fn * vt / speed, gap

    def _edge_fn(self, e: int):
        zero = [0.0, 0.0, 0.0]

        def fn(mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset):
            if not self.edge_on[e]:
                return zero
            return self._contact_fn(mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset)

        return fn

    def _contact_fn(self, mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset):
        f, gap = self.contact_force(np.asarray(displacement), np.asarray(velocity))
        if -gap > self.max_pen[0]:
            self.max_pen[0] = -gap
        return list(-f)  # the connector applies -f to its second marker (the rod point)

    def _settings(self):
        import exudyn as exu

        sim = exu.SimulationSettings()
        sim.solution.file.write = False
        ti = sim.timeIntegration
        ti.verboseMode = 0
        ti.generalizedAlpha.spectralRadius = self.opts.spectral_radius
        ti.generalizedAlpha.computeInitialAccelerations = True
        ti.newton.relativeTolerance = self.opts.newton_tolerance
        ti.newton.absoluteTolerance = self.opts.newton_tolerance
        ti.newton.maxIterations = 12
        ti.adaptiveStep = True
        ti.minimumStepSize = self.opts.step_size / 64
        sim.linearSolver.solverType = exu.LinearSolverType.EigenSparse
        sim.show.statistics = False
        sim.show.computationTime = False
        return sim

    # -- state -------------------------------------------------------------------------------------
    def band_targets(self, position_mm: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Coordinates (displacement, angle offsets) of the band nodes for a gripper pose."""
        c = position_mm * 1e-3
        ang = _rxyz(rotation @ X_TO_Y) - self.ref_angles
        out = np.zeros((len(self.band), 6))
        for j, i in enumerate(self.band):
            p = c + rotation @ np.array([0.0, self.s[i] - self.sc, 0.0])
            out[j, :3] = p - self.ref_points[i]
            out[j, 3:] = ang
        return out

    def straight_coordinates(self, position_mm: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """ODE2 coordinates of the straight rod held by a gripper at this pose."""
        q = np.zeros(self.n_ode2)
        c = position_mm * 1e-3
        ang = _rxyz(rotation @ X_TO_Y) - self.ref_angles
        for i, nd in enumerate(self.nodes):
            p = c + rotation @ np.array([0.0, self.s[i] - self.sc, 0.0])
            idx = self.mbs.GetNodeODE2Index(nd)
            q[idx : idx + 3] = p - self.ref_points[i]
            q[idx + 3 : idx + 6] = ang
        return q

    def load(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the initial configuration (where the next solve starts) and the current one."""
        import exudyn as exu

        sd = self.mbs.systemData
        for cfg in (exu.ConfigurationType.Initial, exu.ConfigurationType.Current):
            sd.SetODE2Coordinates(list(q), configuration=cfg)
            sd.SetODE2Coordinates_t(list(v), configuration=cfg)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Current coordinates and velocities."""
        sd = self.mbs.systemData
        return np.array(sd.GetODE2Coordinates()), np.array(sd.GetODE2Coordinates_t())

    def positions(self, q: np.ndarray) -> np.ndarray:
        """Node positions (m) for coordinates ``q``."""
        out = np.empty((len(self.nodes), 3))
        for i, nd in enumerate(self.nodes):
            idx = self.mbs.GetNodeODE2Index(nd)
            out[i] = self.ref_points[i] + q[idx : idx + 3]
        return out

    def tip_rotation(self, q: np.ndarray) -> np.ndarray:
        """Section rotation (rod axis on body +y) of the tip node."""
        import exudyn.rigidBodyUtilities as rbu

        idx = self.mbs.GetNodeODE2Index(self.nodes[-1])
        R = np.asarray(rbu.RotXYZ2RotationMatrix(self.ref_angles + q[idx + 3 : idx + 6]))
        return R @ X_TO_Y.T


class ExudynBackend(RodBackend):
    """Rod insertion in Exudyn (see the module docstring for the model and its cost)."""

    name = "exudyn"
    capabilities = Capabilities(
        statics=True, plasticity=False, barrier_contact=False, friction=True, batch=False, exact_copy=True,
        force_limit=True,
    )

    def __init__(self, task: TaskSpec | None = None, **options: Any) -> None:
        super().__init__(task)
        self.options = ExudynOptions.from_options(options)
        self.capabilities.require(self.name, **{k: True for k in self.options.require})
        self._models: dict[ModelKey, _Model] = {}

    def _model(self, key: ModelKey) -> _Model:
        if key not in self._models:
            if len(self._models) >= 8:
                self._models.pop(next(iter(self._models)))
            self._models[key] = _Model(self.task, key, self.options)
        return self._models[key]

    def reset(self, case: InsertionCase) -> ExudynState:
        """Straight rod at the case's initial distal geometry, at rest."""
        key = ModelKey(case.material, float(case.diameter_mm), int(case.grasp))
        m = self._model(key)
        task = self.task.with_diameter(case.diameter_mm)
        pose = straight_pose(case.initial_g, task.rod.length_mm)
        c = pose.point(task.grasp.centre(case.grasp, task.rod))
        q = m.straight_coordinates(c, pose.rotation)
        return ExudynState(0.0, key, q, np.zeros_like(q), c, pose.rotation.copy(), {"case": case.id})

    @staticmethod
    def _solve(m: _Model, sim: Any, q: np.ndarray, v: np.ndarray, *, full_newton: bool) -> tuple[bool, str | None]:
        """One generalized-alpha solve over the simulation settings' interval from coordinates ``q`` and
        velocities ``v``: (converged, why not)."""
        import exudyn as exu

        m.load(q, v)
        m.update_edge_contacts(q)
        m.max_pen[0] = 0.0
        sim.timeIntegration.newton.useModifiedNewton = not full_newton
        method = "full Newton" if full_newton else "modified Newton"
        exu.config.printToConsole = False
        try:
            if m.mbs.SolveDynamic(sim, solverType=exu.DynamicSolverType.GeneralizedAlpha, showHints=False,
                                  showCausingItems=False):
                return True, None
            return False, f"exudyn: {method} did not converge at the minimum step h/64"
        except Exception as exc:  # SolverError: Newton failed at the minimum step size
            return False, f"{_short_reason(exc)} ({method} at the minimum step h/64)"
        finally:
            exu.config.printToConsole = True
            sim.timeIntegration.newton.useModifiedNewton = True

    def step(self, state: ExudynState, action: np.ndarray, dt: float = 0.05) -> tuple[ExudynState, StepInfo]:
        """One control interval with generalized-alpha; a failed solve returns the input state.

        The gripper moves at constant rate over the whole control (translation and rotation vector), and the
        band is held at its exact pose at every time (:meth:`_Model.drive_at`). With a force-limited robot
        the control is solved in ``limit_pieces`` time slices; a slice whose grasp reaction passes the limit
        is solved again from its start (the saved coordinates and velocities) up to a bisected time
        (:func:`~rodforesight.core.physics.limit.control_motion`): the gripper has then executed that
        fraction of its motion, and the arm holds that state for the rest of the control.
        """

        a = np.asarray(action, dtype=float)
        if not (dt > 0 and math.isfinite(dt)):
            raise UserError(f"dt={dt!r} must be a positive finite number of seconds")
        bad = nonfinite_action(a)  # RodBackend contract: a recorded failure, the input state unchanged
        if bad:
            return state, StepInfo(False, substeps=0, reason=bad)
        m = self._model(state.key)
        m.drive(state.gripper_position_mm, state.gripper_rotation, a, state.time, dt)
        steps = max(1, int(round(dt / self.options.step_size)))
        effort = {"steps": 0, "attempts": 0, "newton": 0}
        t0 = time.perf_counter()
        start = _Slice(state.q, state.v, state.grasp_force, state.grasp_torque, 0.0, 0.0)

        def advance(piece: _Slice, f0: float, f1: float):
            out = self._advance(m, state, a, dt, steps, piece, f0, f1, effort)
            return (None, out) if isinstance(out, str) else (out, self._ratio(out))

        robot = self.task.robot
        run = control_motion(advance, start, self._ratio(start), robot, self.options.limit_pieces)
        end, fraction, stopped, reason = run.state, run.fraction, run.stopped, run.reason
        if end is None:
            return state, StepInfo(False, substeps=steps, reason=reason,
                                   extras={"solver_attempts": effort["attempts"]})
        q, v = end.q, end.v
        m.load(q, v)  # a later bisection trial may have left another state in the system (the end body's ω)
        force, count, gmin = m.contact_summary(q, v)
        strain = peak_bending_strain(m.positions(q) * 1e3, 0.5 * state.key.diameter_mm)
        c_end, R_end = m.gripper_at(fraction)
        new = ExudynState(state.time + dt, state.key, q, v, c_end, R_end, dict(state.meta),
                          end.grasp_force.copy(), end.grasp_torque.copy())
        F, M = float(np.linalg.norm(end.grasp_force)), float(np.linalg.norm(end.grasp_torque))
        info = StepInfo(
            True,
            substeps=effort["steps"],
            newton_iterations=effort["newton"],
            contact_force_n=force,
            contact_count=count,
            min_gap_mm=gmin * 1e3,
            extras={
                "max_penetration_mm": end.penetration_mm,
                "max_trial_penetration_mm": end.trial_penetration_mm,
                "wall_s": time.perf_counter() - t0,
                "solver_attempts": effort["attempts"],
                "max_bending_strain": strain,
                "beyond_yield": strain > m.material.yield_strain,
            },
            executed_fraction=float(fraction),
            grasp_force_n=F,
            grasp_torque_nm=M,
        )
        if stopped:
            info.limited = robot.binding(F, M)
            info.reason = limit_reason(robot, info.limited, fraction)
            info.extras["lag_mm"] = float((1.0 - fraction) * np.linalg.norm(a[:3]))
            info.extras["lag_deg"] = float((1.0 - fraction) * np.linalg.norm(a[3:]))
        return new, info

    def _ratio(self, piece: _Slice) -> float:
        return self.task.robot.ratio(np.linalg.norm(piece.grasp_force), np.linalg.norm(piece.grasp_torque))

    def _advance(self, m: _Model, state: ExudynState, a: np.ndarray, dt: float, steps: int, piece: _Slice,
                 f0: float, f1: float, effort: dict) -> _Slice | str:
        """Solve from ``piece`` (time ``f0`` of the control) to time ``f1`` (modified Newton, then full Newton
        once if enabled); the end slice with its grasp wrench, or why it failed."""
        sim = m.sim
        k = max(1, int(round((f1 - f0) * steps)))
        sim.timeIntegration.startTime = state.time + f0 * dt
        sim.timeIntegration.endTime = state.time + f1 * dt
        sim.timeIntegration.numberOfSteps = k
        effort["steps"] += k
        ok, reason = self._solve(m, sim, piece.q, piece.v, full_newton=False)
        effort["attempts"] += 1
        if not ok and self.options.full_newton_retry:
            ok, reason = self._solve(m, sim, piece.q, piece.v, full_newton=True)
            effort["attempts"] += 1
        q, v = m.read()
        if ok and not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            ok, reason = False, "exudyn: non-finite coordinates"
        trial_pen_mm = float(m.max_pen[0]) * 1e3  # over every Newton trial, not only the solution
        pen_mm = max(0.0, -m.min_gap(q)) * 1e3 if ok else trial_pen_mm
        if ok and pen_mm > self.options.max_penetration_mm:
            ok, reason = (
                False,
                (
                    f"exudyn: penetration {pen_mm:.3g} mm exceeds max_penetration_mm="
                    f"{self.options.max_penetration_mm} (contact cannot resolve the motion)"
                ),
            )
        if not ok:
            return reason
        solver = m.mbs.sys.get("dynamicSolver")
        effort["newton"] += int(getattr(getattr(solver, "it", None), "newtonStepsCount", 0) or 0)
        centre = (state.gripper_position_mm + f1 * a[:3]) * 1e-3
        F, M = m.grasp_wrench(q, v, centre)
        return _Slice(q, v, F, M, max(pen_mm, piece.penetration_mm), max(trial_pen_mm, piece.trial_penetration_mm))

    def geometry(self, state: ExudynState) -> Geometry:
        """Node centreline (mm); tip tangent from the tip node's section frame."""
        m = self._model(state.key)
        pts = m.positions(state.q) * 1e3
        t = m.tip_rotation(state.q)[:, 1]
        return Geometry(
            g=g_from_tip(pts[-1], t),
            centreline=pts,
            radius_mm=0.5 * state.key.diameter_mm,
            gripper_position=state.gripper_position_mm.copy(),
            gripper_rotation=state.gripper_rotation.copy(),
            time_s=state.time,
        )

    def statics(self, problem: StaticsProblem) -> StaticsResult:
        """Cantilever equilibrium with Exudyn's static solver (see :mod:`.statics`)."""
        from .statics import solve_statics

        return solve_statics(problem, self.options)

    def describe(self) -> dict[str, Any]:
        """Name, capabilities, engine version and solver options."""
        import exudyn as exu

        return {
            **super().describe(),
            "engine": f"exudyn {exu.__version__}",
            "rod_end": (
                "hemisphere (the tip node's contact sphere of the rod radius)"
                if self.task.rod.end.shape == "hemisphere"
                else f"{self.task.rod.end.shape}: flat end face, rim rounded {self.task.rod.end.rim_radius_mm():g} mm "
                "(end body on the tip node: 32 rim balls + 128 entry-edge points, one rigid-body contact wrench)"
            ),
            "options": {f.name: getattr(self.options, f.name) for f in fields(self.options)},
        }
