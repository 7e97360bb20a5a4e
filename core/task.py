"""The insertion task: rod, hole, grasp, contact, action spaces and success rules of both stages.

Units follow the paper: millimetres and degrees for geometry, actions and tolerances; SI inside the
physics backends. The hole frame has its origin at the centre of the hole's entry face, +y pointing
into the hole; it is aligned with the world frame, whose gravity points along -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rodforesight.core.errors import UserError

from .geometry import radial_error, tilt_error
from .materials import Material, get_material, material_table

AXES = ("x", "y", "z")
WORKPIECE_STREAM = 0xB04E  # second entropy word of a case's workpiece draws (HoleSpec.face_normal)
ACTION_NAMES = ("dx_mm", "dy_mm", "dz_mm", "rx_deg", "ry_deg", "rz_deg")


def _positive(owner: str, name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise UserError(f"{owner}.{name}={value!r} must be a positive finite number")


def _counts(owner: str, spec: object, minimum: dict[str, int]) -> None:
    """Integer settings (budgets, frame counts) at or above their minimum; ValueError naming the field."""
    for name, lo in minimum.items():
        v = getattr(spec, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise UserError(f"{owner}.{name}={v!r} must be an integer >= {lo}")


ROD_END_SHAPES = ("flat", "chamfer", "hemisphere")


@dataclass(frozen=True)
class RodEndSpec:
    """Geometry of the rod's distal end (the end that enters the hole).

    ``flat``: a flat end face (a disc of the rod radius at the distal section) whose rim is rounded with
    ``edge_radius_mm``. ``chamfer``: a flat face with a 45°-class chamfer of ``chamfer_length_mm``
    (axial length) and ``chamfer_angle_deg`` (from the rod axis). ``hemisphere``: a hemispherical end
    of the rod radius centred on the distal section (it self-centres on the hole's entry edge). The
    distal section (the rod's last node, at arc length ``length_mm``) is the end
    face for ``flat``/``chamfer`` and the hemisphere's centre for ``hemisphere``.
    """

    shape: str = "flat"
    edge_radius_mm: float = 0.2
    chamfer_length_mm: float = 0.5
    chamfer_angle_deg: float = 45.0

    def __post_init__(self) -> None:
        if self.shape not in ROD_END_SHAPES:
            allowed = ", ".join(ROD_END_SHAPES)
            raise UserError(f"rod.end.shape={self.shape!r} is not a rod end shape; allowed: {allowed}")
        _positive("rod.end", "edge_radius_mm", self.edge_radius_mm)
        _positive("rod.end", "chamfer_length_mm", self.chamfer_length_mm)
        a = self.chamfer_angle_deg
        if not (isinstance(a, int | float) and math.isfinite(a) and 0 < a < 90):
            raise UserError(f"rod.end.chamfer_angle_deg={a!r} must lie in (0, 90) degrees")

    def rim_radius_mm(self) -> float:
        """Radius of the rounding of the end-face rim: ``edge_radius_mm`` (flat) or the chamfer's radial
        depth ``chamfer_length_mm · tan(angle)`` (chamfer, modelled as a rounded rim of that size)."""
        if self.shape == "chamfer":
            return self.chamfer_length_mm * math.tan(math.radians(self.chamfer_angle_deg))
        return self.edge_radius_mm


@dataclass(frozen=True)
class RodSpec:
    """Rod geometry and discretisation (100 mm × 4 mm, 20 elements in the paper) and its distal end."""

    length_mm: float = 100.0
    diameter_mm: float = 4.0
    elements: int = 20
    end: RodEndSpec = field(default_factory=RodEndSpec)

    def __post_init__(self) -> None:
        _positive("rod", "length_mm", self.length_mm)
        _positive("rod", "diameter_mm", self.diameter_mm)
        if not isinstance(self.elements, int) or self.elements < 2:
            raise UserError(f"rod.elements={self.elements!r} must be an integer >= 2")
        if self.diameter_mm >= self.length_mm:
            raise UserError(f"rod.diameter_mm={self.diameter_mm} must be smaller than length_mm")
        if not isinstance(self.end, RodEndSpec):
            raise UserError(f"rod.end={self.end!r} must be a RodEndSpec")
        if self.end.shape != "hemisphere" and not (self.end.rim_radius_mm() < 0.5 * self.radius_mm):
            name = "edge_radius_mm" if self.end.shape == "flat" else "chamfer_length_mm"
            raise UserError(
                f"rod.end.{name}: the rim rounding {self.end.rim_radius_mm():g} mm must be below half the rod "
                f"radius ({0.5 * self.radius_mm:g} mm)"
            )

    @property
    def radius_mm(self) -> float:
        """Section radius."""
        return 0.5 * self.diameter_mm


@dataclass(frozen=True)
class HoleSpec:
    """Blind cylindrical hole in a holder block; hole diameter = rod diameter + 2 × clearance."""

    clearance_mm: float = 0.5
    depth_mm: float = 20.0
    holder_half_width_mm: float = 20.0  # block extent in x and z: [-w, w]
    holder_depth_mm: float = 30.0  # block extent in y: [0, holder_depth]
    entry_chamfer_mm: float = 0.0  # 45° chamfer of the entry edge (radial = axial size); 0: sharp edge
    perpendicularity_mm: float = 0.8  # bore axis to entry face, tolerance zone diameter (calibrated)

    def __post_init__(self) -> None:
        for name in ("clearance_mm", "depth_mm", "holder_half_width_mm", "holder_depth_mm"):
            _positive("hole", name, getattr(self, name))
        t = self.perpendicularity_mm
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or not 0 <= t < self.depth_mm:
            raise UserError(f"hole.perpendicularity_mm={t!r} must be a finite number in [0, depth_mm={self.depth_mm})")
        c = self.entry_chamfer_mm
        if not (isinstance(c, int | float) and math.isfinite(c) and 0 <= c < self.depth_mm):
            raise UserError(f"hole.entry_chamfer_mm={c!r} must be a finite number in [0, depth_mm={self.depth_mm})")
        if self.holder_depth_mm <= self.depth_mm:
            raise UserError(
                f"hole.holder_depth_mm={self.holder_depth_mm} must exceed hole.depth_mm={self.depth_mm}"
            )

    def diameter_mm(self, rod_diameter_mm: float) -> float:
        """Hole diameter for a rod of the given diameter."""
        return rod_diameter_mm + 2.0 * self.clearance_mm

    def render_args(self, case_seed: int) -> dict:
        """What a renderer is told of one case's workpiece: its entry-face normal when the tolerance is not 0."""
        return {"face_normal": self.face_normal(case_seed)} if self.perpendicularity_mm else {}

    def face_normal(self, case_seed: int) -> np.ndarray:
        """Unit normal of the entry face (pointing into the hole), hole frame, for one workpiece.

        A drilled bore is square to its entry face only to a tolerance: ISO 2768-2 (general geometrical
        tolerances) puts the axis of a feature toleranced for perpendicularity inside a cylinder of
        diameter ``perpendicularity_mm`` perpendicular to the datum face, over the feature's length (class
        K, the usual "ISO 2768-mK" on drawings: 0.4 mm for lengths up to 100 mm; H 0.2, L 0.6). The bore's
        entry and bottom centres are drawn uniformly in that disc (the part is anywhere inside its
        tolerance), so its tilt from the face normal is their difference over ``depth_mm``. The default,
        0.8 mm, is the one magnitude of the hand-off regime calibrated rather than cited: the paper does
        not describe its holder, and 0.8 mm (a part made a third coarser than ISO 2768-L, e.g. drilled
        without a fixture) gives Stage 1 the paper's hand-off tilt on a calibration case set drawn with
        another seed (docs/perception.md); 0.4 is ISO 2768-mK. Cameras see
        the face, not the bore: the face normal is what the perception takes for the hole axis. The draw
        is a property of the case (its seed), the same for every controller and run seed. The physics
        keeps the entry edge in the plane square to the bore: the tilted face would move the edge along the
        bore by ``r · tan(tilt)``, 0.05 mm at the median tilt and 0.1 mm at the largest (``t / depth``) for a
        4 mm rod, against the 0.5 mm clearance.
        """
        if self.perpendicularity_mm == 0:
            return np.array([0.0, 1.0, 0.0])
        rng = np.random.default_rng(np.random.SeedSequence([int(case_seed), WORKPIECE_STREAM]))
        radius = 0.5 * self.perpendicularity_mm
        ends = []
        for _ in range(2):
            r, a = radius * math.sqrt(rng.random()), 2 * math.pi * rng.random()
            ends.append((r * math.cos(a), r * math.sin(a)))
        (x0, z0), (x1, z1) = ends  # bore axis at the entry and at the bottom, relative to the face's square
        n = np.array([x0 - x1, self.depth_mm, z0 - z1])
        return n / np.linalg.norm(n)


@dataclass(frozen=True)
class GraspSpec:
    """The gripper holds a band of the rod; three band positions measured from the proximal end."""

    band_mm: float = 10.0
    locations_mm: tuple[float, ...] = (0.0, 15.0, 30.0)  # band start, from the proximal end

    def __post_init__(self) -> None:
        _positive("grasp", "band_mm", self.band_mm)
        if len(self.locations_mm) != 3 or any(s < 0 for s in self.locations_mm):
            raise UserError(f"grasp.locations_mm={self.locations_mm!r} must be three values >= 0")

    def band(self, grasp: int, rod: RodSpec) -> tuple[float, float]:
        """Arc-length interval [s0, s1] (mm from the proximal end) held by the gripper."""
        if grasp not in range(len(self.locations_mm)):
            raise UserError(f"grasp={grasp!r} is not a grasp location; allowed: 0, 1, 2")
        s0 = self.locations_mm[grasp]
        s1 = s0 + self.band_mm
        if s1 >= rod.length_mm:
            raise UserError(f"grasp band [{s0}, {s1}] mm does not fit a {rod.length_mm} mm rod")
        return s0, s1

    def centre(self, grasp: int, rod: RodSpec) -> float:
        """Arc length of the band centre, the point about which gripper rotations act."""
        s0, s1 = self.band(grasp, rod)
        return 0.5 * (s0 + s1)


@dataclass(frozen=True)
class ContactSpec:
    """Rod–hole contact: barrier stiffness scale and Coulomb friction (paper: 1e4 N/m, 0.20 / 0.15)."""

    stiffness_n_per_m: float = 1e4
    mu_static: float = 0.20
    mu_dynamic: float = 0.15
    activation_mm: float = 0.1  # barrier acts for surface gaps below this distance

    def __post_init__(self) -> None:
        _positive("contact", "stiffness_n_per_m", self.stiffness_n_per_m)
        _positive("contact", "activation_mm", self.activation_mm)
        if not (0 <= self.mu_dynamic <= self.mu_static):
            raise UserError(
                f"contact.mu_dynamic={self.mu_dynamic} must lie in [0, mu_static={self.mu_static}]"
            )


ROBOT_MODES = ("limited", "displacement")


@dataclass(frozen=True)
class RobotSpec:
    """The arm that carries the grasp: how hard it may push and twist, and how stiffly it holds the rod.

    ``limited`` (the default): a force- and torque-limited collaborative arm. A control whose grasp
    reaction would exceed ``force_limit_n`` (the magnitude of the force the grasp applies to the rod) or
    ``torque_limit_nm`` (the moment about the band centre) stops where the limit is reached, the arm
    holding that pose for the rest of the control; the step converges and says so (``StepInfo.limited``,
    ``executed_fraction``). ``displacement``: the grasp follows every commanded motion exactly, whatever
    the reaction (the paper's displacement-controlled gripper), for comparison with its tables.

    Defaults are Franka Emika's documented figures: the Cartesian collision thresholds of the libfranka
    motion examples, 20 N on each force axis and 25 N·m on each moment axis
    (``robot.setCollisionBehavior(..., {{20, 20, 20, 25, 25, 25}}, ...)`` in
    ``examples/generate_cartesian_pose_motion.cpp``, github.com/frankaemika/libfranka), and the Cartesian
    impedance the examples set, 3000 N/m and 300 N·m/rad (``robot.setCartesianImpedance({{3000, 3000, 3000,
    300, 300, 300}})`` in ``examples/examples_common.cpp``), which is also the top of KUKA's LBR iiwa
    Cartesian impedance range (translational 0-5000 N/m, rotational 0-300 N·m/rad; libiiwa's
    ``set_cartesian_stiffness``). The stiffness is the arm's compliance once it stalls at a limit: the
    commanded remainder of a stopped control is taken up by it (``lag_mm = (1 - fraction) |Δp|``, its
    spring wrench capped at the limit). ``limit_tolerance``: a stopped control commits a reaction within
    ``[1 - limit_tolerance, 1]`` of the limit it reached.
    """

    mode: str = "limited"
    force_limit_n: float = 20.0
    torque_limit_nm: float = 25.0
    translational_stiffness_n_per_m: float = 3000.0
    rotational_stiffness_nm_per_rad: float = 300.0
    limit_tolerance: float = 0.05

    def __post_init__(self) -> None:
        if self.mode not in ROBOT_MODES:
            raise UserError(f"robot.mode={self.mode!r} is not a robot mode; allowed: {', '.join(ROBOT_MODES)}")
        for name in ("force_limit_n", "torque_limit_nm", "translational_stiffness_n_per_m",
                     "rotational_stiffness_nm_per_rad"):
            _positive("robot", name, getattr(self, name))
        t = self.limit_tolerance
        if isinstance(t, bool) or not (isinstance(t, int | float) and math.isfinite(t) and 0 < t < 1):
            raise UserError(f"robot.limit_tolerance={t!r} must lie in (0, 1)")

    @property
    def limited(self) -> bool:
        """Whether the arm stops at its force and torque limits (``mode == "limited"``)."""
        return self.mode == "limited"

    def ratio(self, force_n: float, torque_nm: float) -> float:
        """How far a grasp reaction is into the limits: max(|F| / force limit, |M| / torque limit)."""
        return max(float(force_n) / self.force_limit_n, float(torque_nm) / self.torque_limit_nm)

    def binding(self, force_n: float, torque_nm: float) -> str:
        """Which limit a reaction is nearer: ``"force"`` or ``"torque"``."""
        return "force" if force_n / self.force_limit_n >= torque_nm / self.torque_limit_nm else "torque"


@dataclass(frozen=True)
class ActionBounds:
    """Box bounds on a 6-D relative gripper motion [dx, dy, dz (mm), rx, ry, rz (deg)], hole frame."""

    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.low) != 6 or len(self.high) != 6:
            raise UserError("action bounds need six low and six high values")
        if any(lo > hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise UserError(f"action bounds low={self.low} exceed high={self.high}")

    @property
    def low_array(self) -> np.ndarray:
        """Lower bounds as an array."""
        return np.asarray(self.low, dtype=float)

    @property
    def high_array(self) -> np.ndarray:
        """Upper bounds as an array."""
        return np.asarray(self.high, dtype=float)

    def clip(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Clip an action (or a batch ``[..., 6]``) to the box; report whether anything was clipped.

        Non-finite components are an error, not something to clip silently.
        """
        a = np.asarray(action, dtype=float)
        if a.shape[-1] != 6:
            raise UserError(f"action must have 6 components {ACTION_NAMES}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise UserError(f"action has non-finite components: {a.tolist()}")
        c = np.clip(a, self.low_array, self.high_array)
        return c, bool(np.any(c != a))

    def encode(self, action: np.ndarray) -> np.ndarray:
        """Map actions affinely to [-1, 1] per component (degenerate components map to 0)."""
        lo, hi = self.low_array, self.high_array
        span = np.where(hi > lo, hi - lo, 1.0)
        return np.where(hi > lo, 2.0 * (np.asarray(action) - lo) / span - 1.0, 0.0)

    def decode(self, encoded: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`encode`."""
        lo, hi = self.low_array, self.high_array
        return lo + (np.asarray(encoded) + 1.0) * 0.5 * (hi - lo)


@dataclass(frozen=True)
class Stage1Spec:
    """Bounded visual servo to the hand-off in front of the hole (paper Sec. Stage 1)."""

    position_gain: float = 0.65
    tilt_gain: float = 0.35
    tilt_innovation_cap_deg: float = 1.0
    servo_gain: float = 0.65
    sigma_r_mm: float = 12.0
    sigma_phi_deg: float = 15.0
    tilt_deadband_deg: float = 0.5
    target_depth_mm: float = -10.0
    handoff_radial_mm: float = 1.5
    handoff_depth_mm: float = 1.5
    handoff_tilt_deg: float = 3.0
    stationary_frames: int = 5
    budget: int = 100
    dt_s: float = 0.05
    bounds: ActionBounds = field(
        default_factory=lambda: ActionBounds((-1.0,) * 6, (1.0,) * 6)
    )
    # Beyond the paper: a measurement whose position innovation exceeds the gate is an outlier (the
    # filter keeps its prediction), unless ``gate_patience`` consecutive ones say the prediction is wrong.
    position_gate_mm: float = 3.0
    gate_patience: int = 2

    def __post_init__(self) -> None:
        _counts("stage1", self, {"stationary_frames": 1, "budget": 1, "gate_patience": 0})
        _positive("stage1", "position_gate_mm", self.position_gate_mm)
        for name in ("position_gain", "tilt_gain", "servo_gain", "tilt_innovation_cap_deg", "sigma_r_mm",
                     "sigma_phi_deg", "handoff_radial_mm", "handoff_depth_mm", "handoff_tilt_deg", "dt_s"):
            _positive("stage1", name, getattr(self, name))
        if not (math.isfinite(self.tilt_deadband_deg) and self.tilt_deadband_deg >= 0):
            raise UserError(f"stage1.tilt_deadband_deg={self.tilt_deadband_deg!r} must be a finite number >= 0")
        if not (math.isfinite(self.target_depth_mm) and self.target_depth_mm < 0):
            raise UserError(f"stage1.target_depth_mm={self.target_depth_mm!r} must be < 0 (in front of the hole)")


@dataclass(frozen=True)
class Stage2Spec:
    """Predictive insertion: planning horizons, budgets, bounds and the success rule."""

    history: int = 2
    proposals: int = 8
    horizon: int = 16
    execute: int = 4
    budget: int = 160
    recovery_budget: int = 10
    dt_s: float = 0.05
    success_depth_mm: float = 15.0
    success_radial_mm: float = 0.5
    success_tilt_deg: float = 2.0
    bounds: ActionBounds = field(
        default_factory=lambda: ActionBounds(
            (-0.5, 0.0, -0.5, -1.0, -1.0, -1.0), (0.5, 0.25, 0.5, 1.0, 1.0, 1.0)
        )
    )

    def __post_init__(self) -> None:
        _counts("stage2", self, {"history": 1, "proposals": 1, "horizon": 1, "budget": 1, "recovery_budget": 0})
        for name in ("dt_s", "success_depth_mm", "success_radial_mm", "success_tilt_deg"):
            _positive("stage2", name, getattr(self, name))
        if not (1 <= self.execute <= self.horizon):
            raise UserError(f"stage2.execute={self.execute} must lie in [1, horizon={self.horizon}]")

    def success(self, g: np.ndarray) -> bool:
        """Depth ≥ 15 mm, radial ≤ 0.5 mm and tilt ≤ 2° (paper Table I)."""
        g = np.asarray(g, dtype=float)
        return bool(
            g[2] >= self.success_depth_mm
            and radial_error(g) <= self.success_radial_mm
            and tilt_error(g) <= self.success_tilt_deg
        )


@dataclass(frozen=True)
class TaskSpec:
    """Everything about the task that is not per case: rod, hole, grasp, contact, robot, gravity, stages."""

    rod: RodSpec = field(default_factory=RodSpec)
    hole: HoleSpec = field(default_factory=HoleSpec)
    grasp: GraspSpec = field(default_factory=GraspSpec)
    contact: ContactSpec = field(default_factory=ContactSpec)
    robot: RobotSpec = field(default_factory=RobotSpec)
    gravity_mps2: tuple[float, float, float] = (0.0, 0.0, -9.81)
    stage1: Stage1Spec = field(default_factory=Stage1Spec)
    stage2: Stage2Spec = field(default_factory=Stage2Spec)
    #: materials beyond the built-ins a case may name; a run's configuration fills it from its ``materials``
    #: table and the materials plugins (it is not a configuration key of its own)
    materials: tuple[Material, ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        material_table(self.materials)

    def with_diameter(self, diameter_mm: float) -> TaskSpec:
        """The same task for a rod of another diameter (clearance kept)."""
        from dataclasses import replace

        return replace(self, rod=replace(self.rod, diameter_mm=float(diameter_mm)))

    def material(self, name: str) -> Material:
        """Material by key among the built-ins and this task's :attr:`materials`."""
        return get_material(name, self.materials)

    def material_names(self) -> tuple[str, ...]:
        """Every material key a case of this task may name."""
        return tuple(material_table(self.materials))



#: The one-stage (direct) task: one policy from the case's initial pose all the way in, with the Stage 1
#: translation magnitudes (axial motion into the hole only), the rotation bounds and a 260-control budget.
#: The full-task demonstrations are collected under it and the one-stage baselines are evaluated under it;
#: the success rule is the Stage 2 rule.
ONE_STAGE_BUDGET = 260
ONE_STAGE_BOUNDS = ActionBounds((-1.0, 0.0, -1.0, -1.0, -1.0, -1.0), (1.0, 1.0, 1.0, 1.0, 1.0, 1.0))
#: the same as config assignments (``--set`` syntax), for configurations and plants
ONE_STAGE_TASK: tuple[str, ...] = (
    f"task.stage2.budget={ONE_STAGE_BUDGET}",
    f"task.stage2.bounds.low={list(ONE_STAGE_BOUNDS.low)}",
    f"task.stage2.bounds.high={list(ONE_STAGE_BOUNDS.high)}",
)


def one_stage(spec: Stage2Spec | None = None) -> Stage2Spec:
    """``spec`` (default: the paper's Stage 2 spec) under the one-stage box and budget."""
    from dataclasses import replace

    return replace(spec or Stage2Spec(), budget=ONE_STAGE_BUDGET, bounds=ONE_STAGE_BOUNDS)
