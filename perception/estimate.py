"""Geometry estimation from semantic masks and calibrated depth (the paper's Stage 1 measurement).

Every labelled pixel of both views is back-projected with its z-depth into the world (the cameras are
calibrated; the wrist pose comes with the observation). Then:

* **hole annulus** — holder pixels on the entry face give a plane fit (its normal is the hole axis);
  the entry circle is fitted, with the known hole radius, to the midpoints of the face-plane
  intersections of adjacent hole/holder pixel rays (the boundary lies between them). Hole pixels count
  only where they are seen behind the face plane (inside the bore). When the opening is hidden (e.g.
  by the inserted rod) the centre of the holder's face square is used, the hole being centred in it;
* **rod** — the rod points are ordered along their principal axis; the distal ``fit_length_mm`` is
  fitted with a cylinder of the known radius (Gauss–Newton on a point and direction); the endpoint is
  the farthest rod point along that axis (the flat distal face when it is visible). When the tip is
  inside the hole and hidden, the endpoint is extrapolated along the fitted axis by the known arc length
  from the grasp-band centre (the gripper pose is known);
* **g** — the tip and axis expressed in the estimated hole frame (origin at the circle centre, +y along
  the fitted axis, minimal rotation from the world axes) via :func:`core.geometry.g_from_tip`.

Filtering over time is the controller's job; this returns one measurement per observation.

Implementation: numba kernels (cached on disk), whole-image passes only where a pass is needed. One
4-connected labelling of all classes per view; world points and pixel rays are computed per pixel from
the calibration, and only for the pixels used (hole boundary, tip window); the Gauss–Newton fits solve
their 2 × 2 / 4 × 4 normal equations directly, with LAPACK least squares where they are near singular.
``tests/support/perception_reference/estimate.py`` is the same algorithm in numpy/scipy;
``tests/perception/test_estimate_kernel.py`` checks that both give the same estimates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import g_from_tip
from rodforesight.core.task import TaskSpec

from .labelling import find_root
from .observation import Observation, View
from .options import build_options
from .scene import HOLDER, HOLE, ROD


@dataclass(frozen=True)
class EstimatorConfig:
    """Fit settings: distal length of the cylinder fit, plane inlier band, minimum evidence."""

    fit_length_mm: float = 30.0
    plane_band_mm: float = 0.6
    hole_behind_mm: float = 0.05  # a hole component must be seen this far behind the face plane
    face_tolerance_mm: float = 3.0  # the seen face square may be this much smaller than the holder's
    hidden_margin_mm: float = 5.0  # a visible end this close to the face may hide an inserted tip
    square_agreement_mm: float = 1.0  # an entry-circle fit farther than this from the face centre is dropped
    min_rod_points: int = 8
    min_edge_points: int = 3
    iterations: int = 8

    def __post_init__(self) -> None:
        if not self.fit_length_mm > 0:
            raise UserError(f"estimator.fit_length_mm={self.fit_length_mm!r} must be > 0")
        if not self.square_agreement_mm > 0:
            raise UserError(f"estimator.square_agreement_mm={self.square_agreement_mm!r} must be > 0")
        if not self.face_tolerance_mm > 0:
            raise UserError(f"estimator.face_tolerance_mm={self.face_tolerance_mm!r} must be > 0")
        if not self.hole_behind_mm >= 0:
            raise UserError(f"estimator.hole_behind_mm={self.hole_behind_mm!r} must be >= 0")
        if not self.plane_band_mm > 0:
            raise UserError(f"estimator.plane_band_mm={self.plane_band_mm!r} must be > 0")
        for name in ("min_rod_points", "min_edge_points", "iterations"):
            if getattr(self, name) < 1:
                raise UserError(f"estimator.{name}={getattr(self, name)!r} must be >= 1")


@dataclass
class Estimate:
    """One geometry measurement: g relative to the estimated hole, and the fitted primitives (world, mm)."""

    g: np.ndarray
    valid: bool
    reason: str | None = None
    hole_centre: np.ndarray | None = None
    hole_axis: np.ndarray | None = None
    tip: np.ndarray | None = None
    rod_axis: np.ndarray | None = None
    tip_hidden: bool = False
    counts: dict = field(default_factory=dict)  # points used per primitive
    hole_source: str | None = None  # "entry circle", "holder face" or "opening centroid"


def _invalid(reason: str, **counts) -> Estimate:
    return Estimate(np.full(5, np.nan), False, reason, counts=counts)


# ----------------------------------------------------------------------------------------------------
# compiled kernels (numba, cached on disk); world points are computed per pixel from the calibration,
# so nothing is precomputed per camera pose


@numba.njit(cache=True, inline="always")
def _pixel_ray(r, c, fx, fy, cx, cy, R):
    """World direction (z-scaled) of the ray through the centre of pixel (r, c)."""
    u = (c + 0.5 - cx) / fx
    v = (r + 0.5 - cy) / fy
    return (R[0, 0] * u + R[0, 1] * v + R[0, 2], R[1, 0] * u + R[1, 1] * v + R[1, 2],
            R[2, 0] * u + R[2, 1] * v + R[2, 2])


@numba.njit(cache=True)
def _components(labels):
    """4-connected components of the rod, hole and holder pixels, all classes in one pass.

    Returns the component image (-1 elsewhere), each component's class and area, and their number.
    """
    h, w = labels.shape
    parent = np.empty(h * w, np.int32)
    for r in range(h):
        for c in range(w):
            i = r * w + c
            parent[i] = i
            lab = labels[r, c]
            if lab != ROD and lab != HOLE and lab != HOLDER:
                continue
            if c > 0 and labels[r, c - 1] == lab:
                parent[i] = find_root(parent, i - 1)
            if r > 0 and labels[r - 1, c] == lab:
                a, b = find_root(parent, i - w), find_root(parent, i)
                if a < b:
                    parent[b] = a
                elif b < a:
                    parent[a] = b
    comp = np.full((h, w), -1, np.int32)
    index = np.full(h * w, -1, np.int32)
    cls = np.empty(h * w, np.uint8)
    area = np.empty(h * w, np.int64)
    n = 0
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab != ROD and lab != HOLE and lab != HOLDER:
                continue
            root = find_root(parent, r * w + c)
            k = index[root]
            if k < 0:
                k = n
                index[root] = k
                cls[k] = lab
                area[k] = 0
                n += 1
            comp[r, c] = k
            area[k] += 1
    return comp, cls[:n], area[:n], n


@numba.njit(cache=True)
def _view_points(labels, depth, fx, fy, cx, cy, pos, R, f_holder, f_rod):
    """One view's masks and back-projected points.

    Holder and rod keep their components of at least ``f_holder`` / ``f_rod`` of their largest one's
    area; every hole component is a candidate (numbered in ``hole_id``). ``code`` marks kept holder and
    rod pixels, and hole pixels with a depth return. Points (depth > 0) in row-major order: holder,
    rod, hole with their component numbers and pixels.
    """
    h, w = labels.shape
    comp, cls, area, n = _components(labels)
    big_h, big_r = 0, 0
    for k in range(n):
        if cls[k] == HOLDER and area[k] > big_h:
            big_h = area[k]
        elif cls[k] == ROD and area[k] > big_r:
            big_r = area[k]
    keep = np.zeros(n, np.uint8)
    hole_of = np.full(n, -1, np.int32)
    n_hole = 0
    for k in range(n):
        if cls[k] == HOLDER:
            if area[k] >= f_holder * big_h:
                keep[k] = HOLDER
        elif cls[k] == ROD:
            if area[k] >= f_rod * big_r:
                keep[k] = ROD
        else:
            keep[k] = HOLE
            hole_of[k] = n_hole
            n_hole += 1
    cap_h, cap_r, cap_o = 0, 0, 0
    for k in range(n):
        if keep[k] == HOLDER:
            cap_h += area[k]
        elif keep[k] == ROD:
            cap_r += area[k]
        elif keep[k] == HOLE:
            cap_o += area[k]
    holder = np.empty((cap_h, 3))
    rod = np.empty((cap_r, 3))
    hole = np.empty((cap_o, 3))
    hole_rc = np.empty((cap_o, 2), np.int64)
    hole_ids = np.empty(cap_o, np.int32)
    code = np.zeros((h, w), np.uint8)
    hole_id = np.full((h, w), -1, np.int32)
    nh, nr, no = 0, 0, 0
    for r in range(h):
        for c in range(w):
            k = comp[r, c]
            if k < 0 or keep[k] == 0:
                continue
            kind = keep[k]
            z = np.float64(depth[r, c])
            seen = z > 0
            if kind != HOLE:
                code[r, c] = kind
            if not seen:
                continue
            x = (c + 0.5 - cx) / fx * z
            y = (r + 0.5 - cy) / fy * z
            if kind == HOLDER:
                out, i = holder, nh
                nh += 1
            elif kind == ROD:
                out, i = rod, nr
                nr += 1
            else:
                out, i = hole, no
                code[r, c] = HOLE
                hole_id[r, c] = hole_of[k]
                hole_ids[no] = hole_of[k]
                hole_rc[no, 0], hole_rc[no, 1] = r, c
                no += 1
            for j in range(3):
                out[i, j] = pos[j] + (x * R[j, 0] + y * R[j, 1] + z * R[j, 2])
    return code, hole_id, n_hole, holder[:nh], rod[:nr], hole[:no], hole_ids[:no], hole_rc[:no]


@numba.njit(cache=True)
def _signed(points, p0, n):
    """Signed distances of ``points`` to the plane (p0, n)."""
    out = np.empty(len(points))
    for i in range(len(points)):
        out[i] = (points[i, 0] - p0[0]) * n[0] + (points[i, 1] - p0[1]) * n[1] + (points[i, 2] - p0[2]) * n[2]
    return out


@numba.njit(cache=True)
def _hole_keep(points, ids, n_hole, p0, n, behind):
    """Which hole components are seen behind the face plane (median signed distance), and their points."""
    d = _signed(points, p0, n)
    size = np.zeros(n_hole, np.int64)
    for i in range(len(ids)):
        size[ids[i]] += 1
    start = np.zeros(n_hole + 1, np.int64)
    for k in range(n_hole):
        start[k + 1] = start[k] + size[k]
    grouped = np.empty(len(ids))
    fill = start[:-1].copy()
    for i in range(len(ids)):
        grouped[fill[ids[i]]] = d[i]
        fill[ids[i]] += 1
    keep = np.zeros(n_hole, np.bool_)
    kept = 0
    for k in range(n_hole):
        if size[k] > 0 and np.median(grouped[start[k] : start[k + 1]]) > behind:
            keep[k] = True
            kept += size[k]
    return keep, kept


@numba.njit(cache=True, inline="always")
def _plane_hit(r, c, fx, fy, cx, cy, pos, R, p0, n, num, out, i):
    """Write where the ray of pixel (r, c) meets the plane (p0, n) into ``out[i]`` (``num``: (p0 - pos)·n)."""
    d0, d1, d2 = _pixel_ray(r, c, fx, fy, cx, cy, R)
    t = num / (d0 * n[0] + d1 * n[1] + d2 * n[2])
    out[i, 0] = pos[0] + t * d0
    out[i, 1] = pos[1] + t * d1
    out[i, 2] = pos[2] + t * d2


@numba.njit(cache=True)
def _edge_mids(code, hole_rc, hole_ids, keep, fx, fy, cx, cy, pos, R, p0, n):
    """Face-plane midpoints of the rays of kept hole pixels and their 4-neighbouring holder pixels.

    Pairs in the order right, down, left, up neighbour, each in row-major order of the hole pixel.
    """
    h, w = code.shape
    m = 0
    for i in range(len(hole_rc)):
        if keep[hole_ids[i]]:
            r, c = hole_rc[i, 0], hole_rc[i, 1]
            m += ((c + 1 < w and code[r, c + 1] == HOLDER) + (r + 1 < h and code[r + 1, c] == HOLDER)
                  + (c > 0 and code[r, c - 1] == HOLDER) + (r > 0 and code[r - 1, c] == HOLDER))
    mids = np.empty((m, 3))
    a = np.empty((1, 3))
    b = np.empty((1, 3))
    num = (p0[0] - pos[0]) * n[0] + (p0[1] - pos[1]) * n[1] + (p0[2] - pos[2]) * n[2]
    j = 0
    for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
        for i in range(len(hole_rc)):
            r, c = hole_rc[i, 0], hole_rc[i, 1]
            rr, cc = r + dr, c + dc
            if not keep[hole_ids[i]] or rr < 0 or rr >= h or cc < 0 or cc >= w or code[rr, cc] != HOLDER:
                continue
            _plane_hit(r, c, fx, fy, cx, cy, pos, R, p0, n, num, a, 0)
            _plane_hit(rr, cc, fx, fy, cx, cy, pos, R, p0, n, num, b, 0)
            for k in range(3):
                mids[j, k] = 0.5 * (a[0, k] + b[0, k])
            j += 1
    return mids


@numba.njit(cache=True)
def _opening(hole_rc, hole_ids, keep, fx, fy, cx, cy, pos, R, p0, n):
    """Face-plane points of the rays of every kept hole pixel (row-major)."""
    m = 0
    for i in range(len(hole_ids)):
        m += keep[hole_ids[i]]
    out = np.empty((m, 3))
    num = (p0[0] - pos[0]) * n[0] + (p0[1] - pos[1]) * n[1] + (p0[2] - pos[2]) * n[2]
    j = 0
    for i in range(len(hole_ids)):
        if keep[hole_ids[i]]:
            _plane_hit(hole_rc[i, 0], hole_rc[i, 1], fx, fy, cx, cy, pos, R, p0, n, num, out, j)
            j += 1
    return out


@numba.njit(cache=True)
def _mean(points):
    c = np.zeros(3)
    for i in range(len(points)):
        for j in range(3):
            c[j] += points[i, j]
    return c / len(points)


@numba.njit(cache=True)
def _principal(points):
    """Centroid and the principal directions (columns, ascending spread) of ``points``."""
    c = _mean(points)
    a = np.zeros((3, 3))
    for i in range(len(points)):
        x, y, z = points[i, 0] - c[0], points[i, 1] - c[1], points[i, 2] - c[2]
        a[0, 0] += x * x
        a[0, 1] += x * y
        a[0, 2] += x * z
        a[1, 1] += y * y
        a[1, 2] += y * z
        a[2, 2] += z * z
    a[1, 0], a[2, 0], a[2, 1] = a[0, 1], a[0, 2], a[1, 2]
    _, v = np.linalg.eigh(a)
    return c, v


@numba.njit(cache=True)
def _fit_plane(points):
    c, v = _principal(points)
    return c, v[:, 0].copy()


@numba.njit(cache=True)
def _face_plane(holder, edges, band):
    """Entry-face plane: the densest slab of holder y (bins ``edges``) seeds a fit, refitted twice."""
    nb = len(edges) - 1
    hist = np.zeros(nb, np.int64)
    y = holder[:, 1]
    for i in range(len(y)):
        k = np.searchsorted(edges, y[i], side="right") - 1
        if k == nb and y[i] == edges[nb]:
            k = nb - 1
        if 0 <= k < nb:
            hist[k] += 1
    k = np.argmax(hist)
    slab = y[(y >= edges[k]) & (y < edges[k + 1])]
    y0 = np.median(slab)
    face = holder[np.abs(y - y0) < 2.0 * band]
    if len(face) < 3:
        return False, np.zeros(3), np.zeros(3)
    p0, n = _fit_plane(face)
    for _ in range(2):
        inl = holder[np.abs(_signed(holder, p0, n)) < band]
        if len(inl) >= 3:
            p0, n = _fit_plane(inl)
    if n[1] < 0:
        n = -n
    return True, p0, n


@numba.njit(cache=True)
def _plane_uv(points, p0, e1, e2):
    """In-plane coordinates of ``points`` along e1, e2 from p0."""
    uv = np.empty((len(points), 2))
    for i in range(len(points)):
        x, y, z = points[i, 0] - p0[0], points[i, 1] - p0[1], points[i, 2] - p0[2]
        uv[i, 0] = x * e1[0] + y * e1[1] + z * e1[2]
        uv[i, 1] = x * e2[0] + y * e2[1] + z * e2[2]
    return uv


@numba.njit(cache=True)
def _square(holder, p0, n, e1, e2, band):
    """Count, min and max in-plane coordinates of the holder points within ``band`` of the face plane."""
    d = _signed(holder, p0, n)
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    m = 0
    for i in range(len(holder)):
        if not abs(d[i]) < band:
            continue
        m += 1
        x, y, z = holder[i, 0] - p0[0], holder[i, 1] - p0[1], holder[i, 2] - p0[2]
        u = x * e1[0] + y * e1[1] + z * e1[2]
        v = x * e2[0] + y * e2[1] + z * e2[2]
        lo[0], hi[0] = min(lo[0], u), max(hi[0], u)
        lo[1], hi[1] = min(lo[1], v), max(hi[1], v)
    return m, lo, hi


# Normal equations are solved by Cholesky; when a pivot falls below this fraction of its diagonal the
# system is near rank-deficient and the least-squares solver (minimum-norm, SVD) takes over.
_PIVOT_FRACTION = 1e-4


@numba.njit(cache=True)
def _cholesky_solve(a, b):
    """Solve the symmetric positive definite ``a x = b`` in place; False if ``a`` is near singular."""
    k = len(b)
    for j in range(k):
        d = a[j, j]
        for m in range(j):
            d -= a[j, m] * a[j, m]
        if not d > _PIVOT_FRACTION * a[j, j]:
            return False
        d = np.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, k):
            s = a[i, j]
            for m in range(j):
                s -= a[i, m] * a[j, m]
            a[i, j] = s / d
    for i in range(k):
        s = b[i]
        for m in range(i):
            s -= a[i, m] * b[m]
        b[i] = s / a[i, i]
    for i in range(k - 1, -1, -1):
        s = b[i]
        for m in range(i + 1, k):
            s -= a[m, i] * b[m]
        b[i] = s / a[i, i]
    return True


@numba.njit(cache=True)
def _lstsq(jac, rhs):
    """``np.linalg.lstsq(jac, rhs, rcond=None)``'s solution."""
    x, _, _, _ = np.linalg.lstsq(jac, rhs, rcond=np.finfo(np.float64).eps * max(jac.shape[0], jac.shape[1]))
    return x


