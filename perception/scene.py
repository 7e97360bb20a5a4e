"""The world scene seen by the cameras: holder block with its blind hole, the rod and the gripper jaws.

Everything is in the world frame (mm), whose origin is the nominal hole position; a case's hole sits at
``hole_offset_mm`` and the hole frame is aligned with the world, so a hole-frame point p is at
``p + hole_offset_mm`` in the world. Semantic labels: background 0, rod 1, hole 2, holder 3, gripper 4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import Geometry, straight_pose
from rodforesight.core.labels import BACKGROUND, GRIPPER, HOLDER, HOLE, LABEL_COLOURS, LABELS, ROD  # noqa: F401
from rodforesight.core.task import TaskSpec


@dataclass(frozen=True)
class GripperModel:
    """Gripper as boxes in the gripper frame (origin at the grasp-band centre, +y along the rod).

    Two jaws clamp the band from ±x, a palm joins them on the +z side and a flange rises to the arm.
    Extents are in mm; the jaws' x offset adds the rod radius so they touch the rod surface.
    """

    jaw_half: tuple[float, float, float] = (2.5, 5.0, 9.0)
    jaw_centre_z: float = 2.0
    palm_half_z: float = 3.0
    palm_margin_x: float = 5.0
    flange_half: tuple[float, float, float] = (6.0, 6.0, 13.0)

    def boxes(self, rod_radius_mm: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centre, half-extents) of each box in the gripper frame."""
        jx, jy, jz = self.jaw_half
        r = float(rod_radius_mm)
        palm_z = self.jaw_centre_z + jz + self.palm_half_z
        fx, fy, fz = self.flange_half
        return [
            (np.array([r + jx, 0.0, self.jaw_centre_z]), np.array(self.jaw_half)),
            (np.array([-(r + jx), 0.0, self.jaw_centre_z]), np.array(self.jaw_half)),
            (np.array([0.0, 0.0, palm_z]), np.array([r + self.palm_margin_x, jy + 1.0, self.palm_half_z])),
            (np.array([0.0, -fy, palm_z + self.palm_half_z + fz]), np.array(self.flange_half)),
        ]


@dataclass
class Scene:
    """One renderable instant: hole/holder placement, rod centreline and gripper pose, world frame (mm)."""

    hole_centre: np.ndarray  # centre of the hole entry face
    hole_radius_mm: float
    hole_depth_mm: float
    holder_half_width_mm: float
    holder_depth_mm: float
    rod_nodes: np.ndarray  # [M+1, 3], proximal to distal
    rod_radius_mm: float
    gripper_position: np.ndarray
    gripper_rotation: np.ndarray  # gripper body -> world
    box_centres: np.ndarray  # [B, 3] world
    box_rotations: np.ndarray  # [B, 3, 3] body -> world
    box_halves: np.ndarray  # [B, 3]

    @classmethod
    def build(
        cls,
        task: TaskSpec,
        geometry: Geometry,
        hole_offset_mm: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
        gripper: GripperModel | None = None,
    ) -> Scene:
        """The scene of a backend geometry (hole frame) for a hole placed at ``hole_offset_mm``."""
        off = np.asarray(hole_offset_mm, dtype=float)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise UserError(f"hole_offset_mm={hole_offset_mm!r} must be three finite numbers")
        nodes = np.asarray(geometry.centreline, dtype=float)
        if nodes.ndim != 2 or nodes.shape[1] != 3 or len(nodes) < 2:
            raise UserError(f"geometry.centreline must be [N >= 2, 3], got shape {nodes.shape}")
        r = float(geometry.radius_mm)
        R = np.asarray(geometry.gripper_rotation, dtype=float)
        c = np.asarray(geometry.gripper_position, dtype=float) + off
        boxes = (gripper or GripperModel()).boxes(r)
        return cls(
            hole_centre=off.copy(),
            hole_radius_mm=0.5 * task.hole.diameter_mm(2.0 * r),
            hole_depth_mm=task.hole.depth_mm,
            holder_half_width_mm=task.hole.holder_half_width_mm,
            holder_depth_mm=task.hole.holder_depth_mm,
            rod_nodes=nodes + off,
            rod_radius_mm=r,
            gripper_position=c,
            gripper_rotation=R,
            box_centres=np.array([c + R @ bc for bc, _ in boxes]),
            box_rotations=np.repeat(R[None], len(boxes), axis=0),
            box_halves=np.array([bh for _, bh in boxes]),
        )

    def to_hole_frame(self, points: np.ndarray) -> np.ndarray:
        """World points in the (true) hole frame."""
        return np.asarray(points, dtype=float) - self.hole_centre


def straight_geometry(
    task: TaskSpec,
    initial_g: np.ndarray,
    grasp: int,
    diameter_mm: float | None = None,
    nodes: int | None = None,
) -> Geometry:
    """Exact Geometry of a straight rod with distal geometry ``initial_g`` held at grasp location ``grasp``.

    The analytic ground truth used to test perception without a physics backend; the gripper sits at the
    band centre with the rod's section frame as its rotation.
    """
    rod = task.rod
    pose = straight_pose(np.asarray(initial_g, dtype=float), rod.length_mm)
    n = (nodes or rod.elements) + 1
    s = np.linspace(0.0, rod.length_mm, n)
    centre = task.grasp.centre(grasp, rod)
    return Geometry(
        g=np.asarray(initial_g, dtype=float).copy(),
        centreline=pose.point(s),
        radius_mm=0.5 * float(diameter_mm if diameter_mm is not None else rod.diameter_mm),
        gripper_position=pose.point(centre),
        gripper_rotation=pose.rotation,
    )
