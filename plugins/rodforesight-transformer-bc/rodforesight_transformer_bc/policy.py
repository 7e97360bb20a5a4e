"""``TransformerBCPolicy``: the one-stage deterministic Transformer baseline as a ``ChunkPolicy``.

Declares ``full_task = True``: paired runs start it from the case's initial pose under the one-stage task
(:data:`~rodforesight.core.task.ONE_STAGE_TASK`), with no Stage 1 and no hand-off. Reads only
``frame.observation`` label images. Deterministic: every one of the ``k`` proposals is the same sequence,
so a selector has nothing to choose (the baseline has no world model). Weights come from the
``checkpoint`` option (``rodforesight train policy --policy transformer-bc``); without one, the shipped
``weights/compact.safetensors`` when the distribution carries it, else an untrained network (with a warning).

The class is also the training hook: :meth:`TransformerBCPolicy.build_trainable` returns the network.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rodforesight.core.policy import Frame
from rodforesight.core.task import Stage2Spec, TaskSpec, one_stage
from rodforesight.policies.diffusion.policy import observation_frames

from .configuration import TransformerBCConfig
from .modeling import TransformerBCNet

SHIPPED = Path(__file__).parent / "weights" / "compact.safetensors"


class TransformerBCPolicy:
    """One-stage behaviour cloning: one 16-action sequence per observation, the whole task from the start."""

    privileged = False
    full_task = True
    #: weights loaded when the ``checkpoint`` option is empty
    shipped: Path = SHIPPED

    def __init__(self, spec: Stage2Spec | None = None, *, checkpoint: str | None = None, device: str = "cpu",
                 threads: int | None = None, seed: int = 0) -> None:
        self.spec = spec or one_stage()
        self.device = torch.device(device)
        if threads:
            torch.set_num_threads(int(threads))
        shipped = type(self).shipped
        path = Path(checkpoint) if checkpoint else (shipped if shipped.exists() else None)
        if path is not None:
            self.net, self.manifest = self.load(path, device)
        else:
            warnings.warn("TransformerBCPolicy has no checkpoint: its actions come from an untrained network; pass "
                          "checkpoint=PATH (see `rodforesight train policy --policy transformer-bc`)", stacklevel=2)
            torch.manual_seed(seed)
            self.net = TransformerBCNet(TransformerBCConfig()).to(self.device).eval()
            self.manifest = {"untrained": True}
        self.config: TransformerBCConfig = self.net.config
        self._check_spec()

    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> tuple[TransformerBCNet, dict[str, Any]]:
        """The network and manifest of a checkpoint (built from the manifest's config, then checked); a
        checkpoint of another kind (a diffusion policy, a world model) is a ``CheckpointError``."""
        from rodforesight.core.learning.checkpoint import CheckpointError, load_checkpoint, read_manifest

        manifest = read_manifest(path)
        try:
            net = TransformerBCNet(TransformerBCConfig.from_dict(manifest["config"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {str(path)!r} does not hold a Transformer BC config: {exc}") from None
        load_checkpoint(path, net)
        return net.to(torch.device(device)).eval(), manifest

    @classmethod
    def build_trainable(cls, profile: str = "compact", **overrides: Any) -> TransformerBCNet:
        """The untrained network of a profile: the training hook of ``rodforesight train policy``."""
        cfg = TransformerBCConfig.from_profile(profile, **overrides)
        torch.manual_seed(cfg.seed)
        return TransformerBCNet(cfg)

    @classmethod
    def from_model(cls, net: TransformerBCNet, spec: Stage2Spec | None = None) -> TransformerBCPolicy:
        """A policy around an in-memory network (tests, right after training)."""
        self = cls.__new__(cls)
        self.spec, self.device = spec or one_stage(), next(net.parameters()).device
        self.net, self.manifest, self.config = net.eval(), {"in_memory": True}, net.config
        self._check_spec()
        return self

    def _check_spec(self) -> None:
        box = (tuple(self.spec.bounds.low), tuple(self.spec.bounds.high))
        if box != (self.config.action_low, self.config.action_high):
            raise ValueError(f"the Transformer BC network acts in the box low={list(self.config.action_low)}, "
                             f"high={list(self.config.action_high)}; the task's Stage 2 box is low={list(box[0])}, "
                             f"high={list(box[1])} (a one-stage policy runs from the initial pose under the one-stage "
                             "task, ONE_STAGE_TASK: e.g. `rodforesight paired --variant NAME` or `reproduce`)")
        if self.spec.horizon != self.config.horizon:
            raise ValueError(f"the network predicts horizon={self.config.horizon}; the task asks {self.spec.horizon}")

    # ---------------------------------------------------------------- ChunkPolicy
    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task's spec (the one-stage box and horizon; refused if it is not the network's)."""
        task: TaskSpec | None = context.get("task")
        if task is not None:
            self.spec = task.stage2
            self._check_spec()

    def propose(self, history: Sequence[Frame], k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` copies of the one predicted sequence ``[k, H, 6]`` in physical units (``rng`` unused)."""
        frames = torch.from_numpy(observation_frames(history, self.net.encoder_config)).to(self.device)
        self.net.eval()
        chunk = self.net.act(frames[None])[0].cpu().numpy().astype(np.float64)
        chunk = np.clip(chunk, self.spec.bounds.low_array, self.spec.bounds.high_array)
        return np.repeat(chunk[None], int(k), axis=0)