@numba.njit(cache=True)
def _circle_system(uv, c, radius):
    """Jacobian and residuals of the distances of ``uv`` to ``c`` minus the radius."""
    n = len(uv)
    jac = np.empty((n, 2))
    res = np.empty(n)
    for i in range(n):
        d0, d1 = uv[i, 0] - c[0], uv[i, 1] - c[1]
        rho = max(np.sqrt(d0 * d0 + d1 * d1), 1e-9)
        jac[i, 0], jac[i, 1] = -d0 / rho, -d1 / rho
        res[i] = rho - radius
    return jac, res


@numba.njit(cache=True)
def _circle_gn(uv, c, radius, iterations):
    c = c.copy()
    for _ in range(iterations):
        a00 = a10 = a11 = g0 = g1 = 0.0
        for i in range(len(uv)):
            d0, d1 = uv[i, 0] - c[0], uv[i, 1] - c[1]
            rho = max(np.sqrt(d0 * d0 + d1 * d1), 1e-9)
            j0, j1 = -d0 / rho, -d1 / rho
            ri = rho - radius
            a00 += j0 * j0
            a10 += j1 * j0
            a11 += j1 * j1
            g0 -= j0 * ri
            g1 -= j1 * ri
        a = np.array([[a00, a10], [a10, a11]])
        g = np.array([g0, g1])
        if not _cholesky_solve(a, g):
            jac, res = _circle_system(uv, c, radius)
            g = _lstsq(jac, -res)
        c += g
        if np.sqrt(g[0] * g[0] + g[1] * g[1]) < 1e-7:
            break
    return c


