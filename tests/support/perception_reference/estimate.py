"""Reference geometry estimator: the pure numpy/scipy implementation that ``perception.estimate`` is checked against.

Geometry estimation from semantic masks and calibrated depth (the paper's Stage 1 measurement).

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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from rodforesight.core.geometry import frame_from_tangent, g_from_tip
from rodforesight.core.task import TaskSpec
from rodforesight.perception.observation import Observation, View
from rodforesight.perception.options import build_options
from rodforesight.perception.scene import HOLDER, HOLE, ROD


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
            raise ValueError(f"estimator.fit_length_mm={self.fit_length_mm!r} must be > 0")
        if not self.square_agreement_mm > 0:
            raise ValueError(f"estimator.square_agreement_mm={self.square_agreement_mm!r} must be > 0")
        if not self.face_tolerance_mm > 0:
            raise ValueError(f"estimator.face_tolerance_mm={self.face_tolerance_mm!r} must be > 0")
        if not self.hole_behind_mm >= 0:
            raise ValueError(f"estimator.hole_behind_mm={self.hole_behind_mm!r} must be >= 0")
        if not self.plane_band_mm > 0:
            raise ValueError(f"estimator.plane_band_mm={self.plane_band_mm!r} must be > 0")
        for name in ("min_rod_points", "min_edge_points", "iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"estimator.{name}={getattr(self, name)!r} must be >= 1")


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


def _main_components(mask: np.ndarray, fraction: float) -> np.ndarray:
    """The connected components of ``mask`` with at least ``fraction`` of the largest one's area."""
    lab, n = ndimage.label(mask)
    if n <= 1:
        return mask
    areas = np.bincount(lab.ravel())[1:]
    keep = np.flatnonzero(areas >= fraction * areas.max()) + 1
    return np.isin(lab, keep)


def _points(view: View, mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask & (view.depth > 0))
    return view.camera.back_project(rows, cols, view.depth[rows, cols])


