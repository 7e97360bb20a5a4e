"""The behaviour-cloning network: mask encoder, Transformer over per-step queries, action head.

The two latest side + wrist label frames ``uint8 [B, T, V, H, W]`` go through the diffusion policy's mask
encoder architecture (``ObservationEncoder``) to a condition c; a token of the projected c and ``H`` learned
step queries run through a pre-norm ``nn.TransformerEncoder`` (every query attends to the condition and
to the other steps); a head maps each step to 6 numbers, squashed by tanh to the normalised box [-1, 1]
and decoded to physical units by the one-stage action box. Training batches are demonstration samples:
``frames``, ``actions`` [B, H, 6] and ``action_valid`` [B, H]; the loss is the mean squared error of the
normalised actions over the valid steps, and samples are drawn balanced over the phase strata.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.modeling import DiffusionModel, ObservationEncoder

from .configuration import TransformerBCConfig


class TransformerBCNet(nn.Module):
    """Encoder, condition token, step queries, Transformer and action head; the trainable."""

    batch_fields = ("frames", "actions", "action_valid")
    sampling = "balanced over phase"

    def __init__(self, cfg: TransformerBCConfig) -> None:
        super().__init__()
        self.config = cfg
        enc = DiffusionConfig.from_dict(cfg.encoder)
        self.encoder_config = enc
        self.encoder = ObservationEncoder(enc)
        d = cfg.d_model
        self.cond_token = nn.Linear(enc.cond_dim, d)
        self.queries = nn.Parameter(torch.randn(cfg.horizon, d) * 0.02)
        layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ff, cfg.dropout, activation="gelu", batch_first=True,
                                           norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, cfg.layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        self.head = nn.Sequential(nn.Linear(d, d), nn.Mish(), nn.Linear(d, cfg.action_dim))
        self.register_buffer("action_low", torch.tensor(cfg.action_low), persistent=False)
        self.register_buffer("action_high", torch.tensor(cfg.action_high), persistent=False)

    # the diffusion policy's normalisation by the box, applied to this network's buffers (same definitions)
    encode_actions = DiffusionModel.encode_actions
    decode_actions = DiffusionModel.decode_actions

    def forward(self, frames: Tensor) -> Tensor:
        """Normalised action sequences ``[B, H, 6]`` in [-1, 1] from label frames ``[B, T, V, H, W]``."""
        c = self.encoder(frames)
        b = c.shape[0]
        tokens = torch.cat([self.cond_token(c)[:, None], self.queries[None].expand(b, -1, -1)], 1)
        return torch.tanh(self.head(self.transformer(tokens)[:, 1:]))

    def compute_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """Mean squared error of the normalised actions over the valid steps (``generator`` is unused: the
        network is deterministic; it is part of the trainable's interface)."""
        z = self(batch["frames"])
        target = self.encode_actions(batch["actions"].float())
        valid = batch["action_valid"].float() if "action_valid" in batch else torch.ones(z.shape[:2], device=z.device)
        err = ((z.float() - target) ** 2).mean(-1)
        return (err * valid).sum() / valid.sum().clamp_min(1.0)

    def sample_weights(self, view) -> np.ndarray:
        """Per-sample weights of a demonstration-store view: each phase stratum the same total weight."""
        from rodforesight.core.learning.datasets import phase_balanced_weights

        return phase_balanced_weights(view.column("phase"))

    @torch.no_grad()
    def act(self, frames: Tensor) -> Tensor:
        """Physical action sequences ``[B, H, 6]`` (evaluation mode is the caller's)."""
        return self.decode_actions(self(frames))
