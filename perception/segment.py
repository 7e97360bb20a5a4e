"""Segmentation stage: stands in for SAM 3 + XMem behind a plugin interface.

A segmenter turns rendered :class:`Frames` (exact labels) into an :class:`Observation`. ``oracle`` passes
the labels through. ``noisy`` applies a seeded error model per view — boundary jitter, small blobs missed,
spurious blobs added, whole components given the wrong identity, and tracking lost for a few frames
(invalid observations) — followed by a temporal tracker that, like a video-object-segmentation memory,
keeps identities across frames: a large object that lost most of its pixels to another label gets its
remembered pixels back (an identity swap), new small components near no tracked object are dropped, and
a small object missed for a frame is carried over from the previous one (for a bounded number of
frames). A learned segmenter can replace either by registering another perception plugin with the same
``reset``/``segment`` methods.

The error model and the tracker run as compiled kernels (numba): one connected-component pass per view
serves the blob misses, the identity swap and the tracker; random numbers are drawn only for the
pixels and components they decide (boundary pixels, small components).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from rodforesight.core.errors import UserError

from .labelling import find_root
from .observation import Frames, Observation, View
from .options import build_options

N_CLASSES = 5
_NEIGHBOURS = np.array([(0, 1), (1, 0), (0, -1), (-1, 0)])


# ------------------------------------------------------------------------------ compiled kernels
@numba.njit(cache=True)
def _extent(labels, other):
    """Bounding box ``r0, r1, c0, c1`` of the non-zero pixels of ``labels`` and ``other`` (empty: 0s)."""
    h, w = labels.shape
    r0, r1, c0, c1 = h, 0, w, 0
    for r in range(h):
        for c in range(w):
            if labels[r, c] != 0 or other[r, c] != 0:
                r0 = min(r0, r)
                r1 = r + 1
                c0 = min(c0, c)
                c1 = max(c1, c + 1)
    if r1 == 0:
        return 0, 0, 0, 0
    return r0, r1, c0, c1


@numba.njit(cache=True)
def _boundary_pixels(labels):
    """Flat indices (raster order) of the pixels with a differently labelled in-image 4-neighbour."""
    h, w = labels.shape
    idx = np.empty(h * w, np.int64)
    n = 0
    for r in range(h):
        for c in range(w):
            v = labels[r, c]
            if (
                (c + 1 < w and labels[r, c + 1] != v)
                or (r + 1 < h and labels[r + 1, c] != v)
                or (c > 0 and labels[r, c - 1] != v)
                or (r > 0 and labels[r - 1, c] != v)
            ):
                idx[n] = r * w + c
                n += 1
    return idx[:n]


@numba.njit(cache=True)
def _take_neighbours(labels, idx, pick):
    """Copy of ``labels`` where pixel ``idx[i]`` takes its 4-neighbour ``pick[i]`` (``_NEIGHBOURS``
    order; a neighbour beyond the border is the pixel itself), all read from the input."""
    h, w = labels.shape
    out = labels.copy()
    for i in range(idx.size):
        r, c = idx[i] // w, idx[i] % w
        p = pick[i]
        rr = min(max(r + (1 if p == 1 else -1 if p == 3 else 0), 0), h - 1)
        cc = min(max(c + (1 if p == 0 else -1 if p == 2 else 0), 0), w - 1)
        out[r, c] = labels[rr, cc]
    return out


@numba.njit(cache=True)
def _components(labels):
    """4-connected components of every class 1..N_CLASSES-1 in one pass (union-find).

    Returns the component image (0: background, else 1..n), and per component (index 0 unused) its
    class and pixel count. Numbering: by class, then by the raster position of the component's first
    pixel, the order of ``ndimage.label`` class by class.
    """
    h, w = labels.shape
    parent = np.arange(h * w)
    for r in range(h):
        for c in range(w):
            k = labels[r, c]
            if k <= 0 or k >= N_CLASSES:
                continue
            i = r * w + c
            if c > 0 and labels[r, c - 1] == k:
                parent[i] = find_root(parent, i - 1)
            if r > 0 and labels[r - 1, c] == k:
                a = find_root(parent, i - w)
                b = find_root(parent, i)
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
    local = np.zeros(h * w, np.int64)  # per-class index of each root, in raster order
    per_class = np.zeros(N_CLASSES, np.int64)
    for r in range(h):
        for c in range(w):
            k = labels[r, c]
            if k <= 0 or k >= N_CLASSES:
                continue
            root = find_root(parent, r * w + c)
            if local[root] == 0:
                per_class[k] += 1
                local[root] = per_class[k]
    first = np.zeros(N_CLASSES, np.int64)
    for k in range(2, N_CLASSES):
        first[k] = first[k - 1] + per_class[k - 1]
    n = first[N_CLASSES - 1] + per_class[N_CLASSES - 1]
    comp = np.zeros((h, w), np.int64)
    cls = np.zeros(n + 1, np.int64)
    size = np.zeros(n + 1, np.int64)
    for r in range(h):
        for c in range(w):
            k = labels[r, c]
            if k <= 0 or k >= N_CLASSES:
                continue
            j = first[k] + local[parent[r * w + c]]
            comp[r, c] = j
            cls[j] = k
            size[j] += 1
    return comp, cls, size


@numba.njit(cache=True)
def _set_components(out, comp, chosen, value):
    """``out`` = ``value`` on the components flagged in ``chosen`` (in place)."""
    h, w = out.shape
    for r in range(h):
        for c in range(w):
            if chosen[comp[r, c]]:
                out[r, c] = value


@numba.njit(cache=True)
def _track(labels, prev, comp, size, min_new, small_px, max_carry, carry):
    """:meth:`NoisySegmenter.track` against a previous frame (see there); ``carry`` updated in place.

    Returns the tracked labels and the numbers of dropped components, reassigned and carried classes.
    """
    h, w = labels.shape
    out = labels.copy()
    n = size.size - 1
    r0, r1, c0, c1 = _extent(labels, prev)  # every pixel outside is background in both
    near = np.zeros(n + 1, np.bool_)
    small = False
    for r in range(r0, r1):
        for c in range(c0, c1):
            i = comp[r, c]
            if i == 0 or size[i] >= min_new or near[i]:
                continue
            small = True
            for dr in range(-2, 3):  # the previous frame's objects grown by 2 px (4-connected)
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                m = 2 - abs(dr)
                for cc in range(max(0, c - m), min(w, c + m + 1)):
                    if prev[rr, cc] > 0:
                        near[i] = True
    dropped = 0
    if small:
        drop = np.zeros(n + 1, np.bool_)
        for i in range(1, n + 1):
            if size[i] < min_new and not near[i]:
                drop[i] = True
                dropped += 1
        if dropped:
            _set_components(out, comp, drop, 0)
    before = np.zeros(N_CLASSES, np.int64)
    now = np.zeros(N_CLASSES, np.int64)
    for r in range(r0, r1):
        for c in range(c0, c1):
            if 0 <= prev[r, c] < N_CLASSES:
                before[prev[r, c]] += 1
            if 0 <= out[r, c] < N_CLASSES:
                now[out[r, c]] += 1
    reassigned = 0
    for k in range(1, N_CLASSES):
        if before[k] >= 4 * min_new and now[k] < 0.5 * before[k]:
            restored = False
            for r in range(r0, r1):
                for c in range(c0, c1):
                    v = out[r, c]
                    if prev[r, c] == k and v > 0 and v != k:
                        if v < N_CLASSES:
                            now[v] -= 1
                        now[k] += 1
                        out[r, c] = k
                        restored = True
            reassigned += restored
    carried = 0
    for k in range(1, N_CLASSES):
        if now[k] == 0 and 0 < before[k] <= 4 * small_px and carry[k] < max_carry:
            for r in range(r0, r1):
                for c in range(c0, c1):
                    if prev[r, c] == k and out[r, c] == 0:
                        out[r, c] = k
                        now[k] += 1
            carry[k] += 1
            carried += 1
        elif now[k] > 0:
            carry[k] = 0
    return out, dropped, reassigned, carried


class OracleSegmenter:
    """Exact labels, always valid."""

    name = "oracle"

    def __init__(self, **options) -> None:
        if options:
            raise UserError(f"segmenter 'oracle' takes no options, got {sorted(options)}")

    def reset(self, seed: int | None = None) -> None:
        """Nothing to forget."""

    def segment(self, frames: Frames) -> Observation:
        """The rendered labels as the observation."""
        return Observation(frames.side.copy(), frames.wrist.copy(), True, frames.time_s, dict(frames.extras))


@dataclass(frozen=True)
class NoisyConfig:
    """Error model (probabilities per frame unless stated) and tracker settings; ``seed`` fixes the stream."""

    boundary_flip_prob: float = 0.15  # per boundary pixel: take a random 4-neighbour's label
    blob_miss_prob: float = 0.3  # per small component (area <= small_blob_px): removed
    small_blob_px: int = 6
    blob_add_rate: float = 0.3  # expected spurious blobs per view and frame (Poisson)
    blob_radius_px: tuple[int, int] = (1, 2)
    swap_prob: float = 0.03  # per view: one component relabelled to another class
    lose_prob: float = 0.02  # per frame: tracking lost for 1..max_lost_frames frames
    max_lost_frames: int = 3
    depth_noise_mm: float = 0.0  # Gaussian z-depth noise on returns
    tracking: bool = True
    min_new_px: int = 8  # tracker: smallest unmatched component accepted after the first frame
    max_carry_frames: int = 2  # tracker: frames a vanished small object is carried over
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("boundary_flip_prob", "blob_miss_prob", "swap_prob", "lose_prob"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
                raise UserError(f"segmenter.{name}={v!r} must be a probability in [0, 1]")
        for name in ("blob_add_rate", "depth_noise_mm"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and np.isfinite(v)):
                raise UserError(f"segmenter.{name}={v!r} must be a finite number >= 0")
        for name in ("small_blob_px", "max_lost_frames", "min_new_px", "max_carry_frames"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise UserError(f"segmenter.{name}={v!r} must be an integer >= 1")
        lo, hi = self.blob_radius_px
        if not (1 <= lo <= hi):
            raise UserError(f"segmenter.blob_radius_px={self.blob_radius_px!r} must be 1 <= low <= high")


def jitter_boundary(labels: np.ndarray, prob: float, rng: np.random.Generator) -> np.ndarray:
    """Each pixel with a differently labelled 4-neighbour takes a random neighbour's label with ``prob``."""
    labels = np.ascontiguousarray(labels)
    idx = _boundary_pixels(labels)
    flip = idx[rng.random(idx.size) < prob]
    return _take_neighbours(labels, flip, rng.integers(0, 4, flip.size))


