"""An episode's trace for the viewer: per frame the true 3-D scene, the estimate and what the cameras gave.

:class:`TracingPlant` wraps any :class:`~rodforesight.core.rollout.runner.Plant` and keeps, for every frame
the plant returns, the rod's nodal centreline, the gripper pose, the true and estimated g and, where the
frame carries an observation, both views' label and depth images. :func:`trace_arrays` packs the frames
the runner recorded as steps (plus the initial frame) into compact arrays, aligned one to one with
``EpisodeResult.steps``; :func:`save_trace` / :func:`load_trace` write and read them as one ``.npz``.

The trace is a side record: it changes nothing the runner does or writes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.cases import InsertionCase
from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame

VIEWS = ("side", "wrist")
DEPTH_UNIT_MM = 0.1  # depth images are stored as uint16 tenths of a millimetre (0 = no return)
TRACE_VERSION = 1


class TracingPlant:
    """A plant wrapper that records every frame's geometry, estimate and observation (see module doc)."""

    def __init__(self, plant: Any) -> None:
        self.plant = plant
        self.frames: list[dict[str, Any]] = []
        self.case: InsertionCase | None = None

    def __getattr__(self, name: str) -> Any:  # the wrapped plant's other attributes (env, steps, ...)
        if name == "plant":
            raise AttributeError(name)
        return getattr(self.plant, name)

    def _keep(self, frame: Frame, kind: str, contact_n: float = 0.0, executed: float = 1.0) -> Frame:
        geometry = frame.info.get("geometry")
        obs = frame.observation if isinstance(frame.observation, dict) else None
        views = None
        if obs is not None and all(v in obs for v in VIEWS):
            views = {v: np.asarray(obs[v], dtype=np.uint8).copy() for v in VIEWS}
            for v in VIEWS:
                depth = obs.get(f"{v}_depth")
                if depth is not None:
                    views[f"{v}_depth"] = np.clip(np.round(np.asarray(depth, dtype=float) / DEPTH_UNIT_MM),
                                                  0, np.iinfo(np.uint16).max).astype(np.uint16)
        self.frames.append({
            "kind": kind,
            "g": None if geometry is None else np.asarray(geometry.g, dtype=float).copy(),
            "centreline": None if geometry is None else np.asarray(geometry.centreline, dtype=np.float32).copy(),
            "gripper_position": None if geometry is None else np.asarray(geometry.gripper_position, np.float32),
            "gripper_rotation": None if geometry is None else np.asarray(geometry.gripper_rotation, np.float32),
            "radius_mm": None if geometry is None else float(geometry.radius_mm),
            "estimate": None if frame.estimate is None else np.asarray(frame.estimate, dtype=float).copy(),
            "valid": bool(frame.valid),
            "views": views,
            "contact_n": float(contact_n),
            "executed_fraction": float(executed),
        })
        return frame

    def reset(self, case: InsertionCase, seed: int) -> Frame:
        """Start an episode: the trace begins with its initial frame."""
        self.frames, self.case = [], case
        return self._keep(self.plant.reset(case, seed), "reset")

    def apply(self, action: np.ndarray, *args: Any, **kwargs: Any):
        """Apply through the wrapped plant and keep the frame."""
        frame, info = self.plant.apply(action, *args, **kwargs)
        force = getattr(info, "contact_force_n", 0.0)
        executed = float(getattr(info, "executed_fraction", 1.0))
        return self._keep(frame, "apply", float(np.linalg.norm(force)), executed), info

    def hold(self, *args: Any, **kwargs: Any) -> Frame:
        """Hold through the wrapped plant and keep the frame."""
        return self._keep(self.plant.hold(*args, **kwargs), "hold")

    def new_semantic_history(self) -> None:
        """Pass Stage 2's fresh tracking on to the wrapped plant."""
        self.plant.new_semantic_history()


