"""Exact ray casting of the scene into per-camera semantic label images and metric depth.

Primitives, intersected exactly per pixel-centre ray: the holder block (axis-aligned box) with its blind
bore (rays entering the face inside the entry circle hit the bore wall or bottom: label *hole*), the rod as
a chain of cylinders with spheres at the inner nodes and flat end faces, and the gripper as oriented boxes.

The kernels are compiled with numba (cached on disk) and single-threaded. Each primitive is first bounded
in screen space: the angular extent of its bounding sphere (rod segments, groups of segments) or of its
corners (boxes), seen from the camera, gives a pixel rectangle widened by a pixel, and only the rays of
that rectangle are intersected with it; the others cannot reach it. Inside a rectangle each ray is tested
exactly as every ray against every primitive would be (bounding-sphere culling included), and the nearest
hit wins with ties going to the holder, then the rod, then the gripper, so the images are those of the
exhaustive cast bit for bit (``tests/perception/test_render_kernel.py`` checks it against the reference).
Per camera pose the world ray directions are kept, and per camera pose and holder placement the holder's
image (the fixed side camera sees the same one all episode), in small least-recently-used caches.
"""

from __future__ import annotations

import functools
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import Geometry
from rodforesight.core.task import TaskSpec

from .camera import Camera, Intrinsics, look_at, side_camera, wrist_camera
from .observation import Frames, View
from .scene import GRIPPER, HOLDER, HOLE, LABEL_COLOURS, LABELS, ROD, GripperModel, Scene

_INF = 1e30
GROUP = 5  # rod segments per bounding sphere of the first culling level
_MARGIN_PX = 1.0  # screen rectangles are widened by this much beyond a primitive's exact extent
_HALF_PI = 0.5 * math.pi
_CACHE_BYTES = 32 << 20  # budget of each least-recently-used cache (at least two entries are kept)


