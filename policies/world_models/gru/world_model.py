"""``GRUWorldModel``: the Stage 2 ``WorldModel`` over the GRU network.

Reads only ``frame.observation`` label images (the same two latest side + wrist frames the policy sees),
never ``frame.info``; predicts ``[k, H + 1, 5]`` geometry for the ``k`` candidate chunks in one call (one
encoder pass, all chunks batched through the GRU). Weights come from the ``checkpoint`` option (a
``.safetensors`` file with its JSON manifest, as written by ``rodforesight train world-model``).

The class is also the world model's training hook: :meth:`GRUWorldModel.build_trainable` returns the
network, with its encoder initialised from a frozen policy checkpoint when one is given.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rodforesight.core.policy import Frame
from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.policy import observation_frames

from .configuration import GRUWorldModelConfig
from .modeling import GRUWorldModelNet

SHIPPED = Path(__file__).parent / "weights" / "compact.safetensors"


class GRUWorldModel:
    """The paper's GRU world model behind the :class:`~rodforesight.core.policy.WorldModel` interface."""

    privileged = False
    #: weights loaded when the ``checkpoint`` option is empty
    shipped: Path = SHIPPED

    def __init__(self, *, checkpoint: str | None = None, device: str = "cpu", threads: int | None = None,
                 seed: int = 0) -> None:
        self.device = torch.device(device)
        if threads:
            torch.set_num_threads(int(threads))
        path = Path(checkpoint) if checkpoint else (SHIPPED if SHIPPED.exists() else None)
        if path is not None:
            self.net, self.manifest = self.load(path, device)
        else:
            warnings.warn("GRUWorldModel has no checkpoint: its predictions come from an untrained network; pass "
                          "checkpoint=PATH (see `rodforesight train world-model`)", stacklevel=2)
            torch.manual_seed(seed)
            self.net = GRUWorldModelNet(GRUWorldModelConfig()).to(self.device).eval()
            self.manifest = {"untrained": True}
        self.config: GRUWorldModelConfig = self.net.config
        self.encoder_config = DiffusionConfig.from_dict(self.config.encoder)

    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> tuple[GRUWorldModelNet, dict[str, Any]]:
        """The network and manifest of a checkpoint (built from the manifest's config, then checked)."""
        from rodforesight.core.learning.checkpoint import CheckpointError, load_checkpoint, read_manifest

        manifest = read_manifest(path)
        try:
            cfg = GRUWorldModelConfig.from_dict(manifest["config"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {str(path)!r} does not hold a GRU world-model config: {exc}") from None
        net = GRUWorldModelNet(cfg)
        load_checkpoint(path, net)
        return net.to(torch.device(device)).eval(), manifest

    @classmethod
    def build_trainable(cls, profile: str = "compact", policy_checkpoint: str | None = None,
                        **overrides: Any) -> GRUWorldModelNet:
        """The untrained network; with ``policy_checkpoint`` its encoder copies the frozen policy's encoder."""
        from rodforesight.core.learning.checkpoint import CheckpointError, load_tensors

        cfg = GRUWorldModelConfig.from_profile(profile, **overrides)
        state = None
        if policy_checkpoint is not None:
            tensors, manifest = load_tensors(policy_checkpoint)
            try:
                DiffusionConfig.from_dict(manifest["config"])
            except (KeyError, TypeError, ValueError) as exc:
                raise CheckpointError(f"--policy {str(policy_checkpoint)!r} does not hold a diffusion-policy config: "
                                      f"{exc}") from None
            state = {k[len("encoder."):]: v for k, v in tensors.items() if k.startswith("encoder.")}
            if not state:
                raise CheckpointError(f"--policy {str(policy_checkpoint)!r} holds no encoder.* tensors")
            cfg = cfg.with_encoder(manifest["config"])
        torch.manual_seed(cfg.seed)
        net = GRUWorldModelNet(cfg)
        if state is not None:
            try:
                net.load_encoder_from(state)
            except RuntimeError as exc:
                raise CheckpointError(f"the encoder of {str(policy_checkpoint)!r} does not fit: {exc}") from None
        return net

    @classmethod
    def from_net(cls, net: GRUWorldModelNet) -> GRUWorldModel:
        """A world model around an in-memory network (tests, diagnostics right after training)."""
        self = cls.__new__(cls)
        self.device, self.net, self.manifest = next(net.parameters()).device, net.eval(), {"in_memory": True}
        self.config = net.config
        self.encoder_config = DiffusionConfig.from_dict(net.config.encoder)
        return self

    def reset(self, context: dict[str, Any]) -> None:
        """Nothing episode-specific: the prediction depends on the frames and the chunks alone."""

    @torch.inference_mode()
    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Geometry ``[k, H + 1, 5]`` after every action of every chunk (index 0: the current geometry)."""
        chunks = np.asarray(chunks, dtype=np.float32)
        if chunks.ndim != 3 or chunks.shape[1] != self.config.horizon or chunks.shape[2] != self.config.action_dim:
            raise ValueError(f"chunks of shape {chunks.shape} do not fit the world model's "
                             f"[k, {self.config.horizon}, {self.config.action_dim}]")
        frames = torch.from_numpy(observation_frames(history, self.encoder_config)).to(self.device)
        y = self.net(frames[None], torch.from_numpy(chunks).to(self.device)[None])
        return y[0].cpu().numpy().astype(np.float64)