@numba.njit(cache=True)
def _fit_circle(uv, radius, iterations, robust):
    c0 = np.array([np.median(uv[:, 0]), np.median(uv[:, 1])])
    c = _circle_gn(uv, c0, radius, iterations)
    if robust and len(uv) > 5:
        for _ in range(2):
            res = np.empty(len(uv))
            for i in range(len(uv)):
                d0, d1 = uv[i, 0] - c[0], uv[i, 1] - c[1]
                res[i] = abs(np.sqrt(d0 * d0 + d1 * d1) - radius)
            keep = res <= max(0.3 * radius, 3.0 * 1.4826 * np.median(res))
            m = keep.sum()
            if m < 3 or m == len(uv):
                break
            uv = uv[keep]
            c = _circle_gn(uv, c, radius, iterations)
    return c


@numba.njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@numba.njit(cache=True)
def _normal_basis(t):
    """Two unit vectors normal to the unit axis ``t`` and to each other."""
    e1 = _cross(t, np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 0.0, 1.0]))
    e1 /= np.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
    return e1, _cross(t, e1)


@numba.njit(cache=True)
def _hole_frame(t):
    """:func:`core.geometry.frame_from_tangent` (the same Rodrigues arithmetic), compiled."""
    t = t / np.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
    axis = np.array([t[2], 0.0, -t[0]])  # +y × t
    s = np.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    c = t[1]
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag(np.array([1.0, -1.0, -1.0]))
    v = axis / s * np.arctan2(s, c)
    th = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if th < 1e-8:
        a, b = 1.0 - th**2 / 6.0, 0.5 - th**2 / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th**2
    return np.eye(3) + a * K + b * (K @ K)


