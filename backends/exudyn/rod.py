"""Builds the rod in an Exudyn system: rigid-body nodes (Tait-Bryan angles) and geometrically
exact beam elements along a straight reference line, and helpers to read it back.

Exudyn's beam axis is the node frame's local x; the project's section frame has the rod axis on body +y,
so node rotations are ``R_section @ X_TO_Y``. ``GenerateBeamElementsAlongLine`` refuses this element,
so nodes and elements are built by hand. Rotation-vector Lie-group nodes stall the static Newton solver
(relative error stuck at 4.6e-4 for any load); Tait-Bryan nodes converge in a few iterations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rodforesight.core.materials import Material

X_TO_Y = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # maps local x onto y


@dataclass(frozen=True)
class Section:
    """Circular section properties (SI) of the rod."""

    EA: float
    GA: float
    GJ: float
    EI: float
    rhoA: float
    rhoJ: float
    rhoI: float

    @classmethod
    def circle(cls, material: Material, radius_m: float, shear_factor: float = 6.0 / 7.0) -> Section:
        """Solid circle; shear correction 6(1+ν)/(7+6ν) ≈ 6/7 by default."""
        A = math.pi * radius_m**2
        inertia = math.pi * radius_m**4 / 4.0
        G = material.shear_modulus
        rho = material.density
        return cls(
            material.young * A,
            shear_factor * G * A,
            G * 2 * inertia,
            material.young * inertia,
            rho * A,
            rho * 2 * inertia,
            rho * inertia,
        )

    def exudyn(self, damping_ratio: float = 0.0):
        """An ``exu.BeamSection``: stiffness diag [EA, GA, GA, GJ, EI, EI], proportional damping."""
        import exudyn as exu

        sec = exu.BeamSection()
        k = np.diag([self.EA, self.GA, self.GA, self.GJ, self.EI, self.EI])
        sec.stiffnessMatrix = k
        sec.dampingMatrix = damping_ratio * k
        sec.massPerLength = self.rhoA
        sec.inertia = np.diag([self.rhoJ, self.rhoI, self.rhoI])
        return sec


def add_rod(mbs, points_m: np.ndarray, rotation: np.ndarray, section: Section, damping: float = 0.0):
    """Nodes at ``points_m`` (straight rod, section rotation ``rotation``), beams between them.

    Returns (node ids, object ids, reference rotation vector of every node).
    """
    import exudyn.rigidBodyUtilities as rbu
    from exudyn.itemInterface import NodeRigidBodyRxyz, ObjectBeamGeometricallyExact

    rv = np.asarray(rbu.RotationMatrix2RotXYZ(rotation @ X_TO_Y))
    nodes = [mbs.AddNode(NodeRigidBodyRxyz(referenceCoordinates=list(p) + list(rv))) for p in points_m]
    sec = section.exudyn(damping)
    objs = [
        mbs.AddObject(
            ObjectBeamGeometricallyExact(
                nodeNumbers=[nodes[i], nodes[i + 1]],
                length=float(np.linalg.norm(points_m[i + 1] - points_m[i])),
                sectionData=sec,
            )
        )
        for i in range(len(nodes) - 1)
    ]
    return nodes, objs, rv


def node_positions(mbs, nodes: list[int]) -> np.ndarray:
    """Current node positions (m)."""
    import exudyn as exu

    return np.array([mbs.GetNodeOutput(n, exu.OutputVariableType.Position) for n in nodes])


def node_rotation(mbs, node: int) -> np.ndarray:
    """Current section rotation of a node in the project's convention (rod axis on body +y)."""
    import exudyn as exu

    R = np.asarray(mbs.GetNodeOutput(node, exu.OutputVariableType.RotationMatrix)).reshape(3, 3)
    return R @ X_TO_Y.T
