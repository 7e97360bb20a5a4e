"""``TransformerWorldModel``: the Stage 2 ``WorldModel`` over the Transformer network.

Reads only ``frame.observation`` label images (the same two latest side + wrist frames the policy sees),
never ``frame.info``; predicts ``[k, H + 1, 5]`` geometry for the ``k`` candidate chunks in one call (one
encoder pass, all chunks batched through the Transformer). Weights come from the ``checkpoint`` option
(a ``.safetensors`` file with its JSON manifest, as written by ``rodforesight train world-model
--world-model transformer``); without one, the plugin's shipped ``weights/compact.safetensors`` when the
distribution carries it, else an untrained network (with a warning).

The class is also the world model's training hook: :meth:`TransformerWorldModel.build_trainable` returns
the network, with its encoder initialised from a frozen policy checkpoint's ``encoder.*`` tensors.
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

from .configuration import TransformerWorldModelConfig
from .modeling import TransformerWorldModelNet

SHIPPED = Path(__file__).parent / "weights" / "compact.safetensors"


class TransformerWorldModel:
    """A causal Transformer world model behind the :class:`~rodforesight.core.policy.WorldModel` interface."""

    privileged = False
    #: the default weights (read by ``rodforesight.core.weights`` to key resumable outcomes on them)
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
            warnings.warn("TransformerWorldModel has no checkpoint: its predictions come from an untrained network; "
                          "pass checkpoint=PATH (see `rodforesight train world-model --world-model transformer`)",
                          stacklevel=2)
            torch.manual_seed(seed)
            self.net = TransformerWorldModelNet(TransformerWorldModelConfig()).to(self.device).eval()
            self.manifest = {"untrained": True}
        self.config: TransformerWorldModelConfig = self.net.config
        self.encoder_config = DiffusionConfig.from_dict(self.config.encoder)

    @staticmethod
    def load(path: str | Path, device: str = "cpu") -> tuple[TransformerWorldModelNet, dict[str, Any]]:
        """The network and manifest of a checkpoint (built from the manifest's config, then checked).

        Raises :class:`~rodforesight.core.learning.checkpoint.CheckpointError` for a missing or corrupt
        file, a manifest that does not hold a Transformer world-model config (a GRU or policy checkpoint),
        or weights that do not fit that config."""
        from rodforesight.core.learning.checkpoint import CheckpointError, load_checkpoint, read_manifest

        manifest = read_manifest(path)
        try:
            cfg = TransformerWorldModelConfig.from_dict(manifest["config"])
            net = TransformerWorldModelNet(cfg)
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {str(path)!r} does not hold a Transformer world-model config: "
                                  f"{exc}") from None
        load_checkpoint(path, net)
        return net.to(torch.device(device)).eval(), manifest

    @classmethod
    def build_trainable(cls, profile: str = "compact", policy_checkpoint: str | None = None,
                        **overrides: Any) -> TransformerWorldModelNet:
        """The untrained network; with ``policy_checkpoint`` its encoder copies the frozen policy's encoder.

        ``overrides`` are config fields (``--set d_model=64``); an unknown one is an error naming the allowed.
        """
        from rodforesight.core.learning.checkpoint import CheckpointError, load_tensors

        cfg = TransformerWorldModelConfig.from_profile(profile, **overrides)
        state = None
        if policy_checkpoint is not None:
            tensors, manifest = load_tensors(policy_checkpoint)
            try:
                enc = DiffusionConfig.from_dict(manifest["config"])
            except (KeyError, TypeError, ValueError) as exc:
                raise CheckpointError(f"--policy {str(policy_checkpoint)!r} is not a diffusion-policy checkpoint: "
                                      f"{exc}") from None
            state = {k[len("encoder."):]: v for k, v in tensors.items() if k.startswith("encoder.")}
            if not state:
                raise CheckpointError(f"--policy {str(policy_checkpoint)!r} holds no encoder.* tensors")
            cfg = cfg.with_encoder(enc.to_dict())
        torch.manual_seed(cfg.seed)
        net = TransformerWorldModelNet(cfg)
        if state is not None:
            try:
                net.load_encoder_from(state)
            except RuntimeError as exc:
                raise CheckpointError(f"the encoder of {str(policy_checkpoint)!r} does not fit: {exc}") from None
        return net

    @classmethod
    def from_net(cls, net: TransformerWorldModelNet) -> TransformerWorldModel:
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