@numba.njit(cache=True)
def _axis_residuals(points, q, t, radius):
    """Axial positions and |distance to the axis (q, t) − radius| of ``points``."""
    n = len(points)
    s = np.empty(n)
    res = np.empty(n)
    for i in range(n):
        w0, w1, w2 = points[i, 0] - q[0], points[i, 1] - q[1], points[i, 2] - q[2]
        si = w0 * t[0] + w1 * t[1] + w2 * t[2]
        p0, p1, p2 = w0 - si * t[0], w1 - si * t[1], w2 - si * t[2]
        s[i] = si
        res[i] = abs(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2) - radius)
    return s, res


@numba.njit(cache=True)
def _cylinder_residuals(points, q, t, radius):
    """Distance to the axis (q, t) minus the radius, per point."""
    n = len(points)
    res = np.empty(n)
    for i in range(n):
        w0, w1, w2 = points[i, 0] - q[0], points[i, 1] - q[1], points[i, 2] - q[2]
        s = w0 * t[0] + w1 * t[1] + w2 * t[2]
        p0, p1, p2 = w0 - s * t[0], w1 - s * t[1], w2 - s * t[2]
        res[i] = max(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-9) - radius
    return res


@numba.njit(cache=True)
def _cylinder_jacobian(points, q, t, e1, e2):
    """Derivatives of the axis distance w.r.t. moves of q along (e1, e2) and tilts of t toward them."""
    n = len(points)
    jac = np.empty((n, 4))
    for i in range(n):
        w0, w1, w2 = points[i, 0] - q[0], points[i, 1] - q[1], points[i, 2] - q[2]
        s = w0 * t[0] + w1 * t[1] + w2 * t[2]
        p0, p1, p2 = w0 - s * t[0], w1 - s * t[1], w2 - s * t[2]
        rho = max(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-9)
        p0, p1, p2 = p0 / rho, p1 / rho, p2 / rho
        n1 = -(p0 * e1[0] + p1 * e1[1] + p2 * e1[2])
        n2 = -(p0 * e2[0] + p1 * e2[1] + p2 * e2[2])
        jac[i, 0], jac[i, 1], jac[i, 2], jac[i, 3] = n1, n2, n1 * s, n2 * s
    return jac


