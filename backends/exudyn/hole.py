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
