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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from rodforesight.perception.observation import Frames, Observation, View
from rodforesight.perception.options import build_options

N_CLASSES = 5
_NEIGHBOURS = np.array([(0, 1), (1, 0), (0, -1), (-1, 0)])


class OracleSegmenter:
    """Exact labels, always valid."""

    name = "oracle"

    def __init__(self, **options) -> None:
        if options:
            raise ValueError(f"segmenter 'oracle' takes no options, got {sorted(options)}")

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
                raise ValueError(f"segmenter.{name}={v!r} must be a probability in [0, 1]")
        for name in ("blob_add_rate", "depth_noise_mm"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and np.isfinite(v)):
                raise ValueError(f"segmenter.{name}={v!r} must be a finite number >= 0")
        for name in ("small_blob_px", "max_lost_frames", "min_new_px", "max_carry_frames"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"segmenter.{name}={v!r} must be an integer >= 1")
        lo, hi = self.blob_radius_px
        if not (1 <= lo <= hi):
            raise ValueError(f"segmenter.blob_radius_px={self.blob_radius_px!r} must be 1 <= low <= high")


def jitter_boundary(labels: np.ndarray, prob: float, rng: np.random.Generator) -> np.ndarray:
    """Each pixel with a differently labelled 4-neighbour takes a random neighbour's label with ``prob``."""
    h, w = labels.shape
    pad = np.pad(labels, 1, mode="edge")
    neigh = np.stack([pad[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] for dr, dc in _NEIGHBOURS])
    boundary = np.any(neigh != labels, axis=0)
    flip = boundary & (rng.random((h, w)) < prob)
    pick = rng.integers(0, 4, size=(h, w))
    out = labels.copy()
    out[flip] = np.take_along_axis(neigh, pick[None], 0)[0][flip]
    return out


def components(labels: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(class, boolean mask) of every 4-connected component of each non-background class."""
    return [(c, lab == k) for c, lab, k, _ in component_table(labels)]


def component_table(labels: np.ndarray) -> list[tuple[int, np.ndarray, int, int]]:
    """(class, label image, component index, pixel count) of every component, in :func:`components`' order.

    The masks are left to the caller (``lab == k``), so code that needs only a few of them does not
    build one full-size image per component.
    """
    out = []
    for c in range(1, N_CLASSES):
        lab, n = ndimage.label(labels == c)
        if n:
            sizes = np.bincount(lab.ravel(), minlength=n + 1)
            out.extend((c, lab, k, int(sizes[k])) for k in range(1, n + 1))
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
        cfg, rng = self.config, self.rng
        flip = cfg.boundary_flip_prob
        out = jitter_boundary(labels, flip, rng) if flip else labels.copy()
        if cfg.blob_miss_prob:
            for _c, lab, k, size in component_table(out):
                if size <= cfg.small_blob_px and rng.random() < cfg.blob_miss_prob:
                    out[lab == k] = 0
                    self.stats["missed"] += 1
        h, w = out.shape
        for _ in range(rng.poisson(cfg.blob_add_rate)):
            r = int(rng.integers(cfg.blob_radius_px[0], cfg.blob_radius_px[1] + 1))
            ci, cj = rng.integers(0, h), rng.integers(0, w)
            ii, jj = np.ogrid[:h, :w]
            out[(ii - ci) ** 2 + (jj - cj) ** 2 <= r * r] = int(rng.integers(1, N_CLASSES))
            self.stats["added"] += 1
        if cfg.swap_prob and rng.random() < cfg.swap_prob:
            comps = component_table(out)
            if comps:
                c, lab, k, _ = comps[int(rng.integers(len(comps)))]
                out[lab == k] = int(rng.choice([j for j in range(1, N_CLASSES) if j != c]))
                self.stats["swapped"] += 1
        return out

    # --- tracker
    def track(self, labels: np.ndarray, prev: np.ndarray | None, view: str = "side") -> np.ndarray:
        """Identity keeping against the previous tracked frame (first frame: accepted as is).

        1. a new component touching no tracked object and smaller than ``min_new_px`` is dropped;
        2. a large tracked object (≥ 4 ``min_new_px`` pixels) that lost more than half its area to other
           classes got a wrong identity (bounded motion cannot do that in one frame): the pixels it had
           and that now carry another object's label get their remembered label back;
        3. a small object that vanished is carried over from the previous frame, at most
           ``max_carry_frames`` frames in a row (it may really be occluded).
        """
        cfg = self.config
        carry = self._carry.setdefault(view, np.zeros(N_CLASSES, int))
        if prev is None:
            carry[:] = 0
            return labels
        out = labels.copy()
        grown = ndimage.binary_dilation(prev > 0, iterations=2)
        for _c, lab, k, size in component_table(labels):
            if size < cfg.min_new_px:
                m = lab == k
                if not np.any(m & grown):
                    out[m] = 0
                    self.stats["dropped"] += 1
        for k in range(1, N_CLASSES):
            was = prev == k
            before = int(was.sum())
            if before >= 4 * cfg.min_new_px and np.sum(out == k) < 0.5 * before:
                restore = was & (out > 0) & (out != k)
                if restore.any():
                    out[restore] = k
                    self.stats["reassigned"] += 1
        for k in range(1, N_CLASSES):
            was = prev == k
            small = 0 < was.sum() <= 4 * cfg.small_blob_px
            if not np.any(out == k) and small and carry[k] < cfg.max_carry_frames:
                out[was & (out == 0)] = k
                carry[k] += 1
                self.stats["carried"] += 1
            elif np.any(out == k):
                carry[k] = 0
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
            lab = self.corrupt(v.labels)
            if cfg.tracking:
                lab = self.track(lab, self._prev[name], name)
            self._prev[name] = lab
            views[name] = View(v.camera, lab, depth)
        valid = self._lost == 0
        if not valid:
            self._lost -= 1
            self.stats["invalid"] += 1
            self._prev = {"side": None, "wrist": None}  # re-initialised on reacquisition
        return Observation(views["side"], views["wrist"], valid, frames.time_s, dict(frames.extras))