@numba.njit(cache=True)
def _fit_cylinder_ls(points, radius, axis0, iterations):
    t = axis0 / np.sqrt(axis0[0] * axis0[0] + axis0[1] * axis0[1] + axis0[2] * axis0[2])
    q = _mean(points)
    n = len(points)
    for _ in range(iterations):
        e1, e2 = _normal_basis(t)
        a00 = a10 = a11 = a20 = a21 = a22 = a30 = a31 = a32 = a33 = 0.0
        g0 = g1 = g2 = g3 = 0.0
        for i in range(n):
            w0, w1, w2 = points[i, 0] - q[0], points[i, 1] - q[1], points[i, 2] - q[2]
            s = w0 * t[0] + w1 * t[1] + w2 * t[2]
            p0, p1, p2 = w0 - s * t[0], w1 - s * t[1], w2 - s * t[2]
            rho = max(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-9)
            ri = rho - radius
            inv = -1.0 / rho
            n1 = (p0 * e1[0] + p1 * e1[1] + p2 * e1[2]) * inv
            n2 = (p0 * e2[0] + p1 * e2[1] + p2 * e2[2]) * inv
            j0, j1, j2, j3 = n1, n2, n1 * s, n2 * s
            a00 += j0 * j0
            a10 += j1 * j0
            a11 += j1 * j1
            a20 += j2 * j0
            a21 += j2 * j1
            a22 += j2 * j2
            a30 += j3 * j0
            a31 += j3 * j1
            a32 += j3 * j2
            a33 += j3 * j3
            g0 -= j0 * ri
            g1 -= j1 * ri
            g2 -= j2 * ri
            g3 -= j3 * ri
        a = np.array([[a00, a10, a20, a30], [a10, a11, a21, a31], [a20, a21, a22, a32], [a30, a31, a32, a33]])
        g = np.array([g0, g1, g2, g3])
        if not _cholesky_solve(a, g):
            g = _lstsq(_cylinder_jacobian(points, q, t, e1, e2), -_cylinder_residuals(points, q, t, radius))
        q = q + g[0] * e1 + g[1] * e2
        t = t + g[2] * e1 + g[3] * e2
        t /= np.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
        if np.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + g[3] * g[3]) < 1e-8:
            break
    return q, t


