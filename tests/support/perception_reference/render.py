"""The renderer's reference implementation: exact ray casting, every pixel ray against every primitive.

The product renderer (``rodforesight.perception.render``) must produce the same labels and depth bit for
bit; ``tests/perception/test_render_kernel.py`` checks it, and a bench times both through ``render_view``
(same signature as the product's). The kernel loops every ray over the holder, every rod-segment group
(two-level bounding-sphere culling) and every gripper box.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rodforesight.perception.camera import Camera
from rodforesight.perception.observation import View
from rodforesight.perception.scene import GRIPPER, HOLDER, HOLE, ROD, Scene

_INF = 1e30
GROUP = 5  # rod segments per bounding sphere of the first culling level


@numba.njit(cache=True, inline="always")
def _slab(o, d, lo, hi):
    """Entry/exit parameters of a ray against an axis-aligned box and the entry axis (-1: miss)."""
    tn, tf, axis = -_INF, _INF, -1
    for k in range(3):
        if abs(d[k]) < 1e-15:
            if o[k] < lo[k] or o[k] > hi[k]:
                return _INF, -_INF, -1
        else:
            t1 = (lo[k] - o[k]) / d[k]
            t2 = (hi[k] - o[k]) / d[k]
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tn:
                tn, axis = t1, k
            if t2 < tf:
                tf = t2
    return tn, tf, axis


@numba.njit(cache=True, inline="always")
def sum_sq3(x, y, z):
    """x² + y² + z²."""
    return x * x + y * y + z * z


@numba.njit(cache=True, inline="always")
def _hit_segment(o, d, nodes, seg_u, seg_len, k, n_seg, r2):
    """Nearest positive hit of a ray with segment k's cylinder mantle or its flat end face (rod ends)."""
    best = _INF
    ux, uy, uz = seg_u[k, 0], seg_u[k, 1], seg_u[k, 2]
    wx, wy, wz = o[0] - nodes[k, 0], o[1] - nodes[k, 1], o[2] - nodes[k, 2]
    du = d[0] * ux + d[1] * uy + d[2] * uz
    wu = wx * ux + wy * uy + wz * uz
    dpx, dpy, dpz = d[0] - du * ux, d[1] - du * uy, d[2] - du * uz
    wpx, wpy, wpz = wx - wu * ux, wy - wu * uy, wz - wu * uz
    a = dpx * dpx + dpy * dpy + dpz * dpz
    if a > 1e-15:
        bb = dpx * wpx + dpy * wpy + dpz * wpz
        cc = wpx * wpx + wpy * wpy + wpz * wpz - r2
        disc = bb * bb - a * cc
        if disc >= 0:
            t = (-bb - math.sqrt(disc)) / a
            s = wu + t * du
            if t > 0 and s >= 0 and s <= seg_len[k]:
                best = t
    for end in range(2):
        if (end == 0 and k != 0) or (end == 1 and k != n_seg - 1):
            continue
        sgn = -1.0 if end == 0 else 1.0
        nx, ny, nz = sgn * ux, sgn * uy, sgn * uz
        den = d[0] * nx + d[1] * ny + d[2] * nz
        if den < -1e-15:
            q = nodes[k + end]
            t = ((q[0] - o[0]) * nx + (q[1] - o[1]) * ny + (q[2] - o[2]) * nz) / den
            if t > 0 and t < best:
                ex = o[0] + t * d[0] - q[0]
                ey = o[1] + t * d[1] - q[1]
                ez = o[2] + t * d[2] - q[2]
                if ex * ex + ey * ey + ez * ez <= r2:
                    best = t
    return best