def components(labels: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(class, boolean mask) of every 4-connected component of each non-background class."""
    return [(c, lab == k) for c, lab, k, _ in component_table(labels)]


def component_table(labels: np.ndarray) -> list[tuple[int, np.ndarray, int, int]]:
    """(class, label image, component index, pixel count) of every component, in :func:`components`' order.

    The label image of class c numbers its components 1..n (0 elsewhere), as ``ndimage.label(labels == c)``;
    the masks are left to the caller (``lab == k``), so code that needs only a few of them does not
    build one full-size image per component.
    """
    comp, cls, size = _components(np.ascontiguousarray(labels))
    out = []
    for c in range(1, N_CLASSES):
        ids = np.flatnonzero(cls == c)
        if ids.size:
            lab = np.where(cls[comp] == c, comp - (ids[0] - 1), 0)
            out.extend((c, lab, int(j - ids[0] + 1), int(size[j])) for j in ids)
    return out


class NoisySegmenter:
    """Rendered labels through a seeded error model and a tracker that keeps identities."""

    name = "noisy"

    def __init__(self, **options) -> None:
        self.config = build_options(NoisyConfig, "segmenter 'noisy'", options)
        self.reset(self.config.seed)

    def reset(self, seed: int | None = None) -> None:
        """Fresh error stream and empty tracker memory (a new semantic history)."""
        self.rng = np.random.default_rng(self.config.seed if seed is None else seed)
        self._prev: dict[str, np.ndarray | None] = {"side": None, "wrist": None}
        self._lost = 0
        self._carry: dict[str, np.ndarray] = {}
        self.stats = {
            "frames": 0,
            "invalid": 0,
            "missed": 0,
            "added": 0,
            "swapped": 0,
            "dropped": 0,
            "carried": 0,
            "reassigned": 0,
        }

    # --- error model
    def corrupt(self, labels: np.ndarray) -> np.ndarray:
        """One view's labels with boundary jitter, missed and added blobs and an identity swap."""
        return self._corrupt(labels)[0]

    def _corrupt(self, labels: np.ndarray) -> tuple[np.ndarray, tuple | None]:
        """:meth:`corrupt`, and the components of the result (image, sizes) where still known."""
        cfg, rng = self.config, self.rng
        labels = np.ascontiguousarray(labels)
        flip = cfg.boundary_flip_prob
        out = jitter_boundary(labels, flip, rng) if flip else labels.copy()
        comp, cls, size = _components(out)
        gone = np.zeros(size.size, np.bool_)
        if cfg.blob_miss_prob:
            small = np.flatnonzero(size[1:] <= cfg.small_blob_px) + 1
            if small.size:
                gone[small[rng.random(small.size) < cfg.blob_miss_prob]] = True
                missed = int(gone.sum())
                if missed:
                    _set_components(out, comp, gone, 0)
                    self.stats["missed"] += missed
        stale = False
        h, w = out.shape
        for _ in range(rng.poisson(cfg.blob_add_rate)):
            r = int(rng.integers(cfg.blob_radius_px[0], cfg.blob_radius_px[1] + 1))
            ci, cj = int(rng.integers(0, h)), int(rng.integers(0, w))
            r0, c0 = max(0, ci - r), max(0, cj - r)
            ii, jj = np.ogrid[r0 : min(h, ci + r + 1), c0 : min(w, cj + r + 1)]
            out[r0 : r0 + ii.shape[0], c0 : c0 + jj.shape[1]][(ii - ci) ** 2 + (jj - cj) ** 2 <= r * r] = int(
                rng.integers(1, N_CLASSES)
            )
            self.stats["added"] += 1
            stale = True
        if cfg.swap_prob and rng.random() < cfg.swap_prob:
            if stale:
                comp, cls, size = _components(out)
                gone = np.zeros(size.size, np.bool_)
            ids = np.flatnonzero(~gone[1:]) + 1
            if ids.size:
                j = ids[int(rng.integers(ids.size))]
                new = 1 + int(rng.integers(N_CLASSES - 2))  # uniform over the other classes
                new += new >= cls[j]
                chosen = np.zeros(size.size, np.bool_)
                chosen[j] = True
                _set_components(out, comp, chosen, new)
                self.stats["swapped"] += 1
                stale = True
        if stale:
            return out, None
        size = size.copy()
        size[gone] = np.iinfo(size.dtype).max  # erased: no longer a component of the result
        return out, (comp, size)

    # --- tracker
    def track(
        self, labels: np.ndarray, prev: np.ndarray | None, view: str = "side", comps: tuple | None = None
    ) -> np.ndarray:
        """Identity keeping against the previous tracked frame (first frame: accepted as is).

        1. a new component touching no tracked object and smaller than ``min_new_px`` is dropped;
        2. a large tracked object (≥ 4 ``min_new_px`` pixels) that lost more than half its area to other
           classes got a wrong identity (bounded motion cannot do that in one frame): the pixels it had
           and that now carry another object's label get their remembered label back;
        3. a small object that vanished is carried over from the previous frame, at most
           ``max_carry_frames`` frames in a row (it may really be occluded).

        ``comps``: the components of ``labels`` (image, sizes) when the caller has them.
        """
        cfg = self.config
        carry = self._carry.setdefault(view, np.zeros(N_CLASSES, np.int64))
        if prev is None:
            carry[:] = 0
            return labels
        labels = np.ascontiguousarray(labels)
        if comps is None:
            comp, _, size = _components(labels)
        else:
            comp, size = comps
        out, dropped, reassigned, carried = _track(
            labels, np.ascontiguousarray(prev), comp, size, cfg.min_new_px, cfg.small_blob_px,
            cfg.max_carry_frames, carry,
        )
        self.stats["dropped"] += dropped
        self.stats["reassigned"] += reassigned
        self.stats["carried"] += carried
        return out

    def segment(self, frames: Frames) -> Observation:
        """The noisy, tracked observation of one synchronised frame pair."""
        cfg = self.config
        self.stats["frames"] += 1
        if self._lost == 0 and cfg.lose_prob and self.rng.random() < cfg.lose_prob:
            self._lost = int(self.rng.integers(1, cfg.max_lost_frames + 1))
        views = {}
        for name in ("side", "wrist"):
            v: View = getattr(frames, name)
            depth = v.depth.copy()
            if cfg.depth_noise_mm:
                hit = depth > 0
                depth[hit] += self.rng.normal(0.0, cfg.depth_noise_mm, int(hit.sum())).astype(np.float32)
            if self._lost:
                views[name] = View(v.camera, np.zeros_like(v.labels), depth)
                continue
            lab, comps = self._corrupt(v.labels)
            if cfg.tracking:
                lab = self.track(lab, self._prev[name], name, comps)
            self._prev[name] = lab
            views[name] = View(v.camera, lab, depth)
        valid = self._lost == 0
        if not valid:
            self._lost -= 1
            self.stats["invalid"] += 1
            self._prev = {"side": None, "wrist": None}  # re-initialised on reacquisition
        return Observation(views["side"], views["wrist"], valid, frames.time_s, dict(frames.extras))