def _aligned(frames: list[dict[str, Any]], steps: list[Any]) -> list[int]:
    """Index of the traced frame behind each recorded step: the next frame (in order) with the step's true g.

    The runner records one step per control it logs; a frame it does not log (the settling hold before
    Stage 2) is skipped because its geometry is not the next step's.
    """
    out, j = [], 1
    for i, step in enumerate(steps):
        target = np.asarray(step.true_g if hasattr(step, "true_g") else step["true_g"], dtype=float)
        while j < len(frames) and (frames[j]["g"] is None or not np.array_equal(frames[j]["g"], target)):
            j += 1
        if j >= len(frames):
            raise UserError(f"the trace holds no frame for step {i} (true g {target.tolist()})")
        out.append(j)
        j += 1
    return out


def trace_arrays(frames: list[dict[str, Any]], steps: list[Any]) -> dict[str, np.ndarray]:
    """Compact arrays of the initial frame and one frame per recorded step: time point ``t`` is the state
    after step ``t`` (``t = 0`` the initial configuration).

    ``centreline [T, N, 3]``, ``gripper_position [T, 3]``, ``gripper_rotation [T, 3, 3]`` (float32, hole
    frame, mm); ``g`` and ``estimate [T, 5]`` (float32, NaN where there is no estimate); ``valid [T]``;
    ``contact_n [T]``; ``executed_fraction [T]`` (the share of the commanded motion behind each frame that
    the gripper made: below 1 where the force-limited robot stopped at its limit); images only where a frame
    carried an observation: ``image_index [T]`` (−1 none) into
    ``labels [M, 2, H, W]`` (uint8) and ``depth [M, 2, H, W]`` (uint16, :data:`DEPTH_UNIT_MM`).
    """
    if not frames:
        raise UserError("the trace is empty (the plant was never reset)")
    index = [0, *_aligned(frames, steps)]
    picked = [frames[i] for i in index]
    image_index = np.full(len(picked), -1, dtype=np.int32)
    labels, depth = [], []
    for t, f in enumerate(picked):
        if f["views"] is not None:
            image_index[t] = len(labels)
            labels.append(np.stack([f["views"][v] for v in VIEWS]))
            shape = labels[-1].shape[1:]
            depth.append(np.stack([f["views"].get(f"{v}_depth", np.zeros(shape, np.uint16)) for v in VIEWS]))
    nan5 = np.full(5, np.nan)
    return {
        "version": np.asarray(TRACE_VERSION),
        "centreline": np.stack([f["centreline"] for f in picked]).astype(np.float32),
        "gripper_position": np.stack([f["gripper_position"] for f in picked]).astype(np.float32),
        "gripper_rotation": np.stack([f["gripper_rotation"] for f in picked]).astype(np.float32),
        "radius_mm": np.asarray(picked[0]["radius_mm"], dtype=np.float32),
        "g": np.stack([f["g"] for f in picked]).astype(np.float32),
        "estimate": np.stack([nan5 if f["estimate"] is None else f["estimate"] for f in picked]).astype(np.float32),
        "valid": np.asarray([f["valid"] for f in picked], dtype=bool),
        "contact_n": np.asarray([f["contact_n"] for f in picked], dtype=np.float32),
        "executed_fraction": np.asarray([f.get("executed_fraction", 1.0) for f in picked], dtype=np.float32),
        "image_index": image_index,
        "labels": np.stack(labels) if labels else np.zeros((0, 2, 1, 1), np.uint8),
        "depth": np.stack(depth) if depth else np.zeros((0, 2, 1, 1), np.uint16),
    }


def save_trace(arrays: dict[str, np.ndarray], path: str | Path) -> Path:
    """Write a trace as one compressed ``.npz`` (atomically); the path written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
    return path


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    """Read a trace written by :func:`save_trace`; a ValueError naming the file if it is not one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: not a readable trace ({exc})") from None
    missing = {"centreline", "g", "estimate", "image_index", "labels", "depth"} - set(arrays)
    if missing:
        raise UserError(f"{path}: not a trace (no {sorted(missing)[0]!r})")
    return arrays
