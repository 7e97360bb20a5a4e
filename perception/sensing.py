"""Sensing profiles: named, seeded error sources between the exact renderer and the geometry estimator.

A profile is a list of error sources, each modelling one physical or algorithmic imperfection of a real
RGB-D + learned-segmentation pipeline, with parameter values taken from sensor datasheets or published
measurements (cited beside each value; none is tuned to a downstream result). :class:`SensedSegmenter`
wraps any registered segmenter (``noisy``, ``oracle``, a plugin) and applies the profile around it:

1. **before** the segmenter, on the rendered frame: mask geometry errors of the learned segmenter
   (:class:`MaskBoundaryError`, :class:`TrackingDrift`) on the label images, and the stereo depth
   sensor's errors (:class:`StereoDepthNoise`, :class:`DepthDropout`) on the depth images;
2. the wrapped segmenter (its own discrete failures — missed/added blobs, identity swaps, lost
   tracking — and its tracker), unchanged and on its own random stream;
3. **after** it, the calibration the estimator is given: :class:`CalibrationBias` replaces each view's
   camera by the *believed* camera, a fixed per-episode rigid perturbation of the pose that rendered
   the image.

Calibration equivalence: a camera truly at pose ``T_n·E`` whose calibration says ``T_n`` back-projects
a world point p to ``T_n E⁻¹ T_n⁻¹ p``; rendering at ``T_n`` and believing ``T_n·E⁻¹`` gives exactly the
same map. So the renderer keeps its nominal camera as the *true* one and the observation carries the
perturbed calibration; no renderer change is needed and the estimator code is unaware of it.

Profiles (:data:`PROFILES`): ``clean`` has no source — the wrapped segmenter's output is returned
untouched, bit for bit (today's behaviour, same seeds); ``realistic`` (the default of
``perception.sensing``) has every source below. Seeding: :meth:`SensedSegmenter.reset` passes the
episode seed to the wrapped segmenter unchanged and derives the profile's own stream from it with
``numpy.random.SeedSequence([seed, SENSING_STREAM])``: the profile never draws from the segmenter's
stream (how many draws the segmenter makes can still depend on the sensed labels), and everything is
reproducible from the episode seed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from scipy import ndimage

from rodforesight.core.errors import UserError

from .camera import SIDE_POSITION, SIDE_TARGET, WRIST_OFFSET_MM, WRIST_TARGET_MM, Camera
from .distance import window_sdf
from .observation import Frames, Observation, View
from .scene import HOLDER, ROD

SENSING_STREAM = 0x5E45  # second entropy word of the profile's random stream
N_CLASSES = 5
REFERENCE_RESOLUTION = 128  # pixel-valued parameters below are given at this image width


# ------------------------------------------------------------------------------------------- depth
@dataclass(frozen=True)
class StereoDepthNoise:
    """Active-stereo z-depth error: RMS growing with distance squared, then quantisation to the depth unit.

    Intel RealSense D400 Series datasheet (Intel doc. 337029, "Depth RMS error"; also the Intel white
    paper "Subpixel linearity improvement for Intel RealSense D400", Grunnet-Jepsen et al.):
    ``RMS (mm) = Z(mm)² · subpixel / (f(px) · baseline(mm))`` with the focal length of the depth imager
    at its native width, ``f = (X_res / 2) / tan(HFOV / 2)``, and a typical subpixel accuracy of 0.08 px.
    The per-pixel error is Gaussian with that RMS (the datasheet RMS is the spatial noise about a fitted
    plane), drawn independently per pixel and frame; the reported depth is then rounded to the stream's
    depth unit (``depth_unit_mm``; 0 disables the rounding). Pixels without a return (0) stay 0.
    """

    name: str
    baseline_mm: float
    hfov_deg: float
    native_width_px: int
    subpixel: float = 0.08
    depth_unit_mm: float = 0.0

    @property
    def focal_px(self) -> float:
        """Focal length of the depth imager at its native width (px)."""
        return 0.5 * self.native_width_px / math.tan(math.radians(0.5 * self.hfov_deg))

    def rms_mm(self, z_mm: np.ndarray | float) -> np.ndarray | float:
        """Datasheet RMS depth error (mm) at z-depth ``z_mm``."""
        return np.asarray(z_mm, dtype=float) ** 2 * self.subpixel / (self.focal_px * self.baseline_mm)

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy, quantised copy of a z-depth image (float32 mm; 0 = no return)."""
        depth = np.ascontiguousarray(depth)
        eps = rng.standard_normal(_count_returns(depth))
        gain = self.subpixel / (self.focal_px * self.baseline_mm)
        return _stereo_noise(depth, eps, gain, self.depth_unit_mm, self.depth_unit_mm or 1e-3)


@numba.njit(cache=True)
def _count_returns(depth):
    n = 0
    for z in depth.flat:
        n += z > 0
    return n


@numba.njit(cache=True)
def _stereo_noise(depth, eps, gain, unit, floor):
    """:meth:`StereoDepthNoise.apply` with its normal draws ``eps`` (one per return, raster order)."""
    out = np.empty(depth.shape, np.float32)
    flat = out.reshape(-1)
    k = 0
    for i, d in enumerate(depth.flat):
        z = np.float64(d)
        if z > 0:
            z = z + eps[k] * (z * z * gain)
            k += 1
            if unit > 0:
                z = np.rint(z / unit) * unit
            z = max(z, floor)
        flat[i] = z
    return out


# Side camera: a D435 (fixed, ~0.5 m from the hole: inside its 0.3-3 m optimal range). Datasheet:
# stereo baseline 50 mm, depth FOV 87° x 58° at 1280 x 720; default depth unit 1 mm (librealsense).
D435 = StereoDepthNoise("RealSense D435", baseline_mm=50.0, hfov_deg=87.0, native_width_px=1280,
                        depth_unit_mm=1.0)