@numba.njit(cache=True)
def _cast(
    origin,
    dirs,
    nodes,
    radius,
    hole_c,
    hole_r,
    hole_depth,
    half_w,
    holder_depth,
    box_c,
    box_r,
    box_h,
    labels,
    depth,
):
    """Nearest hit per ray: writes labels (uint8) and z-depth (rays are z-scaled) in place."""
    n_rays = dirs.shape[0]
    n_seg = nodes.shape[0] - 1
    seg_u = np.empty((n_seg, 3))
    seg_len = np.empty(n_seg)
    seg_mid = np.empty((n_seg, 3))
    for k in range(n_seg):
        L = 0.0
        for a in range(3):
            seg_u[k, a] = nodes[k + 1, a] - nodes[k, a]
            L += seg_u[k, a] ** 2
        L = math.sqrt(L)
        seg_len[k] = L
        for a in range(3):
            seg_u[k, a] /= max(L, 1e-12)
            seg_mid[k, a] = 0.5 * (nodes[k + 1, a] + nodes[k, a])
    # bounding spheres of groups of GROUP consecutive segments (two-level culling)
    n_grp = (n_seg + GROUP - 1) // GROUP
    grp_c = np.empty((n_grp, 3))
    grp_r = np.empty(n_grp)
    for gi in range(n_grp):
        k0, k1 = gi * GROUP, min(n_seg, (gi + 1) * GROUP)
        for a in range(3):
            grp_c[gi, a] = 0.5 * (nodes[k0, a] + nodes[k1, a])
        rmax = 0.0
        for k in range(k0, k1 + 1):
            dist = math.sqrt(
                sum_sq3(nodes[k, 0] - grp_c[gi, 0], nodes[k, 1] - grp_c[gi, 1], nodes[k, 2] - grp_c[gi, 2])
            )
            rmax = max(rmax, dist)
        grp_r[gi] = rmax + radius
    # the ray origin in each box frame is the same for every ray
    n_box = box_c.shape[0]
    box_o = np.zeros((n_box, 3))
    for k in range(n_box):
        for a in range(3):
            for m in range(3):
                box_o[k, a] += box_r[k, m, a] * (origin[m] - box_c[k, m])
    lo = np.array([hole_c[0] - half_w, hole_c[1], hole_c[2] - half_w])
    hi = np.array([hole_c[0] + half_w, hole_c[1] + holder_depth, hole_c[2] + half_w])
    o = origin
    db = np.empty(3)
    blo = np.empty(3)
    r2 = radius * radius
    for i in range(n_rays):
        d = dirs[i]
        best = _INF
        lab = 0
        dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        # holder block and bore
        tn, tf, axis = _slab(o, d, lo, hi)
        if axis >= 0 and tn < tf and tn > 0:
            px = o[0] + tn * d[0] - hole_c[0]
            pz = o[2] + tn * d[2] - hole_c[2]
            if axis == 1 and d[1] > 0 and px * px + pz * pz < hole_r * hole_r:
                # inside the bore: exit through the wall or reach the bottom
                wx, wz = o[0] - hole_c[0], o[2] - hole_c[2]
                a = d[0] * d[0] + d[2] * d[2]
                tb = (hole_c[1] + hole_depth - o[1]) / d[1]
                th = tb
                if a > 1e-15:
                    b = wx * d[0] + wz * d[2]
                    c = wx * wx + wz * wz - hole_r * hole_r
                    disc = b * b - a * c
                    if disc > 0:
                        t2 = (-b + math.sqrt(disc)) / a
                        if t2 < tb:
                            th = t2
                best, lab = th, HOLE
            else:
                best, lab = tn, HOLDER
        # rod: cylinder bodies, inner joint spheres, flat end faces (culled by group, then segment)
        for gi in range(n_grp):
            ocx = o[0] - grp_c[gi, 0]
            ocy = o[1] - grp_c[gi, 1]
            ocz = o[2] - grp_c[gi, 2]
            b = ocx * d[0] + ocy * d[1] + ocz * d[2]
            c = ocx * ocx + ocy * ocy + ocz * ocz - grp_r[gi] * grp_r[gi]
            if b * b - dd * c < 0:
                continue
            for k in range(gi * GROUP, min(n_seg, (gi + 1) * GROUP)):
                ocx = o[0] - seg_mid[k, 0]
                ocy = o[1] - seg_mid[k, 1]
                ocz = o[2] - seg_mid[k, 2]
                rho = 0.5 * seg_len[k] + radius
                b = ocx * d[0] + ocy * d[1] + ocz * d[2]
                c = ocx * ocx + ocy * ocy + ocz * ocz - rho * rho
                if b * b - dd * c < 0:
                    continue
                t = _hit_segment(o, d, nodes, seg_u, seg_len, k, n_seg, r2)
                if t < best:
                    best, lab = t, ROD
                # joint spheres at this segment's inner nodes
                for node in range(k, k + 2):
                    if node == 0 or node == n_seg:
                        continue
                    ocx = o[0] - nodes[node, 0]
                    ocy = o[1] - nodes[node, 1]
                    ocz = o[2] - nodes[node, 2]
                    b = ocx * d[0] + ocy * d[1] + ocz * d[2]
                    c = ocx * ocx + ocy * ocy + ocz * ocz - r2
                    disc = b * b - dd * c
                    if disc >= 0:
                        t = (-b - math.sqrt(disc)) / dd
                        if t > 0 and t < best:
                            best, lab = t, ROD
        # gripper boxes
        for k in range(n_box):
            for a in range(3):
                db[a] = box_r[k, 0, a] * d[0] + box_r[k, 1, a] * d[1] + box_r[k, 2, a] * d[2]
                blo[a] = -box_h[k, a]
            tn, tf, axis = _slab(box_o[k], db, blo, box_h[k])
            if axis >= 0 and tn < tf and tn > 0 and tn < best:
                best, lab = tn, GRIPPER
        if lab > 0:
            labels[i] = lab
            depth[i] = best


def render_view(camera: Camera, scene: Scene) -> View:
    """Labels and depth of one camera (background: label 0, depth 0)."""
    origin, dirs = camera.rays()
    h, w = camera.shape
    labels = np.zeros(h * w, dtype=np.uint8)
    depth = np.zeros(h * w, dtype=np.float32)
    _cast(
        np.ascontiguousarray(origin, dtype=np.float64),
        np.ascontiguousarray(dirs.reshape(-1, 3), dtype=np.float64),
        np.ascontiguousarray(scene.rod_nodes, dtype=np.float64),
        float(scene.rod_radius_mm),
        np.ascontiguousarray(scene.hole_centre, dtype=np.float64),
        float(scene.hole_radius_mm),
        float(scene.hole_depth_mm),
        float(scene.holder_half_width_mm),
        float(scene.holder_depth_mm),
        np.ascontiguousarray(scene.box_centres, dtype=np.float64),
        np.ascontiguousarray(scene.box_rotations, dtype=np.float64),
        np.ascontiguousarray(scene.box_halves, dtype=np.float64),
        labels,
        depth,
    )
    return View(camera=camera, labels=labels.reshape(h, w), depth=depth.reshape(h, w))