@intrinsic
def _fma(typingctx, a, b, c):
    """a · b + c rounded once (IEEE fused multiply-add), as the BLAS kernels behind numpy's matmul do."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(dbl, [dbl, dbl, dbl]), "llvm.fma.f64")
        return builder.call(fn, args)

    return sig, codegen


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
def _pixel_span(lo, hi, f, c, n):
    """First and last pixel index (first > last: none) whose centre ray's angle may lie in [lo, hi].

    Angles are measured from the optical axis in one image direction (pixel k's ray: atan((k + 0.5 - c) / f));
    only the forward half (-π/2, π/2) can be seen. The interval is widened by ``_MARGIN_PX``.
    """
    mid = 0.5 * (lo + hi)
    while mid > math.pi:
        lo, hi, mid = lo - 2 * math.pi, hi - 2 * math.pi, mid - 2 * math.pi
    while mid <= -math.pi:
        lo, hi, mid = lo + 2 * math.pi, hi + 2 * math.pi, mid + 2 * math.pi
    lo = max(lo - 1e-9, -_HALF_PI)
    hi = min(hi + 1e-9, _HALF_PI)
    if lo >= hi:
        return 0, -1
    first, last = 0, n - 1
    if lo > -_HALF_PI + 1e-6:
        u = f * math.tan(lo) + c - 0.5 - _MARGIN_PX
        if u > n:
            return 0, -1
        if u > 0:
            first = int(u)
    if hi < _HALF_PI - 1e-6:
        u = f * math.tan(hi) + c - 0.5 + _MARGIN_PX
        if u < 0:
            return 0, -1
        if u < n - 1:
            last = int(u) + 1
    return first, last


@numba.njit(cache=True)
def _sphere_span(a, z, rho, f, c, n):
    """Pixel span (one image direction) of a sphere at camera-frame (a, z) in that direction's plane."""
    d2 = a * a + z * z
    if d2 <= rho * rho * (1.0 + 1e-6) + 1e-9:  # the sphere reaches the camera's perpendicular axis
        return 0, n - 1
    theta = math.atan2(a, z)
    beta = math.asin(min(1.0, rho / math.sqrt(d2)))
    return _pixel_span(theta - beta, theta + beta, f, c, n)


@numba.njit(cache=True)
def _corner_span(q, axis, f, c, n):
    """Pixel span (image direction ``axis``: 0 columns, 1 rows) of the convex hull of camera-frame points q."""
    a0 = math.atan2(q[0, axis], q[0, 2])
    lo, hi = 0.0, 0.0
    for p in range(q.shape[0]):
        if q[p, axis] * q[p, axis] + q[p, 2] * q[p, 2] < 1e-12:
            return 0, n - 1
        da = math.atan2(q[p, axis], q[p, 2]) - a0
        if da > math.pi:
            da -= 2 * math.pi
        elif da <= -math.pi:
            da += 2 * math.pi
        lo, hi = min(lo, da), max(hi, da)
    if hi - lo >= math.pi - 1e-6:  # the hull surrounds the camera's perpendicular axis
        return 0, n - 1
    return _pixel_span(a0 + lo, a0 + hi, f, c, n)


@numba.njit(cache=True)
def _to_camera(cam, x, y, z, out, row):
    """Camera-frame coordinates of world point (x, y, z) into ``out[row]`` (cam: origin, R_wc rows, K)."""
    px, py, pz = x - cam[0], y - cam[1], z - cam[2]
    for a in range(3):
        out[row, a] = cam[3 + a] * px + cam[6 + a] * py + cam[9 + a] * pz


@numba.njit(cache=True)
def _rod_tables(nodes, radius):
    """Unit axes, lengths and midpoints of the rod segments and the bounding spheres of segment groups."""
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
    return seg_u, seg_len, seg_mid, grp_c, grp_r


@numba.njit(cache=True)
def _directions(cam, w, h, dirs):
    """World ray directions (z-scaled) of every pixel centre, row-major, into ``dirs`` [h·w, 3]."""
    fx, fy, cx, cy = cam[12], cam[13], cam[14], cam[15]
    for i in range(h):
        y = ((i + 0.5) - cy) / fy
        for j in range(w):
            x = ((j + 0.5) - cx) / fx
            p = i * w + j
            for a in range(3):
                dirs[p, a] = _fma(y, cam[3 + 3 * a + 1], x * cam[3 + 3 * a]) + cam[3 + 3 * a + 2]


@numba.njit(cache=True)
def _holder_image(cam, w, h, dirs, hole_c, hole_r, hole_depth, half_w, holder_depth, bg_lab, bg_t, bg_depth):
    """Labels, ray parameter and depth of the holder block and its bore alone (background: 0, ∞, 0)."""
    bg_lab[:] = 0
    bg_t[:] = _INF
    bg_depth[:] = 0
    lo = np.array([hole_c[0] - half_w, hole_c[1], hole_c[2] - half_w])
    hi = np.array([hole_c[0] + half_w, hole_c[1] + holder_depth, hole_c[2] + half_w])
    q = np.empty((8, 3))
    for m in range(8):
        _to_camera(cam, hi[0] if m & 1 else lo[0], hi[1] if m & 2 else lo[1], hi[2] if m & 4 else lo[2], q, m)
    j0, j1 = _corner_span(q, 0, cam[12], cam[14], w)
    i0, i1 = _corner_span(q, 1, cam[13], cam[15], h)
    o = cam[0:3]
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            p = i * w + j
            d = dirs[p]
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
                    bg_lab[p], bg_t[p] = HOLE, th
                else:
                    bg_lab[p], bg_t[p] = HOLDER, tn
                bg_depth[p] = bg_t[p]


@numba.njit(cache=True)
def _cast_view(
    cam, w, h, dirs, bg_lab, bg_t, bg_depth, best, nodes, radius, rod, box_c, box_r, box_h, labels, depth
):
    """One view: the holder image, then the rod and the gripper boxes over their screen rectangles."""
    seg_u, seg_len, seg_mid, grp_c, grp_r = rod
    labels[:] = bg_lab
    depth[:] = bg_depth
    best[:] = bg_t
    fx, fy, cx, cy = cam[12], cam[13], cam[14], cam[15]
    o = cam[0:3]
    n_seg = nodes.shape[0] - 1
    r2 = radius * radius
    q = np.empty((8, 3))
    for gi in range(grp_c.shape[0]):
        _to_camera(cam, grp_c[gi, 0], grp_c[gi, 1], grp_c[gi, 2], q, 0)
        gj0, gj1 = _sphere_span(q[0, 0], q[0, 2], grp_r[gi], fx, cx, w)
        gi0, gi1 = _sphere_span(q[0, 1], q[0, 2], grp_r[gi], fy, cy, h)
        if gj0 > gj1 or gi0 > gi1:
            continue
        gcx, gcy, gcz, grr = grp_c[gi, 0], grp_c[gi, 1], grp_c[gi, 2], grp_r[gi] * grp_r[gi]
        for k in range(gi * GROUP, min(n_seg, (gi + 1) * GROUP)):
            rho = 0.5 * seg_len[k] + radius
            _to_camera(cam, seg_mid[k, 0], seg_mid[k, 1], seg_mid[k, 2], q, 1)
            j0, j1 = _sphere_span(q[1, 0], q[1, 2], rho, fx, cx, w)
            i0, i1 = _sphere_span(q[1, 1], q[1, 2], rho, fy, cy, h)
            for i in range(max(i0, gi0), min(i1, gi1) + 1):
                for j in range(max(j0, gj0), min(j1, gj1) + 1):
                    p = i * w + j
                    d = dirs[p]
                    dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                    ocx, ocy, ocz = o[0] - gcx, o[1] - gcy, o[2] - gcz
                    b = ocx * d[0] + ocy * d[1] + ocz * d[2]
                    c = ocx * ocx + ocy * ocy + ocz * ocz - grr
                    if b * b - dd * c < 0:
                        continue
                    ocx = o[0] - seg_mid[k, 0]
                    ocy = o[1] - seg_mid[k, 1]
                    ocz = o[2] - seg_mid[k, 2]
                    b = ocx * d[0] + ocy * d[1] + ocz * d[2]
                    c = ocx * ocx + ocy * ocy + ocz * ocz - rho * rho
                    if b * b - dd * c < 0:
                        continue
                    t0 = best[p]
                    t = _hit_segment(o, d, nodes, seg_u, seg_len, k, n_seg, r2)
                    bp = t if t < t0 else t0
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
                            if t > 0 and t < bp:
                                bp = t
                    if bp < t0:
                        best[p], labels[p], depth[p] = bp, ROD, bp
    box_o = np.empty(3)
    db = np.empty(3)
    blo = np.empty(3)
    for k in range(box_c.shape[0]):
        for a in range(3):
            acc = 0.0
            for m in range(3):
                acc += box_r[k, m, a] * (o[m] - box_c[k, m])
            box_o[a] = acc
            blo[a] = -box_h[k, a]
        for m in range(8):
            x, y, z = box_c[k, 0], box_c[k, 1], box_c[k, 2]
            for a in range(3):
                s = box_h[k, a] if m & (1 << a) else -box_h[k, a]
                x += s * box_r[k, 0, a]
                y += s * box_r[k, 1, a]
                z += s * box_r[k, 2, a]
            _to_camera(cam, x, y, z, q, m)
        j0, j1 = _corner_span(q, 0, fx, cx, w)
        i0, i1 = _corner_span(q, 1, fy, cy, h)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                p = i * w + j
                d = dirs[p]
                for a in range(3):
                    db[a] = box_r[k, 0, a] * d[0] + box_r[k, 1, a] * d[1] + box_r[k, 2, a] * d[2]
                tn, tf, axis = _slab(box_o, db, blo, box_h[k])
                if axis >= 0 and tn < tf and tn > 0 and tn < best[p]:
                    best[p], labels[p], depth[p] = tn, GRIPPER, tn


@numba.njit(cache=True)
def _cast_views(views, nodes, radius, box_c, box_r, box_h, best):
    """Every view of one scene in one call; ``views`` holds each view's cached and output arrays."""
    rod = _rod_tables(nodes, radius)
    for v in views:
        cam, w, h, dirs, bg_lab, bg_t, bg_depth, labels, depth = v
        _cast_view(cam, w, h, dirs, bg_lab, bg_t, bg_depth, best, nodes, radius, rod, box_c, box_r, box_h,
                   labels, depth)


class _Cache:
    """Least-recently-used arrays keyed by value within a byte budget; an evicted entry's arrays are reused.

    The two most recent entries are never evicted, so the (at most two) views of one render keep theirs.
    """

    def __init__(self, budget_bytes: int) -> None:
        self._items: OrderedDict = OrderedDict()
        self._budget = budget_bytes
        self._nbytes = 0
        self._spare: tuple[np.ndarray, ...] = ()

    def get(self, key):
        """The arrays kept for ``key`` (now the most recently used), or None."""
        arrays = self._items.get(key)
        if arrays is not None:
            self._items.move_to_end(key)
        return arrays

    def arrays(self, like: tuple[tuple[tuple[int, ...], type], ...]) -> tuple[np.ndarray, ...]:
        """Arrays of the given (shape, dtype)s to fill for a new entry: the last evicted ones if they fit."""
        spare, self._spare = self._spare, ()
        fits = len(spare) == len(like)
        if fits and all(a.shape == s and a.dtype == t for a, (s, t) in zip(spare, like, strict=True)):
            return spare
        return tuple(np.empty(s, dtype=t) for s, t in like)

    def put(self, key, arrays: tuple[np.ndarray, ...]) -> None:
        """Keep ``arrays`` for ``key``, evicting the least recently used entries beyond the budget."""
        self._items[key] = arrays
        self._nbytes += sum(a.nbytes for a in arrays)
        while len(self._items) > 2 and self._nbytes > self._budget:
            _, old = self._items.popitem(last=False)
            self._nbytes -= sum(a.nbytes for a in old)
            self._spare = old


_RAYS = _Cache(_CACHE_BYTES)  # camera → packed calibration [16] and world ray directions [H·W, 3]
_HOLDERS = _Cache(_CACHE_BYTES)  # camera + holder placement → holder labels, ray parameters, depth
_SCRATCH: dict[int, np.ndarray] = {}  # nearest-hit ray parameter per pixel, by pixel count
_LOCK = threading.Lock()  # the caches recycle arrays and the scratch is shared: one render at a time


@functools.lru_cache(maxsize=8)
def _kernel_rays_agree(k: Intrinsics) -> bool:
    """Whether the kernel's ray directions equal ``Camera.rays()`` (numpy's matmul) bit for bit here."""
    pos = np.array([310.0, -330.0, 190.0])
    camera = Camera("check", k, pos, look_at(pos, np.array([0.0, -38.0, 0.0]), np.array([0.3, 0.1, 1.0])))
    mine = np.empty((k.width * k.height, 3))
    _directions(_packed(camera), k.width, k.height, mine)
    return bool(np.array_equal(mine, camera.rays()[1].reshape(-1, 3)))


def _packed(camera: Camera) -> np.ndarray:
    """Origin, R_wc (row-major) and fx, fy, cx, cy of a camera in one float64 array [16]."""
    k = camera.intrinsics
    cam = np.empty(16)
    cam[:3] = camera.position
    cam[3:12] = np.asarray(camera.rotation, dtype=np.float64).ravel()
    cam[12:] = k.fx, k.fy, k.cx, k.cy
    return cam


def _rays(camera: Camera) -> tuple[tuple, np.ndarray, np.ndarray]:
    """Cache key, packed calibration and world ray directions [H·W, 3] of a camera."""
    k = camera.intrinsics
    key = (k, np.asarray(camera.position, dtype=np.float64).tobytes(),
           np.asarray(camera.rotation, dtype=np.float64).tobytes())
    kept = _RAYS.get(key)
    if kept is None:
        (dirs,) = _RAYS.arrays((((k.width * k.height, 3), np.float64),))
        cam = _packed(camera)
        if _kernel_rays_agree(k):
            _directions(cam, k.width, k.height, dirs)
        else:
            dirs[:] = camera.rays()[1].reshape(-1, 3)
        kept = (cam, dirs)
        _RAYS.put(key, kept)
    return key, kept[0], kept[1]


def _holder(key: tuple, cam: np.ndarray, dirs: np.ndarray, camera: Camera, scene: Scene) -> tuple:
    """The holder's labels, ray parameters and depth [H·W] seen by a camera (kept per camera and placement)."""
    hole = np.asarray(scene.hole_centre, dtype=np.float64)
    dims = (float(scene.hole_radius_mm), float(scene.hole_depth_mm), float(scene.holder_half_width_mm),
            float(scene.holder_depth_mm))
    hkey = (key, hole.tobytes(), dims)
    kept = _HOLDERS.get(hkey)
    if kept is None:
        n = dirs.shape[0]
        kept = _HOLDERS.arrays((((n,), np.uint8), ((n,), np.float64), ((n,), np.float32)))
        h, w = camera.shape
        _holder_image(cam, w, h, dirs, np.ascontiguousarray(hole), *dims, *kept)
        _HOLDERS.put(hkey, kept)
    return kept


def _render(cameras: tuple[Camera, ...], scene: Scene) -> list[View]:
    """Labels and depth of each camera's view of one scene (one compiled call for all of them)."""
    with _LOCK:
        return _render_locked(cameras, scene)


def _render_locked(cameras: tuple[Camera, ...], scene: Scene) -> list[View]:
    if len(cameras) > 2:
        raise UserError(f"at most two cameras per render, got {len(cameras)}")
    views, shapes = [], []
    for camera in cameras:
        h, w = camera.shape
        key, cam, dirs = _rays(camera)
        bg = _holder(key, cam, dirs, camera, scene)
        views.append((cam, w, h, dirs, *bg, np.empty(h * w, np.uint8), np.empty(h * w, np.float32)))
        shapes.append((h, w))
    n = max(v[3].shape[0] for v in views)
    best = _SCRATCH.get(n)
    if best is None:
        best = _SCRATCH[n] = np.empty(n)
    _cast_views(
        tuple(views),
        np.ascontiguousarray(scene.rod_nodes, dtype=np.float64),
        float(scene.rod_radius_mm),
        np.ascontiguousarray(scene.box_centres, dtype=np.float64),
        np.ascontiguousarray(scene.box_rotations, dtype=np.float64),
        np.ascontiguousarray(scene.box_halves, dtype=np.float64),
        best,
    )
    return [
        View(camera=camera, labels=v[7].reshape(shape), depth=v[8].reshape(shape))
        for camera, v, shape in zip(cameras, views, shapes, strict=True)
    ]


@dataclass(frozen=True)
class RendererConfig:
    """Image size (square or (width, height)) of both views."""

    resolution: int | tuple[int, int] = 64

    def __post_init__(self) -> None:
        res = self.resolution
        sizes = [res] if isinstance(res, int) else list(res)
        if len(sizes) not in (1, 2) or any(not isinstance(v, int) or not 8 <= v <= 2048 for v in sizes):
            raise UserError(f"renderer.resolution={res!r} must be an integer (or two) in [8, 2048]")


class RayCastRenderer:
    """Renders the side and wrist views of a backend geometry: semantic labels and z-depth (mm)."""

    label_names = tuple(LABELS)
    label_colours = LABEL_COLOURS

    def __init__(
        self,
        task: TaskSpec | None = None,
        resolution: int | tuple[int, int] = 64,
        gripper: GripperModel | None = None,
    ) -> None:
        self.task = task or TaskSpec()
        self.config = RendererConfig(resolution)
        self.gripper = gripper or GripperModel()
        self.side = side_camera(self.config.resolution)

    def cameras(self, scene: Scene) -> tuple[Camera, Camera]:
        """The side camera and the wrist camera of this scene's gripper pose."""
        return self.side, wrist_camera(scene.gripper_position, scene.gripper_rotation, self.config.resolution)

    def scene(self, geometry: Geometry, hole_offset_mm=(0.0, 0.0, 0.0)) -> Scene:
        """The world scene of a geometry."""
        return Scene.build(self.task, geometry, hole_offset_mm, self.gripper)

    def render(self, geometry: Geometry, hole_offset_mm=(0.0, 0.0, 0.0), face_normal=None) -> Frames:
        """Both views of a geometry given in the hole frame, for a hole at ``hole_offset_mm``.

        ``face_normal``: the workpiece's entry-face normal (hole frame, into the hole) when the face is not
        square to the bore (:meth:`~rodforesight.core.task.HoleSpec.face_normal`); None: square.
        """
        scene = self.scene(geometry, hole_offset_mm)
        side, wrist = _render(self.cameras(scene), scene)
        if face_normal is not None and not np.allclose(face_normal, (0.0, 1.0, 0.0), rtol=0.0, atol=1e-15):
            side, wrist = (tilt_face(v, scene.hole_centre, face_normal) for v in (side, wrist))
        extras = {
            "gripper_position": scene.gripper_position.copy(),
            "gripper_rotation": scene.gripper_rotation.copy(),
        }
        return Frames(side=side, wrist=wrist, time_s=float(geometry.time_s), extras=extras)


def render_view(camera: Camera, scene: Scene) -> View:
    """Labels and depth of one camera (background: label 0, depth 0)."""
    return _render((camera,), scene)[0]


def tilt_face(view: View, hole_centre: np.ndarray, normal: np.ndarray) -> View:
    """The view with the holder's entry face turned to the plane through the hole centre with ``normal``.

    The pixels that see the square face (holder pixels on the plane y = hole y) get the depth of their
    ray's hit on the tilted plane; labels are unchanged (a tilt of a degree moves the face's outline by
    well under a pixel). Exact in depth for the face, which is all the estimator reads of it.
    """
    cam = view.camera
    k = cam.intrinsics
    depth = np.array(view.depth, dtype=np.float32, copy=True)
    rows, cols = np.nonzero((view.labels == HOLDER) & (depth > 0))
    if not len(rows):
        return View(cam, view.labels, depth)
    q = np.stack([(cols + 0.5 - k.cx) / k.fx, (rows + 0.5 - k.cy) / k.fy, np.ones(len(rows))], axis=1)
    d = q @ np.asarray(cam.rotation, dtype=float).T  # world ray per unit z-depth
    c = np.asarray(hole_centre, dtype=float)
    z = depth[rows, cols].astype(float)
    on_face = np.abs(np.asarray(cam.position)[1] + z * d[:, 1] - c[1]) < 1e-5 * np.maximum(z, 1.0)
    n = np.asarray(normal, dtype=float)
    t = (n @ (c - np.asarray(cam.position, dtype=float))) / (d[on_face] @ n)
    depth[rows[on_face], cols[on_face]] = t.astype(np.float32)
    return View(cam, view.labels, depth)