@numba.njit(cache=True)
def _fit_cylinder(points, radius, axis0, iterations, robust):
    q, t = _fit_cylinder_ls(points, radius, axis0, iterations)
    if robust and len(points) > 8:
        for _ in range(2):
            _, res = _axis_residuals(points, q, t, radius)
            keep = res <= max(0.25 * radius, 3.0 * 1.4826 * np.median(res))
            m = keep.sum()
            if m < 6 or m == len(points):
                break
            points = points[keep]
            q, t = _fit_cylinder_ls(points, radius, t, iterations)
    return q, t


@numba.njit(cache=True)
def _rod_axis(rod, centre, n, radius, fit_length, min_points, iterations):
    """Distal cylinder fit of the rod points in front of the face plane, and the farthest inlier.

    Status 0: (q, t, lower); 1: too few points in front of the face; 2: they form no cylinder.
    """
    rod = rod[_signed(rod, centre, n) < -0.2]
    if len(rod) < min_points:
        return 1, np.zeros(3), np.zeros(3), 0.0
    q, v = _principal(rod)
    t = v[:, 2].copy()
    if not t[0] * n[0] + t[1] * n[1] + t[2] * n[2] > 0:
        t = -t
    for it in range(3):
        s, res = _axis_residuals(rod, q, t, radius)
        inl = res <= max((0.25 if it > 0 else 2.0) * radius, 3.0 * 1.4826 * np.median(res))
        if inl.sum() < min_points:
            return 2, q, t, 0.0
        sel = inl & (s >= s[inl].max() - fit_length)
        if sel.sum() < min_points:
            break
        q, t = _fit_cylinder(rod[sel], radius, t, iterations, True)
        if t[0] * n[0] + t[1] * n[1] + t[2] * n[2] < 0:
            t = -t
    s, res = _axis_residuals(rod, q, t, radius)
    inl = res <= max(0.25 * radius, 3.0 * 1.4826 * np.median(res))
    return 0, q, t, s[inl].max()


@numba.njit(cache=True)
def _piece_rect(pos, R, fx, fy, cx, cy, h, w, q, t, radius, s0, s1):
    """Rows [r0, r1) and columns [c0, c1) of the bounding rectangle of the piece's projected box."""
    e1, e2 = _normal_basis(t)
    umin, vmin, umax, vmax = np.inf, np.inf, -np.inf, -np.inf
    for a in (s0, s1):
        for b in (-1.0, 1.0):
            for c in (-1.0, 1.0):
                x = q + a * t + b * radius * e1 + c * radius * e2 - pos
                qc0 = x[0] * R[0, 0] + x[1] * R[1, 0] + x[2] * R[2, 0]
                qc1 = x[0] * R[0, 1] + x[1] * R[1, 1] + x[2] * R[2, 1]
                z = x[0] * R[0, 2] + x[1] * R[1, 2] + x[2] * R[2, 2]
                if not z > 1e-6:
                    return 0, h, 0, w  # the piece reaches behind the camera: no bounding rectangle
                u, v = fx * qc0 / z + cx, fy * qc1 / z + cy
                umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
    c0, r0 = int(np.floor(umin - 1.5)), int(np.floor(vmin - 1.5))
    c1, r1 = int(np.ceil(umax + 1.5)), int(np.ceil(vmax + 1.5))
    return max(r0, 0), max(min(r1, h), 0), max(c0, 0), max(min(c1, w), 0)


@numba.njit(cache=True)
def _tip_bound_view(rod, rod_value, depth, rect, fx, fy, cx, cy, pos, R, q, t, radius, lower, window):
    """Smallest in-cylinder axial position in (lower, lower + window) of a free non-rod ray of the rect."""
    w0, w1, w2 = pos[0] - q[0], pos[1] - q[1], pos[2] - q[2]
    wu = w0 * t[0] + w1 * t[1] + w2 * t[2]
    p0, p1, p2 = w0 - wu * t[0], w1 - wu * t[1], w2 - wu * t[2]
    c = (p0 * p0 + p1 * p1 + p2 * p2) - radius * radius
    upper = lower + window
    best = np.inf
    for r in range(rect[0], rect[1]):
        for col in range(rect[2], rect[3]):
            if rod[r, col] == rod_value:
                continue
            d0, d1, d2 = _pixel_ray(r, col, fx, fy, cx, cy, R)
            du = d0 * t[0] + d1 * t[1] + d2 * t[2]
            e0, e1, e2 = d0 - du * t[0], d1 - du * t[1], d2 - du * t[2]
            a = e0 * e0 + e1 * e1 + e2 * e2
            b = e0 * p0 + e1 * p1 + e2 * p2
            disc = b * b - a * c
            if not (disc > 0 and a > 1e-12):
                continue
            sq = np.sqrt(disc)
            t1, t2 = (-b - sq) / a, (-b + sq) / a
            obs = np.float64(depth[r, col])
            if not (t1 > 0 and (obs <= 0 or t1 < obs - 0.05)):
                continue
            te = min(t2, obs) if obs > 0 else t2
            s_in = min(wu + t1 * du, wu + te * du)
            if s_in > lower and s_in < upper and s_in < best:
                best = s_in
    return best


