"""``AnchoredWorldModel``: the Stage 2 ``WorldModel`` over the anchored network (an SDK ``LearnedWorldModel``).

Non-privileged: it reads the label frames and the perception estimate of the latest frame that has one
(what Stage 1 and the references read; not with ``source = "learned"``), and the grasp lever from the
episode's public context.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame
from rodforesight.sdk import LearnedWorldModel

from .configuration import AnchoredWorldModelConfig
from .modeling import AnchoredWorldModelNet


def latest_estimate(history: Sequence[Frame]) -> np.ndarray:
    """The perception estimate of the latest frame that has one (a clear error when none has)."""
    for frame in reversed(history):
        if frame.estimate is not None:
            return np.asarray(frame.estimate, dtype=np.float32)
    raise UserError("the anchored world model needs at least one frame with a perception estimate")


class AnchoredWorldModel(LearnedWorldModel):
    """Rigid-rod kinematics from the perception estimate plus a learned residual, behind ``WorldModel``."""

    network = AnchoredWorldModelNet
    config_class = AnchoredWorldModelConfig
    label = "anchored world-model"

    def reset(self, context: dict[str, Any]) -> None:
        """Take the episode's grasp lever (tip to grasp centre, mm), else the network's default."""
        lever = context.get("lever_mm")
        self.lever_mm = float(self.config.lever_mm if lever is None else lever)

    @torch.inference_mode()
    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Geometry ``[k, H + 1, 5]`` after every action of every chunk (index 0: the source)."""
        est = None
        if self.config.source != "learned":
            est = torch.from_numpy(latest_estimate(history)).to(self.device)[None]
        lever = torch.tensor([getattr(self, "lever_mm", self.config.lever_mm)], device=self.device)
        y = self.net(self.frames(history)[None], self.chunk_tensor(chunks), est, lever)
        return y[0].cpu().numpy().astype(np.float64)