def _edge_pairs(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of hole pixels and of their 4-neighbouring holder pixels, pairwise."""
    a_list, b_list = [], []
    h, w = labels.shape
    for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
        src = labels[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
        dst = labels[max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)]
        r, c = np.nonzero((src == HOLE) & (dst == HOLDER))
        r, c = r + max(0, -dr), c + max(0, -dc)
        a_list.append(np.stack([r, c], -1))
        b_list.append(np.stack([r + dr, c + dc], -1))
    return np.concatenate(a_list), np.concatenate(b_list)


def _ray_plane(view: View, rc: np.ndarray, p0: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Where the rays of pixels ``rc`` meet the plane (p0, n)."""
    cam = view.camera
    k = cam.intrinsics
    q = np.stack([(rc[:, 1] + 0.5 - k.cx) / k.fx, (rc[:, 0] + 0.5 - k.cy) / k.fy, np.ones(len(rc))], -1)
    d = q @ cam.rotation.T
    t = ((p0 - cam.position) @ n) / (d @ n)
    return cam.position + t[:, None] * d


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane: centroid and unit normal (smallest principal direction)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[-1]


def fit_circle_known_radius(
    uv: np.ndarray, radius: float, iterations: int = 10, robust: bool = True
) -> np.ndarray:
    """Centre of a circle of known radius through 2-D points (Gauss–Newton from the median).

    With ``robust``, points farther than max(0.3 R, 3 MAD) from the fitted circle are dropped and the
    fit is repeated (spurious hole blobs next to the holder).
    """
    c = _circle_gn(uv, np.median(uv, axis=0), radius, iterations)
    if robust and len(uv) > 5:
        for _ in range(2):
            res = np.abs(np.linalg.norm(uv - c, axis=1) - radius)
            mad = np.median(res)
            keep = res <= max(0.3 * radius, 3.0 * 1.4826 * mad)
            if keep.sum() < 3 or keep.all():
                break
            uv = uv[keep]
            c = _circle_gn(uv, c, radius, iterations)
    return c


def _circle_gn(uv: np.ndarray, c: np.ndarray, radius: float, iterations: int) -> np.ndarray:
    for _ in range(iterations):
        d = uv - c
        rho = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        res = rho - radius
        J = -d / rho[:, None]
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c = c + step
        if np.linalg.norm(step) < 1e-7:
            break
    return c


def fit_cylinder(
    points: np.ndarray, radius: float, axis0: np.ndarray, iterations: int = 8, robust: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Robust :func:`fit_cylinder_ls`: points with residual above max(0.25 r, 3 MAD) are dropped, refit."""
    q, t = fit_cylinder_ls(points, radius, axis0, iterations)
    if robust and len(points) > 8:
        for _ in range(2):
            w = points - q
            res = np.abs(np.linalg.norm(w - np.outer(w @ t, t), axis=1) - radius)
            keep = res <= max(0.25 * radius, 3.0 * 1.4826 * np.median(res))
            if keep.sum() < 6 or keep.all():
                break
            points = points[keep]
            q, t = fit_cylinder_ls(points, radius, t, iterations)
    return q, t


def _cross(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross``'s arithmetic without its per-call overhead)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _normal_basis(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors normal to the unit axis ``t`` and to each other."""
    e1 = _cross(t, (1.0, 0.0, 0.0) if abs(t[0]) < 0.9 else (0.0, 0.0, 1.0))
    e1 /= np.linalg.norm(e1)
    return e1, _cross(t, e1)


def fit_cylinder_ls(
    points: np.ndarray, radius: float, axis0: np.ndarray, iterations: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Axis (point, unit direction) of a cylinder of known radius through surface points.

    Gauss–Newton over a point moved in the plane normal to the axis and a direction tilted toward two
    normal directions; the residual is the distance to the axis minus the known radius.
    """
    t = axis0 / np.linalg.norm(axis0)
    q = points.mean(axis=0)
    for _ in range(iterations):
        e1, e2 = _normal_basis(t)
        w = points - q
        s = w @ t
        perp = w - s[:, None] * t
        rho = np.maximum(np.linalg.norm(perp, axis=1), 1e-9)
        nrm = perp / rho[:, None]
        res = rho - radius
        # derivatives of rho w.r.t. q moves (e1, e2) and t tilts (toward e1, e2, scaled by s)
        n1, n2 = -(nrm @ e1), -(nrm @ e2)
        J = np.stack([n1, n2, n1 * s, n2 * s], -1)
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        q = q + step[0] * e1 + step[1] * e2
        t = t + step[2] * e1 + step[3] * e2
        t /= np.linalg.norm(t)
        if np.linalg.norm(step) < 1e-8:
            break
    return q, t


def _piece_window(camera, q: np.ndarray, t: np.ndarray, radius: float, s0: float, s1: float) -> np.ndarray:
    """Pixels whose rays can meet the cylinder piece between axial positions s0 and s1 (a superset).

    The piece lies in the box [s0, s1] × [-r, r]² of the axis frame; with the box in front of the camera
    its image lies inside the bounding rectangle of its eight projected corners (one pixel of margin).
    Any other pixel's ray misses the piece, so leaving it out cannot change the bound.
    """
    shape = camera.shape
    e1, e2 = _normal_basis(t)
    corners = np.array([q + a * t + b * radius * e1 + c * radius * e2
                        for a in (s0, s1) for b in (-1.0, 1.0) for c in (-1.0, 1.0)])
    uv, z = camera.project(corners)
    window = np.zeros(shape, bool)
    if not np.all(z > 1e-6):
        window[:] = True  # the piece reaches behind the camera: no bounding rectangle
        return window
    c0, r0 = np.floor(uv.min(axis=0) - 1.5).astype(int)
    c1, r1 = np.ceil(uv.max(axis=0) + 1.5).astype(int)
    window[max(r0, 0) : max(min(r1, shape[0]), 0), max(c0, 0) : max(min(c1, shape[1]), 0)] = True
    return window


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
    best = np.inf
    for v, m in zip(views, rod_masks, strict=True):
        origin, dirs = v.camera.rays()
        sel = ~m & _piece_window(v.camera, q, t, radius, lower, lower + window_mm)
        d = dirs[sel]
        obs = v.depth[sel].astype(float)
        w = origin - q
        du, wu = d @ t, w @ t
        dp = d - du[:, None] * t
        wp = w - wu * t
        a = np.einsum("ij,ij->i", dp, dp)
        b = dp @ wp
        c = wp @ wp - radius * radius
        disc = b * b - a * c
        ok = (disc > 0) & (a > 1e-12)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        a_safe = np.where(ok, a, 1.0)
        t1, t2 = (-b - sq) / a_safe, (-b + sq) / a_safe
        free = ok & (t1 > 0) & ((obs <= 0) | (t1 < obs - 0.05))
        te = np.where(obs > 0, np.minimum(t2, obs), t2)
        s_in = np.minimum(wu + t1 * du, wu + te * du)
        cand = s_in[free & (s_in > lower) & (s_in < lower + window_mm)]
        if len(cand):
            best = min(best, float(cand.min()))
    return best


class GeometryEstimator:
    """Estimated g = [x, z, d, θx, θz] relative to the hole from an :class:`Observation`."""

    def __init__(self, task: TaskSpec | None = None, **options) -> None:
        self.task = task or TaskSpec()
        self.config = build_options(EstimatorConfig, "estimator 'geometry'", options)

    def _face_square_centre(self, holder: np.ndarray, p0: np.ndarray, n: np.ndarray, F: np.ndarray):
        """In-plane centre of the holder's entry face from its extreme points, if the whole face is seen."""
        face = holder[np.abs((holder - p0) @ n) < self.config.plane_band_mm]
        if len(face) < 20:
            return None
        uv = (face - p0) @ F[:, [0, 2]]
        lo, hi = uv.min(axis=0), uv.max(axis=0)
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
        masks = [
            {HOLDER: _main_components(v.labels == HOLDER, 0.5), ROD: _main_components(v.labels == ROD, 0.2)}
            for v in views
        ]
        holder = np.concatenate([_points(v, m[HOLDER]) for v, m in zip(views, masks, strict=True)])
        rod = np.concatenate([_points(v, m[ROD]) for v, m in zip(views, masks, strict=True)])
        counts = {"rod": len(rod), "holder": len(holder)}
        if len(holder) < 3:
            return _invalid("holder not visible", **counts)
        if len(rod) < cfg.min_rod_points:
            return _invalid("too few rod pixels", **counts)
        # --- entry-face plane: the densest slab of holder points across the (nominal) axis seeds the fit
        band = cfg.plane_band_mm
        edges = np.arange(holder[:, 1].min(), holder[:, 1].max() + 2 * band, band)
        hist, _ = np.histogram(holder[:, 1], edges)
        k = int(np.argmax(hist))
        y0 = float(np.median(holder[(holder[:, 1] >= edges[k]) & (holder[:, 1] < edges[k + 1]), 1]))
        face = holder[np.abs(holder[:, 1] - y0) < 2.0 * band]
        if len(face) < 3:
            return _invalid("holder face not visible", **counts)
        p0, n = fit_plane(face)
        for _ in range(2):
            inl = holder[np.abs((holder - p0) @ n) < band]
            if len(inl) >= 3:
                p0, n = fit_plane(inl)
        if n[1] < 0:
            n = -n
        # --- hole: components seen behind the face plane (inside the bore); others are mislabels
        hole = []
        for v, m in zip(views, masks, strict=True):
            keep = np.zeros(v.labels.shape, bool)
            lab, nc = ndimage.label(v.labels == HOLE)
            for c in range(1, nc + 1):
                comp = (lab == c) & (v.depth > 0)
                pts = _points(v, comp)
                if len(pts) and np.median((pts - p0) @ n) > cfg.hole_behind_mm:
                    keep |= comp
                    hole.append(pts)
            m[HOLE] = keep
        hole_all = np.concatenate(hole) if hole else np.zeros((0, 3))
        counts["hole"] = len(hole_all)
        # --- entry circle from hole/holder boundary midpoints; else the centre of the holder's face
        # square (the hole is centred in it); else the centroid of the visible opening
        F = frame_from_tangent(n)  # columns: hole-frame x, y (= n), z in the world
        mids = []
        for v, m in zip(views, masks, strict=True):
            lab = np.where(m[HOLE], HOLE, np.where(m[HOLDER], HOLDER, 0))
            a, b = _edge_pairs(lab)
            if len(a):
                mids.append(0.5 * (_ray_plane(v, a, p0, n) + _ray_plane(v, b, p0, n)))
        mids = np.concatenate(mids) if mids else np.zeros((0, 3))
        counts["edge"] = len(mids)
        square = self._face_square_centre(holder, p0, n, F)
        circle = None
        if len(mids) >= cfg.min_edge_points:
            circle = fit_circle_known_radius((mids - p0) @ F[:, [0, 2]], r_hole)
            if square is not None and np.linalg.norm(circle - square) > cfg.square_agreement_mm:
                circle = None  # a sliver of the opening: the fit is not constrained, trust the face
        if circle is not None:
            cuv, source = circle, "entry circle"
        elif square is not None:
            cuv, source = square, "holder face"
        elif len(hole_all):
            opening = np.concatenate(
                [_ray_plane(v, np.argwhere(m[HOLE]), p0, n) for v, m in zip(views, masks, strict=True)]
            )
            cuv, source = ((opening - p0) @ F[:, [0, 2]]).mean(axis=0), "opening centroid"
        else:
            return _invalid("neither the hole nor the whole holder face is visible", **counts)
        centre = p0 + F[:, 0] * cuv[0] + F[:, 2] * cuv[1]
        # --- rod: principal axis, distal cylinder fit, endpoint (points on or behind the entry-face
        # plane are mislabelled holder/hole surface, never visible rod, and are left out)
        rod = rod[(rod - centre) @ n < -0.2]
        if len(rod) < cfg.min_rod_points:
            return _invalid("too few rod points in front of the holder", **counts)
        rc = rod.mean(axis=0)
        _, _, vt = np.linalg.svd(rod - rc, full_matrices=False)
        t = vt[0] if vt[0] @ n > 0 else -vt[0]
        q, tt = rc, t
        inl = np.ones(len(rod), bool)
        for it in range(3):
            s = (rod - q) @ tt
            res = np.abs(np.linalg.norm((rod - q) - np.outer(s, tt), axis=1) - r_rod)
            if it > 0:
                inl = res <= max(0.25 * r_rod, 3.0 * 1.4826 * float(np.median(res)))
            else:
                inl = res <= max(2.0 * r_rod, 3.0 * 1.4826 * float(np.median(res)))
            if inl.sum() < cfg.min_rod_points:
                return _invalid("rod points do not form a cylinder", **counts)
            sel = inl & (s >= s[inl].max() - cfg.fit_length_mm)
            if sel.sum() < cfg.min_rod_points:
                break
            q, tt = fit_cylinder(rod[sel], r_rod, tt, cfg.iterations)
            if tt @ n < 0:
                tt = -tt
        s = (rod - q) @ tt
        res = np.abs(np.linalg.norm((rod - q) - np.outer(s, tt), axis=1) - r_rod)
        inl = res <= max(0.25 * r_rod, 3.0 * 1.4826 * float(np.median(res)))
        lower = float(s[inl].max())
        rod_masks = [m[ROD] for m in masks]
        upper = tip_upper_bound(views, rod_masks, q, tt, r_rod, lower)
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