# ----------------------------------------------------------------------------------------------------
# public helpers


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _calibration(camera) -> tuple:
    k = camera.intrinsics
    return float(k.fx), float(k.fy), float(k.cx), float(k.cy), _f64(camera.position), _f64(camera.rotation)


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane: centroid and unit normal (smallest principal direction)."""
    return _fit_plane(_f64(points))


def fit_circle_known_radius(
    uv: np.ndarray, radius: float, iterations: int = 10, robust: bool = True
) -> np.ndarray:
    """Centre of a circle of known radius through 2-D points (Gauss–Newton from the median).

    With ``robust``, points farther than max(0.3 R, 3 MAD) from the fitted circle are dropped and the
    fit is repeated (spurious hole blobs next to the holder).
    """
    return _fit_circle(_f64(uv), float(radius), int(iterations), bool(robust))


def fit_cylinder(
    points: np.ndarray, radius: float, axis0: np.ndarray, iterations: int = 8, robust: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Robust :func:`fit_cylinder_ls`: points with residual above max(0.25 r, 3 MAD) are dropped, refit."""
    return _fit_cylinder(_f64(points), float(radius), _f64(axis0), int(iterations), bool(robust))


def fit_cylinder_ls(
    points: np.ndarray, radius: float, axis0: np.ndarray, iterations: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Axis (point, unit direction) of a cylinder of known radius through surface points.

    Gauss–Newton over a point moved in the plane normal to the axis and a direction tilted toward two
    normal directions; the residual is the distance to the axis minus the known radius. The 4 × 4
    normal equations are solved directly (least squares when they are near singular).
    """
    return _fit_cylinder_ls(_f64(points), float(radius), _f64(axis0), int(iterations))


def _piece_window(camera, q: np.ndarray, t: np.ndarray, radius: float, s0: float, s1: float) -> tuple:
    """Pixels (rows r0:r1, columns c0:c1) whose rays can meet the cylinder piece between s0 and s1.

    The piece lies in the box [s0, s1] × [-r, r]² of the axis frame; with the box in front of the camera
    its image lies inside the bounding rectangle of its eight projected corners (one pixel of margin).
    Any other pixel's ray misses the piece, so leaving it out cannot change the bound.
    """
    fx, fy, cx, cy, pos, rot = _calibration(camera)
    h, w = camera.shape
    return _piece_rect(pos, rot, fx, fy, cx, cy, h, w, _f64(q), _f64(t), float(radius), float(s0), float(s1))


def _tip_bound(views, rods, rod_value, q, t, radius, lower, window_mm) -> float:
    best = np.inf
    for v, rod in zip(views, rods, strict=True):
        fx, fy, cx, cy, pos, rot = _calibration(v.camera)
        rect = np.asarray(_piece_window(v.camera, q, t, radius, lower, lower + window_mm), np.int64)
        best = min(best, _tip_bound_view(rod, rod_value, v.depth, rect, fx, fy, cx, cy, pos, rot, q, t,
                                         float(radius), float(lower), float(window_mm)))
    return float(best)


def tip_upper_bound(
    views: list[View],
    rod_masks: list[np.ndarray],
    q: np.ndarray,
    t: np.ndarray,
    radius: float,
    lower: float,
    window_mm: float = 10.0,
) -> float:
    """Smallest arc position (along axis ``t`` from ``q``) that a non-rod pixel ray proves empty.

    A ray that enters the fitted (infinite) cylinder unobstructed but does not see the rod passes only
    beyond the tip, so the tip lies before the smallest axial position of its in-cylinder segment. With
    the farthest rod point as the lower bound, the midpoint brackets the endpoint to sub-pixel accuracy.
    Returns ``inf`` when no ray within ``window_mm`` past ``lower`` constrains it.
    """
    masks = [np.ascontiguousarray(m, dtype=np.bool_) for m in rod_masks]
    return _tip_bound(views, masks, True, _f64(q), _f64(t), radius, lower, window_mm)


class GeometryEstimator:
    """Estimated g = [x, z, d, θx, θz] relative to the hole from an :class:`Observation`."""

    def __init__(self, task: TaskSpec | None = None, **options) -> None:
        self.task = task or TaskSpec()
        self.config = build_options(EstimatorConfig, "estimator 'geometry'", options)

    def _face_square_centre(self, holder: np.ndarray, p0: np.ndarray, n: np.ndarray, F: np.ndarray):
        """In-plane centre of the holder's entry face from its extreme points, if the whole face is seen."""
        m, lo, hi = _square(holder, p0, n, _f64(F[:, 0]), _f64(F[:, 2]), float(self.config.plane_band_mm))
        if m < 20:
            return None
        width = 2.0 * self.task.hole.holder_half_width_mm
        if np.any(np.abs((hi - lo) - width) > self.config.face_tolerance_mm):
            return None  # clipped by the image border or occluded at an edge
        return 0.5 * (lo + hi)

    def estimate(
        self, obs: Observation, rod_diameter_mm: float | None = None, grasp: int | None = None
    ) -> Estimate:
        """One measurement; ``valid`` is False (g NaN) when the evidence is insufficient."""
        if not obs.valid:
            return _invalid("observation invalid (tracking lost)")
        cfg = self.config
        diameter = float(rod_diameter_mm if rod_diameter_mm is not None else self.task.rod.diameter_mm)
        r_rod = 0.5 * diameter
        r_hole = 0.5 * self.task.hole.diameter_mm(diameter)
        views = [obs.side, obs.wrist]
        calib = [_calibration(v.camera) for v in views]
        seen = [_view_points(np.ascontiguousarray(v.labels), v.depth, *k, 0.5, 0.2)
                for v, k in zip(views, calib, strict=True)]
        codes = [s[0] for s in seen]
        holder = np.concatenate([s[3] for s in seen])
        rod = np.concatenate([s[4] for s in seen])
        counts = {"rod": len(rod), "holder": len(holder)}
        if len(holder) < 3:
            return _invalid("holder not visible", **counts)
        if len(rod) < cfg.min_rod_points:
            return _invalid("too few rod pixels", **counts)
        # --- entry-face plane: the densest slab of holder points across the (nominal) axis seeds the fit
        band = cfg.plane_band_mm
        edges = np.arange(holder[:, 1].min(), holder[:, 1].max() + 2 * band, band)
        ok, p0, n = _face_plane(holder, edges, float(band))
        if not ok:
            return _invalid("holder face not visible", **counts)
        # --- hole: components seen behind the face plane (inside the bore); others are mislabels
        keeps, n_hole = [], 0
        for s in seen:
            keep, kept = _hole_keep(s[5], s[6], s[2], p0, n, float(cfg.hole_behind_mm))
            keeps.append(keep)
            n_hole += kept
        counts["hole"] = n_hole
        # --- entry circle from hole/holder boundary midpoints; else the centre of the holder's face
        # square (the hole is centred in it); else the centroid of the visible opening
        F = _hole_frame(n)  # columns: hole-frame x, y (= n), z in the world
        e1, e2 = _f64(F[:, 0]), _f64(F[:, 2])
        mids = np.concatenate([_edge_mids(s[0], s[7], s[6], keep, *k, p0, n)
                               for s, keep, k in zip(seen, keeps, calib, strict=True)])
        counts["edge"] = len(mids)
        square = self._face_square_centre(holder, p0, n, F)
        circle = None
        if len(mids) >= cfg.min_edge_points:
            circle = _fit_circle(_plane_uv(mids, p0, e1, e2), float(r_hole), 10, True)
            if square is not None and np.linalg.norm(circle - square) > cfg.square_agreement_mm:
                circle = None  # a sliver of the opening: the fit is not constrained, trust the face
        if circle is not None:
            cuv, source = circle, "entry circle"
        elif square is not None:
            cuv, source = square, "holder face"
        elif n_hole:
            opening = np.concatenate([_opening(s[7], s[6], keep, *k, p0, n)
                                      for s, keep, k in zip(seen, keeps, calib, strict=True)])
            cuv, source = _plane_uv(opening, p0, e1, e2).mean(axis=0), "opening centroid"
        else:
            return _invalid("neither the hole nor the whole holder face is visible", **counts)
        centre = p0 + F[:, 0] * cuv[0] + F[:, 2] * cuv[1]
        # --- rod: principal axis, distal cylinder fit, endpoint (points on or behind the entry-face
        # plane are mislabelled holder/hole surface, never visible rod, and are left out)
        status, q, tt, lower = _rod_axis(rod, centre, n, float(r_rod), float(cfg.fit_length_mm),
                                         int(cfg.min_rod_points), int(cfg.iterations))
        if status == 1:
            return _invalid("too few rod points in front of the holder", **counts)
        if status == 2:
            return _invalid("rod points do not form a cylinder", **counts)
        upper = _tip_bound(views, codes, ROD, q, tt, r_rod, lower, 10.0)
        tip = q + (0.5 * (lower + upper) if np.isfinite(upper) else lower) * tt
        # hidden tip: when the arc length from the grasp-band centre (gripper pose known) puts the tip
        # past the entry face while the visible end stops near the face, the tip is inside the hole
        hidden = False
        tip_h = F.T @ (tip - centre)
        grip = obs.extras.get("gripper_position")
        if grasp is not None and grip is not None and tip_h[1] > -cfg.hidden_margin_mm:
            arc = self.task.rod.length_mm - self.task.grasp.centre(grasp, self.task.rod)
            grip = np.asarray(grip, dtype=float)
            ext = q + ((grip - q) @ tt) * tt + arc * tt
            ext_h = F.T @ (ext - centre)
            if ext_h[1] > 0 and (ext - tip) @ tt > 0 and np.hypot(ext_h[0], ext_h[2]) < r_hole + r_rod:
                tip, tip_h, hidden = ext, ext_h, True
        g = g_from_tip(tip_h, F.T @ tt)
        return Estimate(g, True, None, centre, n, tip, tt, hidden, counts, source)
