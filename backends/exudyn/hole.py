"""Signed surface distance from rod centreline points to the holder with its blind hole (hole frame).

The holder is the block |x|, |z| <= W, 0 <= y <= B minus a blind cylinder rho < R, 0 <= y < D along +y.
Its surface near the rod: the entry face (y = 0 outside the hole), the entry edge (the circle rho = R at
y = 0), the bore wall and the bottom. Returns the centreline-to-surface distance (negative inside the
solid) and the outward unit normal at the closest point, for points near the hole; units as given.
"""

from __future__ import annotations

import math

import numpy as np


def hole_distance(p: np.ndarray, R: float, D: float, W: float, B: float) -> tuple[float, np.ndarray]:
    """Signed distance from point ``p`` = (x, y, z) to the holder and the unit normal pointing at ``p``."""
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    rho = math.hypot(x, z)
    er = np.array([x / rho, 0.0, z / rho]) if rho > 1e-12 else np.array([1.0, 0.0, 0.0])
    if abs(x) > W or abs(z) > W or y > B:
        return math.inf, np.array([0.0, -1.0, 0.0])
    inside_solid = (0.0 < y < B and rho > R) or (D <= y < B and rho <= R)
    if inside_solid:
        cands = [(y, np.array([0.0, -1.0, 0.0]))]  # out through the face
        if y < D:
            cands.append((rho - R, -er))  # out through the bore wall
        if rho <= R:
            cands.append((y - D, np.array([0.0, -1.0, 0.0])))  # out through the bottom
        d, n = min(cands, key=lambda c: c[0])
        return -d, n
    cands = []
    if y <= 0.0:
        if rho >= R:
            cands.append((-y, np.array([0.0, -1.0, 0.0])))  # entry face
        else:
            dr, dy = R - rho, -y  # to the entry edge
            dist = math.hypot(dr, dy)
            n = (-er * dr + np.array([0.0, -dy, 0.0])) / max(dist, 1e-15)
            cands.append((dist, n))
    else:  # in the hole, 0 < y < D
        cands.append((R - rho, -er))
        cands.append((D - y, np.array([0.0, -1.0, 0.0])))
    return min(cands, key=lambda c: c[0])


def hole_distances(p: np.ndarray, R: float, D: float, W: float, B: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`hole_distance` of many points ``p`` [n, 3] at once: distances [n] and normals [n, 3]."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    rho = np.hypot(x, z)
    safe = np.maximum(rho, 1e-300)
    er = np.where((rho > 1e-12)[:, None], np.stack([x / safe, 0 * x, z / safe], 1), [1.0, 0.0, 0.0])
    ey = np.array([0.0, -1.0, 0.0])
    out = np.full(len(p), np.inf)
    nrm = np.tile(ey, (len(p), 1))
    far = (np.abs(x) > W) | (np.abs(z) > W) | (y > B)
    solid = ~far & (((0.0 < y) & (y < B) & (rho > R)) | ((D <= y) & (y < B) & (rho <= R)))
    # inside the solid: the nearest way out (face, bore wall, bottom), negative distance
    cand = np.stack([y, np.where(y < D, rho - R, np.inf), np.where(rho <= R, y - D, np.inf)], 1)
    k = np.argmin(cand, 1)
    out = np.where(solid, -cand[np.arange(len(p)), k], out)
    nrm = np.where((solid & (k == 1))[:, None], -er, nrm)
    # in front of the entry plane: the face, or the entry edge within the hole's radius
    front = ~far & ~solid & (y <= 0.0)
    face = front & (rho >= R)
    out = np.where(face, -y, out)
    edge = front & (rho < R)
    dr, dy = R - rho, -y
    de = np.hypot(dr, dy)
    ne = (-er * dr[:, None] + np.stack([0 * y, -dy, 0 * y], 1)) / np.maximum(de, 1e-15)[:, None]
    out = np.where(edge, de, out)
    nrm = np.where(edge[:, None], ne, nrm)
    # in the hole: bore wall or bottom
    inside = ~far & ~solid & (y > 0.0)
    wall = inside & (R - rho <= D - y)
    out = np.where(inside, np.minimum(R - rho, D - y), out)
    nrm = np.where(wall[:, None], -er, nrm)
    return out, nrm
