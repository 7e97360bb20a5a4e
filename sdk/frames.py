"""Frames to network input: the latest side + wrist label images at the encoder's resolution (numpy only)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame, policy_frames


def observation_frames(history: Sequence[Frame], cfg: Any) -> np.ndarray:
    """Label frames ``uint8 [history, 2, S, S]`` (oldest first) from the latest frames' observations.

    ``cfg`` gives ``history`` and ``image_size`` (the encoder settings); images larger than ``S`` are
    downsampled by nearest neighbour, and a history shorter than the network's repeats its oldest frame."""
    if not history:
        raise UserError("a frame-based network needs at least one frame")
    out = []
    for f in list(history)[-cfg.history:]:
        obs = f.observation
        if not isinstance(obs, dict) or "side" not in obs or "wrist" not in obs:
            keys = f" with keys {sorted(obs)}" if isinstance(obs, dict) else ""
            raise UserError("a frame-based network reads frame.observation['side'] and ['wrist'] label images; "
                             f"got {type(obs).__name__}{keys}")
        size = np.shape(obs["side"])
        if len(size) != 2 or size[0] != size[1] or size[0] % cfg.image_size:
            raise UserError(f"label images of shape {size} cannot be downsampled to {cfg.image_size} px "
                             f"(need square images whose side is a multiple of {cfg.image_size})")
        out.append(policy_frames(obs, size[0] // cfg.image_size))
    while len(out) < cfg.history:
        out.insert(0, out[0])
    return np.stack(out)