# Wrist camera: a D405 (short range, 7-50 cm optimal). Datasheet: baseline 18 mm, depth FOV 87° x 58°
# at 1280 x 720; default depth unit 0.1 mm (librealsense).
D405 = StereoDepthNoise("RealSense D405", baseline_mm=18.0, hfov_deg=87.0, native_width_px=1280,
                        depth_unit_mm=0.1)


@dataclass(frozen=True)
class StereoWindowMixing:
    """Thin-object stereo: the block-matching window mixes the rod's disparity with what lies behind it.

    A local stereo matcher assigns each pixel the disparity that best matches a window of
    ``window_native_px`` × ``window_native_px`` pixels of the depth imager around it (Scharstein & Szeliski,
    "A taxonomy and evaluation of dense two-frame stereo correspondence algorithms", IJCV 47, 2002:
    window aggregation blurs disparity across discontinuities, "foreground fattening"). Where the window
    straddles the rod and the surface behind it, the reported depth is a mix of both ("flying" pixels at
    the silhouette); a rod only a few native pixels wide (4 mm at 0.5 m is 5.5 px on a D435) is mixed over
    its whole width and its depth is pulled toward the background, most where the background is far
    behind. Intel's tuning guide for the D400 series names both effects (Grunnet-Jepsen et al., "Tuning
    depth cameras for best performance", Intel white paper, 2019: edges of thin objects and depth
    "fattening"). Model: disparity (∝ 1/z) averaged with box weights over the window, mapped from the
    imager's native pixels to the rendered ones (``native_focal_px`` against the camera's focal length),
    over pixels with a return only; affine disparity (any plane) is left unchanged, so only
    discontinuities are touched. The D4 vision processor's aggregation window is not published. It is
    not part of ``realistic``: at a 7 px window the flying rod points break the estimator's fits on
    nearly half of the Stage 1 runs, which a real pipeline prevents with an edge filter that this
    model does not have (docs/perception.md gives the measurements); switch it on with
    ``perception.sensing_options.mixing``.
    """

    window_native_px: float
    native_focal_px: float

    def __post_init__(self) -> None:
        for name in ("window_native_px", "native_focal_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise UserError(f"sensing mixing.{name}={v!r} must be a positive finite number")

    def window_px(self, focal_px: float) -> float:
        """Window width in pixels of an image with focal length ``focal_px``."""
        return self.window_native_px * focal_px / self.native_focal_px

    def apply(self, depth: np.ndarray, focal_px: float) -> np.ndarray:
        """The z-depth image (float32 mm, 0 = no return) as the window-aggregating matcher reports it."""
        h = 0.5 * self.window_px(focal_px)
        k = int(math.ceil(h - 0.5)) if h > 0.5 else 0
        if k == 0:
            return depth
        taps = np.arange(-k, k + 1, dtype=float)
        weights = np.clip(np.minimum(taps + 0.5, h) - np.maximum(taps - 0.5, -h), 0.0, None)
        return _mix_disparity(np.ascontiguousarray(depth), weights)


@numba.njit(cache=True)
def _mix_disparity(depth, weights):
    """Box-weighted mean of 1/z over the returns in each pixel's window (separable weights)."""
    h, w = depth.shape
    k = (weights.shape[0] - 1) // 2
    out = np.zeros((h, w), np.float32)
    for r in range(h):
        for c in range(w):
            if depth[r, c] <= 0:
                continue
            num = 0.0
            den = 0.0
            for i in range(-k, k + 1):
                rr = r + i
                if rr < 0 or rr >= h:
                    continue
                wi = weights[i + k]
                for j in range(-k, k + 1):
                    cc = c + j
                    if cc < 0 or cc >= w:
                        continue
                    z = depth[rr, cc]
                    if z > 0:
                        wij = wi * weights[j + k]
                        num += wij / z
                        den += wij
            out[r, c] = den / num
    return out


@dataclass(frozen=True)
class DepthDropout:
    """Pixels without a depth return (holes in the stereo match), independently per pixel and frame.

    RealSense D400 datasheet: fill rate ≥ 99 % (textured target inside the operating range), i.e. up
    to 1 % of the pixels report no depth (0); ``prob`` is that fraction.
    """

    prob: float = 0.01

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Copy of ``depth`` with a random ``prob`` fraction of the pixels set to 0 (no return).

        Each pixel drops independently with ``prob``: the number of dropped pixels is binomial and,
        given it, the dropped set is uniform, which is how they are drawn (no per-pixel draw).
        """
        out = depth.copy()
        n = int(rng.binomial(out.size, self.prob))
        if n:
            out.reshape(-1)[rng.choice(out.size, n, replace=False, shuffle=False)] = 0.0
        return out


# ------------------------------------------------------------------------------------- calibration
def _rotvec(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (radians), Rodrigues' formula."""
    theta = float(np.linalg.norm(v))
    if theta < 1e-15:
        return np.eye(3)
    k = v / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


@dataclass(frozen=True)
class CalibrationBias:
    """Extrinsic calibration error: one rigid pose perturbation per camera, fixed for a whole episode.

    The wrist camera's pose comes from the robot kinematics and the hand-eye (eye-in-hand) calibration,
    the side camera's from an eye-to-hand calibration; each is off by a rigid transform Δ = (δR, δt)
    expressed in the camera frame. Per axis δt ~ N(0, ``translation_mm``²) and the rotation vector of
    δR ~ N(0, ``rotation_deg``²): with 0.4 mm and 0.1° the mean error norms are ≈ 0.64 mm and ≈ 0.16°,
    inside the range comparative hand-eye studies report for real cell set-ups (sub-millimetre to
    ~1 mm, ~0.1-0.3°; Ali et al., "Methods for simultaneous robot-world-hand-eye calibration: a
    comparative study", Sensors 19(12):2837, 2019; Enebuse et al., "Accuracy evaluation of hand-eye
    calibration techniques for vision-guided robots", PLOS ONE 17(10):e0273261, 2022 — UR5e).

    Those studies report the translation error of points in the calibrated working volume, where the
    calibration target stood: a calibration fitted to observations there trades rotation against
    translation so that the points it saw stay put. So δR turns the camera about its working point (the
    point it looks at, ``pivot_mm`` along its optical axis) and δt is the error there; with the pivot at
    the camera centre (``pivot_mm`` 0) a 0.1° rotation alone would move the hole 0.86 mm for the side camera
    at 491 mm, on top of δt.
    """

    translation_mm: float = 0.4
    rotation_deg: float = 0.1
    pivot: bool = True

    def sample(self, rng: np.random.Generator, pivot_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """One episode's (δR, δt) of one camera, δR turning about the point ``pivot_mm`` along its axis."""
        dt = rng.normal(0.0, self.translation_mm, 3)
        dR = _rotvec(np.radians(rng.normal(0.0, self.rotation_deg, 3)))
        if self.pivot and pivot_mm:
            c = np.array([0.0, 0.0, float(pivot_mm)])
            dt = dt + c - dR @ c
        return dR, dt

    @staticmethod
    def believed(camera: Camera, bias: tuple[np.ndarray, np.ndarray]) -> Camera:
        """The camera the estimator is told about: pose ∘ Δ (position + R δt, R δR), same intrinsics."""
        dR, dt = bias
        R = camera.rotation
        return Camera(camera.name, camera.intrinsics, camera.position + R @ dt, R @ dR)


# --------------------------------------------------------------------------------------- masks
def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Signed distance (px) of pixel centres to the mask boundary: < 0 inside (≤ -0.5), > 0 outside.

    The boundary is taken half-way between an inside and an outside pixel centre; an empty mask is
    +inf everywhere.
    """
    if not mask.any():
        return np.full(mask.shape, np.inf)
    if mask.all():
        return np.full(mask.shape, -np.inf)
    outside = ndimage.distance_transform_edt(~mask) - 0.5
    inside = ndimage.distance_transform_edt(mask) - 0.5
    return np.where(mask, -inside, outside)


@numba.njit(cache=True)
def _class_boxes(labels):
    """Pixel count and bounding box ``[r0, r1) x [c0, c1)`` of every class (one pass)."""
    h, w = labels.shape
    count = np.zeros(N_CLASSES, np.int64)
    box = np.empty((N_CLASSES, 4), np.int64)
    box[:, 0] = h
    box[:, 1] = 0
    box[:, 2] = w
    box[:, 3] = 0
    for r in range(h):
        for c in range(w):
            k = labels[r, c]
            if k <= 0 or k >= N_CLASSES:
                continue
            count[k] += 1
            if r < box[k, 0]:
                box[k, 0] = r
            box[k, 1] = r + 1
            if c < box[k, 2]:
                box[k, 2] = c
            if c + 1 > box[k, 3]:
                box[k, 3] = c + 1
    return count, box


@numba.njit(cache=True)
def _stencil(n, lo, hi, s, w0):
    """Rows (or columns) ``lo..hi-1`` of ``scipy.ndimage.shift(order=1, mode="nearest")`` by ``s``:
    first and second tap (clamped to ``[0, n)``, relative to ``w0``) and their weights, as scipy
    computes them."""
    m = hi - lo
    i0 = np.empty(m, np.int64)
    i1 = np.empty(m, np.int64)
    a = np.empty(m)
    b = np.empty(m)
    for u in range(m):
        x = (lo + u) - s
        fx = math.floor(x)
        a[u] = 1.0 - (x - fx)
        b[u] = 1.0 - a[u]
        i = int(fx)
        i0[u] = min(max(i, 0), n - 1) - w0
        i1[u] = min(max(i + 1, 0), n - 1) - w0
    return i0, i1, a, b


@numba.njit(cache=True)
def _displace(labels, count, box, reach_px, shift, shifted, obuf, obase, obox, oconst):
    """:func:`displace_boundaries` on one image, every class only where it can act (compiled).

    Class k's exact signed distance is computed (:func:`~perception.distance.window_sdf`) on its
    bounding box grown by ``reach_px[k]`` plus twice the stencil reach of its shift, and it is scored
    on the box grown by ``reach_px[k]`` plus one stencil reach: farther, every tap of its bilinear
    stencil is more than ``reach_px[k]`` px outside the mask, so its score exceeds
    ``reach_px[k] - 0.5 - max|offset_k| > 0`` and it cannot take the pixel. The shift is the bilinear
    stencil of ``scipy.ndimage.shift(order=1, mode="nearest")`` on the signed distance (same taps,
    weights and order of operations). Classes are scored in increasing order against a running best,
    as in the full computation; a pixel no class reaches is background. Offsets: class k's values on
    the window ``obox[k]`` (row-major from ``obuf[obase[k]]``; it must hold the scored box), or
    ``oconst[k]`` where that window is empty.
    """
    h, w = labels.shape
    full = h * w
    big = 4.0 * max(h, w)
    best = np.zeros((h, w))
    out = np.zeros_like(labels)
    mask = np.empty((h, w), np.bool_)
    for k in range(1, N_CLASSES):
        if count[k] == 0:
            continue
        st = int(math.ceil(max(abs(shift[k, 0]), abs(shift[k, 1])))) + 1 if shifted[k] else 0
        e = reach_px[k] + st
        if count[k] == full:
            e = max(h, w)
        r0, r1 = max(0, box[k, 0] - e), min(h, box[k, 1] + e)
        c0, c1 = max(0, box[k, 2] - e), min(w, box[k, 3] + e)
        w0, w1 = max(0, r0 - st), min(h, r1 + st)
        v0, v1 = max(0, c0 - st), min(w, c1 + st)
        if count[k] == full:
            sdf = np.full((h, w), -big if shifted[k] else -np.inf)
        else:
            for r in range(w0, w1):
                for c in range(v0, v1):
                    mask[r, c] = labels[r, c] == k
            sdf = window_sdf(mask, w0, w1, v0, v1)
        const = obox[k, 1] <= obox[k, 0]
        ob, orow, ocol, ow = obase[k], obox[k, 0], obox[k, 2], obox[k, 3] - obox[k, 2]
        if shifted[k]:
            ri0, ri1, ra, rb = _stencil(h, r0, r1, shift[k, 0], w0)
            ci0, ci1, ca, cb = _stencil(w, c0, c1, shift[k, 1], v0)
        for r in range(r0, r1):
            for c in range(c0, c1):
                if shifted[k]:
                    u = r - r0
                    q = c - c0
                    v = 0.0
                    v += sdf[ri0[u], ci0[q]] * ra[u] * ca[q]
                    v += sdf[ri0[u], ci1[q]] * ra[u] * cb[q]
                    v += sdf[ri1[u], ci0[q]] * rb[u] * ca[q]
                    v += sdf[ri1[u], ci1[q]] * rb[u] * cb[q]
                else:
                    v = sdf[r - w0, c - v0]
                o = oconst[k] if const else obuf[ob + (r - orow) * ow + (c - ocol)]
                score = v - o
                if score < best[r, c]:
                    best[r, c] = score
                    out[r, c] = k
    return out


def _reach(m: float, shape: tuple[int, int]) -> int:
    """Smallest whole number of px beyond which a class with offsets bounded by ``m`` cannot take a
    pixel (its signed distance there exceeds ``reach - 0.5 > m``); the image size if ``m`` is not finite."""
    return int(math.floor(m + 0.5 + 1e-9)) + 1 if np.isfinite(m) else sum(shape)


def _shift_table(shifts: dict[int, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """Shifts as a (class, 2) array and the classes actually shifted (a zero shift is no shift)."""
    table = np.zeros((N_CLASSES, 2))
    for k, s in (shifts or {}).items():
        if 0 < k < N_CLASSES and s is not None:
            table[k] = s
    return table, np.any(table != 0, axis=1)


def displace_boundaries(
    labels: np.ndarray, offsets: dict[int, Any], shifts: dict[int, np.ndarray] | None = None
) -> np.ndarray:
    """Labels with each class's boundary moved outward by ``offsets[k]`` px (scalar or field) and its
    mask translated by ``shifts[k]`` = (rows, cols) px (sub-pixel, bilinear on the signed distance).

    A pixel takes the class whose displaced signed distance is smallest, if negative, else background;
    zero offsets and shifts return the labels unchanged. Each class is computed only near its
    bounding box, where it can act (:func:`_displace`), with the result of the whole-image computation.
    """
    labels = np.ascontiguousarray(labels)
    h, w = labels.shape
    count, box = _class_boxes(labels)
    table, shifted = _shift_table(shifts)
    oconst = np.zeros(N_CLASSES)
    obox = np.zeros((N_CLASSES, 4), np.int64)
    obase = np.zeros(N_CLASSES, np.int64)
    reach = np.full(N_CLASSES, _reach(0.0, labels.shape), np.int64)
    parts = []
    for k, v in offsets.items():
        if not 0 < k < N_CLASSES:
            continue
        if np.ndim(v) == 0:
            oconst[k] = float(v)
        else:
            obox[k] = (0, h, 0, w)
            obase[k] = len(parts) * h * w
            v = np.broadcast_to(np.asarray(v, dtype=np.float64), (h, w))
            parts.append(v.reshape(-1))
        reach[k] = _reach(float(np.max(np.abs(v))), labels.shape)
    obuf = np.concatenate(parts) if parts else np.zeros(0)
    return _displace(labels, count, box, reach, table, shifted, obuf, obase, obox, oconst)


@dataclass(frozen=True)
class _FieldBasis:
    """Gaussian kernel from a coarse node grid to the ``n`` pixels of one image axis (see
    :func:`_field_basis`): ``k`` (pixels x nodes, rows of unit norm) and its transpose ``kt``, per pixel
    the node range ``[lo, hi)`` with non-zero weight, per node the pixel range ``[plo, phi)``."""

    k: np.ndarray
    kt: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    plo: np.ndarray
    phi: np.ndarray


@functools.lru_cache(maxsize=64)
def _field_basis(n: int, corr: float) -> _FieldBasis:
    """The kernel of :class:`MaskBoundaryError` along an axis of ``n`` pixels (cached, read-only).

    Nodes every ``corr`` px or closer (a quarter pixel at the finest), from ``4 corr`` before the first
    pixel to ``4 corr`` after the last; the weight of node u at pixel x is ``exp(-(x - u)² / (2 corr²))``,
    cut beyond ``4 corr`` like ``ndimage.gaussian_filter``, each pixel's weights scaled to unit norm.
    """
    span = n - 1 + 8.0 * corr
    step = span / math.ceil(span / max(corr, 0.25))
    nodes = -4.0 * corr + step * np.arange(int(round(span / step)) + 1)
    d = np.arange(n)[:, None] - nodes[None, :]
    k = np.where(np.abs(d) <= 4.0 * corr, np.exp(-0.5 * (d / corr) ** 2), 0.0)
    k /= np.sqrt(np.sum(k * k, axis=1, keepdims=True))
    nz = k > 0
    lo = np.argmax(nz, axis=1)
    hi = k.shape[1] - np.argmax(nz[:, ::-1], axis=1)
    plo = np.argmax(nz, axis=0)
    phi = np.where(nz.any(axis=0), n - np.argmax(nz[::-1], axis=0), plo)
    basis = _FieldBasis(k, np.ascontiguousarray(k.T), lo, hi, plo, phi)
    for a in vars(basis).values():
        a.flags.writeable = False
    return basis


@numba.njit(cache=True)
def _field(a, ky, ylo, yhi, kxt, xplo, xphi, r0, r1, c0, c1, i0, j0, out):
    """``out += Ky[r0:r1] · a · Kx[c0:c1]ᵀ`` with ``a`` the node noise from node (i0, j0) (banded)."""
    ni, nj = a.shape
    wc = c1 - c0
    t = np.zeros((ni, wc))
    for i in range(ni):
        for j in range(nj):
            aij = a[i, j]
            jj = j0 + j
            for c in range(max(xplo[jj], c0), min(xphi[jj], c1)):
                t[i, c - c0] += aij * kxt[jj, c]
    for r in range(r1 - r0):
        for ii in range(ylo[r0 + r], yhi[r0 + r]):
            wgt = ky[r0 + r, ii]
            for c in range(wc):
                out[r, c] += wgt * t[ii - i0, c]


@numba.njit(cache=True)
def _field_layout(labels, shift, shifted, margin, ylo, yhi, xlo, xhi):
    """Class counts and boxes, and each present class's field window ``[r0, r1) x [c0, c1)`` (its box
    grown by ``margin`` plus its stencil reach), node window ``[i0, i1) x [j0, j1)`` and offset into
    one block of node noise; the last value is the block's size."""
    h, w = labels.shape
    count, box = _class_boxes(labels)
    win = np.zeros((N_CLASSES, 4), np.int64)
    nodes = np.zeros((N_CLASSES, 4), np.int64)
    base = np.zeros(N_CLASSES, np.int64)
    total = 0
    for k in range(1, N_CLASSES):
        if count[k] == 0:
            continue
        e = margin
        if shifted[k]:
            e += int(math.ceil(max(abs(shift[k, 0]), abs(shift[k, 1])))) + 1
        win[k, 0], win[k, 1] = max(0, box[k, 0] - e), min(h, box[k, 1] + e)
        win[k, 2], win[k, 3] = max(0, box[k, 2] - e), min(w, box[k, 3] + e)
        nodes[k, 0], nodes[k, 1] = ylo[win[k, 0]], yhi[win[k, 1] - 1]
        nodes[k, 2], nodes[k, 3] = xlo[win[k, 2]], xhi[win[k, 3] - 1]
        base[k] = total
        total += (nodes[k, 1] - nodes[k, 0]) * (nodes[k, 3] - nodes[k, 2])
    return count, box, win, nodes, base, total


@numba.njit(cache=True)
def _sense_labels(labels, count, box, shift, shifted, noise, win, nodes, base, sigma, cap, ky, ylo, yhi, kxt, xplo,
                  xphi):
    """Each present class's field on its window (``sigma`` times the unit field, clipped to ``±cap``),
    then :func:`_displace` with each class's reach from its own field bound."""
    h, w = labels.shape
    obase = np.zeros(N_CLASSES, np.int64)
    reach = np.full(N_CLASSES, h + w, np.int64)
    total = 0
    for k in range(1, N_CLASSES):
        obase[k] = total
        total += (win[k, 1] - win[k, 0]) * (win[k, 3] - win[k, 2])
    obuf = np.zeros(total)
    for k in range(1, N_CLASSES):
        if count[k] == 0:
            continue
        r0, r1, c0, c1 = win[k, 0], win[k, 1], win[k, 2], win[k, 3]
        ni, nj = nodes[k, 1] - nodes[k, 0], nodes[k, 3] - nodes[k, 2]
        f = obuf[obase[k] : obase[k] + (r1 - r0) * (c1 - c0)].reshape((r1 - r0, c1 - c0))
        a = noise[base[k] : base[k] + ni * nj].reshape((ni, nj))
        _field(a, ky, ylo, yhi, kxt, xplo, xphi, r0, r1, c0, c1, nodes[k, 0], nodes[k, 2], f)
        m = 0.0
        for r in range(r1 - r0):
            for c in range(c1 - c0):
                v = min(max(sigma * f[r, c], -cap), cap)
                f[r, c] = v
                m = max(m, abs(v))
        reach[k] = int(math.floor(m + 0.5 + 1e-9)) + 1
    return _displace(labels, count, box, reach, shift, shifted, obuf, obase, win, np.zeros(N_CLASSES))


@dataclass(frozen=True)
class MaskBoundaryError:
    """Per-frame boundary error of a learned segmenter: a smooth random displacement field per class.

    Each object's boundary is moved outward (grow) or inward (shrink) by a zero-mean Gaussian random
    field of standard deviation ``sigma_px`` and spatial correlation ``corr_px`` (Gaussian kernel), both
    given at a 128 px image and scaled with the image width. 1 px at 128 px is the boundary accuracy of
    current promptable segmenters on small objects: Boundary IoU (Cheng et al., CVPR 2021) scores
    boundaries within d = 2 % of the image diagonal (3.6 px at 128 px) because errors of that order are
    the norm, and SAM's masks are reported coarse at thin structures (HQ-SAM, Ke et al., NeurIPS 2023).

    Synthesis: Gaussian-filtered white noise, with the white noise on a node grid no coarser than the
    correlation length, ``F = Ky · A · Kxᵀ`` (A standard normal on the nodes, K of :func:`_field_basis`).
    Its covariance is the lattice sum of Gaussian products, equal to the continuous one,
    ``σ² exp(-d² / (4 corr²))``, up to a relative ``2 exp(-π²) ≈ 2·10⁻⁴`` per axis (Poisson summation),
    and the unit-norm kernel rows make the marginal standard deviation exactly ``σ`` at every pixel.
    A field can be drawn on a window only: it is the same field restricted there (same nodes, same law).
    """

    sigma_px: float = 1.0
    corr_px: float = 3.0

    def scaled(self, width: int) -> tuple[float, float]:
        """(σ, correlation) in px at an image ``width`` px wide."""
        scale = width / REFERENCE_RESOLUTION
        return self.sigma_px * scale, max(self.corr_px * scale, 1e-6)

    def bases(self, shape: tuple[int, int]) -> tuple[_FieldBasis, _FieldBasis]:
        """The row and column kernels of an image of ``shape`` (cached)."""
        corr = self.scaled(shape[1])[1]
        return _field_basis(shape[0], corr), _field_basis(shape[1], corr)

    def window(
        self, shape: tuple[int, int], rng: np.random.Generator, r0: int, r1: int, c0: int, c1: int
    ) -> np.ndarray:
        """One class's field (px) on the pixel window ``[r0, r1) x [c0, c1)`` of an image of ``shape``."""
        by, bx = self.bases(shape)
        i0, i1, j0, j1 = by.lo[r0], by.hi[r1 - 1], bx.lo[c0], bx.hi[c1 - 1]
        out = np.zeros((r1 - r0, c1 - c0))
        a = rng.standard_normal((i1 - i0, j1 - j0))
        _field(a, by.k, by.lo, by.hi, bx.kt, bx.plo, bx.phi, r0, r1, c0, c1, i0, j0, out)
        return self.scaled(shape[1])[0] * out

    def fields(
        self, shape: tuple[int, int], rng: np.random.Generator, classes: Any = None
    ) -> dict[int, np.ndarray]:
        """One displacement field (px) per class for an image of ``shape`` (``classes``: default all)."""
        wanted = range(1, N_CLASSES) if classes is None else sorted(set(classes) - {0})
        return {k: self.window(shape, rng, 0, shape[0], 0, shape[1]) for k in wanted}


@dataclass
class TrackingDrift:
    """Temporally correlated offset of each tracked object's mask (video-segmentation memory drift).

    Per view and class, an image-plane offset (rows, cols) px follows a stationary AR(1) process
    ``x_t = ρ x_{t-1} + sqrt(1 - ρ²) σ ε_t`` (ε standard normal; x_0 drawn from the stationary law), so
    its standard deviation is ``sigma_px`` (at 128 px, scaled with the image width) and its lag-k
    autocorrelation ρ^k. Memory-based trackers (XMem, Cheng & Schwing, ECCV 2022) propagate each
    frame's mask into the next, so their errors persist over frames instead of averaging out; we take
    the drift at half the per-frame boundary error with a correlation time of 10 frames (0.5 s at the
    50 ms control period, ρ = 0.9). The state restarts from the stationary law after lost tracking
    (the tracker re-initialises). Observed only every k frames, the offset advances by the k-step law
    ``x = ρ^k x' + sqrt(1 - ρ^{2k}) σ ε`` (exact for the AR(1) process).
    """

    sigma_px: float = 0.5
    rho: float = 0.9
    state: dict = field(default_factory=dict)

    def reset(self) -> None:
        """Forget the offsets (drawn afresh from the stationary law at the next step)."""
        self.state = {}

    def step(self, view: str, width: int, rng: np.random.Generator, frames: int = 1) -> dict[int, np.ndarray]:
        """Advance by ``frames`` frames (since this view's last step) and return its per-class offsets
        (rows, cols) px."""
        if not (isinstance(frames, int | np.integer) and frames >= 1):
            raise UserError(f"frames={frames!r} must be an integer >= 1")
        s = self.sigma_px * width / REFERENCE_RESOLUTION
        prev = self.state.get(view)
        eps = rng.standard_normal((N_CLASSES, 2))
        if prev is None:
            x = s * eps
        elif frames == 1:
            x = self.rho * prev + math.sqrt(1.0 - self.rho**2) * s * eps
        else:
            rk = self.rho ** int(frames)
            x = rk * prev + math.sqrt(1.0 - rk * rk) * s * eps
        self.state[view] = x
        return {k: x[k] for k in range(1, N_CLASSES)}


# --------------------------------------------------------------------------------- rod surface
@dataclass(frozen=True)
class RodSurfaceDepthError:
    """Depth error on the rod's own surface: smooth in the image and fixed for the episode.

    The datasheet RMS (:class:`StereoDepthNoise`) is measured on a flat, textured, diffuse wall. A
    machined metal or polymer rod is none of these: it is a narrow cylinder, specular for metals, with
    little texture of its own. A stereo matcher fills such a surface from its window and its smoothness
    prior, so its error is spatially correlated along the rod rather than white, and, for a static scene,
    the same from frame to frame (Intel separates the D400's spatial noise, about a plane fit, from its much
    smaller temporal noise: "Intel RealSense camera depth testing methodology", Intel white paper, 2018;
    the wrist D405 has no IR projector, so it matches only the scene's own texture). Model: per view, one
    zero-mean Gaussian field over the image per episode (standard deviation ``sigma_mm``, correlation
    ``corr_px`` at 128 px, scaled with the width; the kernel of :class:`MaskBoundaryError`), added to the
    depth of the pixels where the rod is rendered; as the rod moves it meets other parts of the field.
    No source measures this for a rod of this size. It is not part of ``realistic``: at magnitudes that
    move the hand-off tilt it inflates the radial error past the paper's and breaks the estimator's
    face-plane seed on some cases (docs/perception.md gives the measurements); switch it on with
    ``perception.sensing_options.rod_surface``.
    """

    sigma_mm: float = 0.0
    corr_px: float = 12.0
    holder: float = 0.0  # the field's weight on the holder's machined face (0: the rod only)

    def __post_init__(self) -> None:
        for name, lo in (("sigma_mm", 0.0), ("corr_px", 1e-6), ("holder", 0.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < lo:
                raise UserError(f"sensing rod_surface.{name}={v!r} must be a finite number >= {lo}")

    def field(self, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
        """One episode's error field (mm) over an image of ``shape``."""
        corr = max(self.corr_px * shape[1] / REFERENCE_RESOLUTION, 1e-6)
        by, bx = _field_basis(shape[0], corr), _field_basis(shape[1], corr)
        a = rng.standard_normal((by.k.shape[1], bx.k.shape[1]))
        return self.sigma_mm * (by.k @ a @ bx.k.T)

    def apply(self, depth: np.ndarray, labels: np.ndarray, field: np.ndarray) -> np.ndarray:
        """``depth`` with ``field`` added where the rod (and, weighted, the holder) is rendered (float32 mm)."""
        out = np.array(depth, dtype=np.float32, copy=True)
        on = (labels == ROD) & (out > 0)
        out[on] = np.maximum(out[on] + field[on].astype(np.float32), np.float32(1e-3))
        if self.holder > 0:
            on = (labels == HOLDER) & (out > 0)
            out[on] = np.maximum(out[on] + self.holder * field[on].astype(np.float32), np.float32(1e-3))
        return out


# ------------------------------------------------------------------------------------- profiles
@dataclass(frozen=True)
class SensingProfile:
    """A named set of error sources (``None``: that source is off)."""

    name: str
    depth: dict[str, StereoDepthNoise] | None = None  # per view name
    mixing: dict[str, StereoWindowMixing] | None = None  # per view name
    rod_surface: dict[str, RodSurfaceDepthError] | None = None  # per view name
    dropout: DepthDropout | None = None
    calibration: CalibrationBias | None = None
    boundary: MaskBoundaryError | None = None
    drift: TrackingDrift | None = None

    @property
    def sources(self) -> list[str]:
        """Names of the active error sources."""
        return [n for n in SOURCES if getattr(self, n) is not None]


# Distance from each camera to the point it looks at (its calibrated working point), mm.
WORKING_DISTANCE_MM = {
    "side": float(np.linalg.norm(np.subtract(SIDE_TARGET, SIDE_POSITION))),
    "wrist": float(np.linalg.norm(np.subtract(WRIST_TARGET_MM, WRIST_OFFSET_MM))),
}
SOURCES = ("depth", "mixing", "rod_surface", "dropout", "calibration", "boundary", "drift")
PER_VIEW = ("depth", "mixing", "rod_surface")
VIEWS = ("side", "wrist")
# Block-matching window of the D400 depth imagers (native px): calibrated, see StereoWindowMixing.
WINDOW_NATIVE_PX = 7.0


def _realistic() -> SensingProfile:
    return SensingProfile(
        "realistic",
        depth={"side": D435, "wrist": D405},
        dropout=DepthDropout(),
        calibration=CalibrationBias(),
        boundary=MaskBoundaryError(),
        drift=TrackingDrift(),
    )


PROFILES = {"clean": lambda: SensingProfile("clean"), "realistic": _realistic}


def _mixing() -> dict[str, StereoWindowMixing]:
    return {v: StereoWindowMixing(WINDOW_NATIVE_PX, m.focal_px) for v, m in (("side", D435), ("wrist", D405))}


def _rod_surface() -> dict[str, RodSurfaceDepthError]:
    return {v: RodSurfaceDepthError(sigma_mm=0.5, corr_px=16.0) for v in VIEWS}


#: sources a profile may lack that ``sensing_options`` can switch on (with these defaults)
OPTIONAL_SOURCES = {"mixing": _mixing, "rod_surface": _rod_surface}


def _replaced(owner: str, source: Any, options: Any) -> Any:
    """``source`` with ``options`` (a table of its fields) replaced; errors name the source and field."""
    if not isinstance(options, dict):
        raise UserError(f"{owner} must be a table of its parameters or false (off), not {options!r}")
    known = [f.name for f in dataclasses.fields(source) if f.init and f.name not in ("name", "state")]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise UserError(f"{owner}: parameter {unknown[0]!r} is unknown; allowed: {', '.join(known)}")
    for key, value in options.items():
        if isinstance(getattr(source, key), bool):
            if not isinstance(value, bool):
                raise UserError(f"{owner}.{key}={value!r} must be true or false")
        elif isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
            raise UserError(f"{owner}.{key}={value!r} must be a finite number >= 0")
    return dataclasses.replace(source, **options)


def make_profile(name: str, options: dict[str, Any] | None = None) -> SensingProfile:
    """A fresh profile by name, its sources' parameters overridden by ``options``.

    ``options`` maps a source name to a table of its parameters (for the per-view sources ``depth`` and
    ``mixing``, a table per view) or to ``false`` to switch the source off, e.g.
    ``{"calibration": {"rotation_deg": 0.3}, "mixing": {"side": {"window_native_px": 9}}, "drift": false}``;
    a source the profile lacks but :data:`OPTIONAL_SOURCES` offers is switched on by naming it (``{}``: its
    defaults).
    An unknown profile, source, view or parameter is a ValueError listing the allowed ones.
    """
    if name not in PROFILES:
        raise UserError(f"perception.sensing={name!r} is not a sensing profile; allowed: {', '.join(PROFILES)}")
    profile = PROFILES[name]()
    changes: dict[str, Any] = {}
    for source, value in (options or {}).items():
        owner = f"perception.sensing_options.{source}"
        if source not in SOURCES:
            raise UserError(f"{owner}: {source!r} is not an error source; allowed: {', '.join(SOURCES)}")
        current = getattr(profile, source)
        if value is False:
            changes[source] = None
            continue
        if current is None and source in OPTIONAL_SOURCES:
            current = OPTIONAL_SOURCES[source]()
        if current is None:
            raise UserError(f"{owner}: the {name!r} profile has no {source} source to set parameters of")
        if source in PER_VIEW:
            if not isinstance(value, dict):
                raise UserError(f"{owner} must be a table per view ({', '.join(VIEWS)}) or false (off)")
            bad = sorted(set(value) - set(current))
            if bad:
                raise UserError(f"{owner}: {bad[0]!r} is not a view; allowed: {', '.join(current)}")
            changes[source] = {v: _replaced(f"{owner}.{v}", s, value.get(v, {})) for v, s in current.items()}
        else:
            changes[source] = _replaced(owner, current, value)
    return dataclasses.replace(profile, **changes)


class SensedSegmenter:
    """Any segmenter wrapped in a sensing profile (see the module docstring for the order of stages).

    ``segmenter``: the wrapped segmenter object; ``profile``: a profile name or :class:`SensingProfile`.
    Unknown attributes (``stats``, ``config``, ...) are the wrapped segmenter's.
    """

    name = "sensed"

    def __init__(self, segmenter: Any, profile: str | SensingProfile = "realistic",
                 options: dict[str, Any] | None = None) -> None:
        self.segmenter = segmenter
        self.profile = make_profile(profile, options) if isinstance(profile, str) else profile
        self.bias: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.reset(None)

    def __getattr__(self, name: str) -> Any:
        if name == "segmenter":
            raise AttributeError(name)
        return getattr(self.segmenter, name)

    def reset(self, seed: int | None = None) -> None:
        """Reset the wrapped segmenter with ``seed``; derive and restart the profile's own stream."""
        self.segmenter.reset(seed)
        self.rng = np.random.default_rng(np.random.SeedSequence([0 if seed is None else int(seed), SENSING_STREAM]))
        p = self.profile
        self.bias = {}
        self._believed_cameras: dict[str, tuple[Camera, Camera]] = {}
        if p.calibration is not None:
            self.bias = {v: p.calibration.sample(self.rng, WORKING_DISTANCE_MM[v]) for v in VIEWS}
        if p.drift is not None:
            p.drift.reset()
        self._surface: dict[str, np.ndarray] = {}

    def _sensed_labels(self, name: str, labels: np.ndarray, elapsed: int) -> np.ndarray:
        """One view's labels through the boundary field and the tracking drift (compiled).

        Each present class's field is drawn only on the window where it can act: its bounding box
        grown by the reach (:func:`_reach`) of a field bounded by 6 σ plus the stencil reach of its
        shift. Excursions beyond 6 σ (probability below 10⁻⁸ per pixel) are clipped to it.
        """
        p, rng = self.profile, self.rng
        labels = np.ascontiguousarray(labels)
        h, w = labels.shape
        if p.drift is not None:
            p.drift.step(name, w, rng, elapsed)
            shift = p.drift.state[name]
        else:
            shift = np.zeros((N_CLASSES, 2))
        shifted = np.any(shift != 0, axis=1)
        if p.boundary is None:
            count, box = _class_boxes(labels)
            reach = np.full(N_CLASSES, _reach(0.0, (h, w)), np.int64)
            empty = np.zeros((N_CLASSES, 4), np.int64)
            return _displace(labels, count, box, reach, shift, shifted, np.zeros(0), np.zeros(N_CLASSES, np.int64),
                             empty, np.zeros(N_CLASSES))
        sigma = p.boundary.scaled(w)[0]
        by, bx = p.boundary.bases((h, w))
        cap = 6.0 * sigma
        count, box, win, nodes, base, total = _field_layout(
            labels, shift, shifted, _reach(cap, (h, w)), by.lo, by.hi, bx.lo, bx.hi
        )
        noise = rng.standard_normal(total)
        return _sense_labels(labels, count, box, shift, shifted, noise, win, nodes, base, sigma, cap, by.k, by.lo,
                             by.hi, bx.kt, bx.plo, bx.phi)

    def _corrupt_view(self, name: str, view: View, elapsed: int = 1) -> View:
        p, rng = self.profile, self.rng
        labels, depth = view.labels, view.depth
        if p.boundary is not None or p.drift is not None:
            labels = self._sensed_labels(name, labels, elapsed).astype(view.labels.dtype, copy=False)
        if p.rod_surface is not None and name in p.rod_surface and p.rod_surface[name].sigma_mm > 0:
            f = self._surface.get(name)
            if f is None or f.shape != depth.shape:
                f = self._surface[name] = p.rod_surface[name].field(depth.shape, rng)
            depth = p.rod_surface[name].apply(depth, view.labels, f)
        if p.mixing is not None and name in p.mixing:
            depth = p.mixing[name].apply(depth, view.camera.intrinsics.fx)
        if p.depth is not None and name in p.depth:
            depth = p.depth[name].apply(depth, rng)
        if p.dropout is not None:
            depth = p.dropout.apply(depth, rng)
        return View(view.camera, labels, depth)

    def segment(self, frames: Frames, elapsed: int = 1) -> Observation:
        """The wrapped segmenter's observation of the frames as the profile's sensors deliver them.

        ``elapsed``: frames (control periods) since the previous observation; the tracking drift
        advances by that many steps of its AR(1) law. The wrapped segmenter's per-frame error
        probabilities stay per observation.
        """
        p = self.profile
        if not p.sources:
            return self.segmenter.segment(frames)
        sensed = Frames(
            self._corrupt_view("side", frames.side, elapsed),
            self._corrupt_view("wrist", frames.wrist, elapsed),
            frames.time_s,
            dict(frames.extras),
        )
        obs = self.segmenter.segment(sensed)
        if not obs.valid and p.drift is not None:
            p.drift.reset()
        if self.bias:
            obs.side = View(self._believed("side", obs.side.camera), obs.side.labels, obs.side.depth)
            obs.wrist = View(self._believed("wrist", obs.wrist.camera), obs.wrist.labels, obs.wrist.depth)
        return obs

    def _believed(self, name: str, camera: Camera) -> Camera:
        """The believed camera of a view; kept while the renderer hands over the same (immutable) camera."""
        cached = self._believed_cameras.get(name)
        if cached is None or cached[0] is not camera:
            cached = (camera, CalibrationBias.believed(camera, self.bias[name]))
            self._believed_cameras[name] = cached
        return cached[1]
