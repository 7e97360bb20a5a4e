"""Flat rod end for the Exudyn backend: the native backend's end body, as one rigid-body contact wrench.

The end body rides on the tip node (position x, rotation A with the beam axis on local x): a core
cylinder of radius r − ρ_e over the last 2r, swept by a ball of the rim radius ρ_e, so its surface is
the flat end face at the tip node, the rounded rim and the rod's side. Contact, as in the native
backend:

- ``rim_points`` balls of radius ρ_e on the rim's tube-centre circle (radius r − ρ_e, ρ_e behind the
  face) against the holder (face, entry edge, bore, bottom) with the surface gap of
  :func:`~.hole.hole_distance` minus ρ_e;
- ``edge_points`` fixed points of the entry-edge circle against the whole end body: the distance to the
  convex core minus ρ_e (so the face can rest on the edge over an arc and slide across it).

Each point has the backend's penalty law (:func:`penalty`) and regularised Coulomb friction; the sum is
one force and one moment about the tip node, applied by one rigid-body connector. Everything is numpy
on all points at once, one Python call per evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def penalty(pen: np.ndarray, vn: np.ndarray, k: float, c: float, delta: float) -> np.ndarray:
    """Normal force of the backend's contact law for penetrations ``pen`` (> 0 in contact) and normal
    approach velocities ``vn`` (along the outward normal): C¹ quadratic onset over ``delta``, then
    linear, plus damping that fades in with the penetration; never pulling."""
    pen = np.maximum(pen, 0.0)
    elastic = np.where(pen < delta, 0.5 * pen * pen / delta, pen - 0.5 * delta)
    fn = k * elastic - c * vn * np.minimum(1.0, pen / delta)
    return np.where(pen > 0.0, np.maximum(fn, 0.0), 0.0)


@dataclass(frozen=True)
class FlatEnd:
    """Geometry of the flat end (metres) and of the holder it meets, with the contact law's constants."""

    radius: float  # rod radius r
    rim: float  # rim radius ρ_e
    hole_radius: float
    depth: float
    half_width: float
    block_depth: float
    stiffness: float
    damping: float
    smoothing: float
    mu: float
    friction_velocity: float
    rim_points: int = 32
    edge_points: int = 128

    def rim_local(self) -> np.ndarray:
        """Rim ball centres in the tip node frame (beam axis = local x, pointing out of the rod)."""
        phi = 2 * np.pi * np.arange(self.rim_points) / self.rim_points
        rho = self.radius - self.rim
        return np.stack([np.full_like(phi, -self.rim), rho * np.cos(phi), rho * np.sin(phi)], 1)

    def edge_world(self) -> np.ndarray:
        """Points of the entry-edge circle (hole frame)."""
        phi = 2 * np.pi * np.arange(self.edge_points) / self.edge_points
        R = self.hole_radius
        return np.stack([R * np.cos(phi), np.zeros_like(phi), R * np.sin(phi)], 1)

    def contacts(self, x: np.ndarray, A: np.ndarray, v: np.ndarray, w: np.ndarray):
        """Contact of the end body at tip position ``x``, rotation ``A``, velocity ``v``, angular velocity
        ``w`` (world). Returns (force on the rod, moment about x, smallest surface gap, contact count)."""
        from .hole import hole_distances

        force, moment = np.zeros(3), np.zeros(3)
        gmin, count = math.inf, 0
        # rim balls against the holder
        arms = self.rim_local() @ A.T
        pts = x + arms
        dims = (self.hole_radius, self.depth, self.half_width, self.block_depth)
        d, nrm = hole_distances(pts, *dims)
        gap = d - self.rim
        if np.isfinite(gap).any():
            gmin = float(np.min(gap))
        on = gap < 0.0
        if on.any():
            f, m = self._forces(-gap[on], nrm[on], arms[on], v, w)
            force += f
            moment += m
            count += int(on.sum())
        # entry-edge points against the end body
        e = self.edge_world()
        near = np.linalg.norm(e - x, axis=1) < 2.5 * self.radius
        if near.any():
            q = (e[near] - x) @ A  # body frame
            core = self.radius - self.rim
            a = np.clip(q[:, 0], -2 * self.radius, -self.rim)
            rq = np.hypot(q[:, 1], q[:, 2])
            scale = np.where(rq > core, core / np.maximum(rq, 1e-15), 1.0)
            c = np.stack([a, q[:, 1] * scale, q[:, 2] * scale], 1)  # closest point of the core
            dv = c - q
            dist = np.linalg.norm(dv, axis=1)
            g = dist - self.rim
            gmin = min(gmin, float(g.min()))
            on = (g < 0.0) & (dist > 1e-12)
            if on.any():
                n_world = (dv[on] / dist[on, None]) @ A.T  # from the edge point into the end body
                arm = c[on] @ A.T - self.rim * n_world  # the end body's surface point nearest the edge point
                f, m = self._forces(-g[on], n_world, arm, v, w)
                force += f
                moment += m
                count += int(on.sum())
        return force, moment, gmin, count

    def _forces(self, pen, n, arms, v, w):
        """Penalty + friction forces at points ``x + arms`` with outward normals ``n``: (sum, moment)."""
        vel = v + np.cross(w, arms)
        vn = np.einsum("ij,ij->i", vel, n)
        fn = penalty(pen, vn, self.stiffness, self.damping, self.smoothing)
        vt = vel - vn[:, None] * n
        speed = np.sqrt(np.einsum("ij,ij->i", vt, vt) + self.friction_velocity**2)
        f = fn[:, None] * n - (self.mu * fn / speed)[:, None] * vt
        return f.sum(0), np.cross(arms, f).sum(0)
