"""The Transformer world-model network: a causal Transformer over a chunk's actions.

A mask encoder (the policy's architecture, ``ObservationEncoder``) maps the two latest side + wrist
frames to a condition c; a source head estimates the current geometry y_t = s_g ⊙ f(c). The ``H`` actions
of a chunk, normalised to [-1, 1] by the Stage 2 bounds, are embedded (u_k) and given a learned step
embedding e_k; a condition token (the projected c) is prepended, and a causal pre-norm
``nn.TransformerEncoder`` runs over ``[cond, u_1 + e_1, .., u_H + e_H]``, so the output at action k sees
the condition and actions 1..k only. A delta head maps it to δ_k and y_{t+k} = y_t + s_δ ⊙ δ_k.
All candidate chunks of one observation share its condition (one encoder call per decision).

Shapes (as the GRU world model's): frames ``uint8 [B, T, V, H, W]``, chunks ``[B, K, H, 6]`` (physical
units), geometry ``[B, K, H + 1, 5]`` (index 0 = y_t). Training batches are matched-branch panels:
``frames``, ``actions`` [B, K, H, 6], source ``g`` [B, 5], ``future_g`` [B, K, H, 5], ``action_valid``
[B, K, H]. The loss is the GRU world model's (:meth:`GRUWorldModelNet.loss_terms`).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.modeling import ObservationEncoder
from rodforesight.policies.world_models.gru.modeling import GRUWorldModelNet

from .configuration import TransformerWorldModelConfig


class TransformerWorldModelNet(nn.Module):
    """Encoder, source head, action/step embeddings, causal Transformer and delta head; the trainable."""

    batch_fields = ("frames", "actions", "g", "future_g", "action_valid")

    def __init__(self, cfg: TransformerWorldModelConfig) -> None:
        super().__init__()
        self.config = cfg
        enc = DiffusionConfig.from_dict(cfg.encoder)
        if enc.horizon != cfg.horizon or enc.action_dim != cfg.action_dim:
            raise ValueError(f"the policy encoder's config has horizon {enc.horizon} and action_dim "
                             f"{enc.action_dim}; the world model has {cfg.horizon} and {cfg.action_dim}")
        self.encoder = ObservationEncoder(enc)
        c, d = enc.cond_dim, cfg.d_model
        self.source_head = nn.Sequential(nn.Linear(c, c), nn.Mish(), nn.Linear(c, cfg.geometry_dim))
        self.cond_token = nn.Linear(c, d)
        self.action_embed = nn.Sequential(nn.Linear(cfg.action_dim, d), nn.Mish(), nn.Linear(d, d))
        self.step_embed = nn.Embedding(cfg.horizon, d)
        layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ff, cfg.dropout, activation="gelu", batch_first=True,
                                           norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, cfg.layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        self.delta_head = nn.Sequential(nn.Linear(d, d), nn.Mish(), nn.Linear(d, cfg.geometry_dim))
        self.register_buffer("causal_mask", nn.Transformer.generate_square_subsequent_mask(cfg.horizon + 1),
                             persistent=False)
        self.register_buffer("g_scale", torch.tensor(cfg.g_scale), persistent=False)
        self.register_buffer("delta_scale", torch.tensor(cfg.delta_scale), persistent=False)
        self.register_buffer("action_low", torch.tensor(cfg.action_low), persistent=False)
        self.register_buffer("action_high", torch.tensor(cfg.action_high), persistent=False)

    # the GRU world model's normalisation and loss, applied to this network's buffers (same definitions)
    encode_actions = GRUWorldModelNet.encode_actions
    loss_terms = GRUWorldModelNet.loss_terms

    def rollout(self, cond: Tensor, chunks: Tensor) -> tuple[Tensor, Tensor]:
        """Source geometry ``[B, 5]`` and deltas ``[B, K, H, 5]`` (physical) from conditions ``[B, c]``."""
        b, k, h, _ = chunks.shape
        if h != self.config.horizon:
            raise ValueError(f"chunks of {h} actions; the world model was built for {self.config.horizon}")
        y0 = self.source_head(cond) * self.g_scale
        u = self.action_embed(self.encode_actions(chunks.to(cond.dtype)))
        u = u + self.step_embed(torch.arange(h, device=cond.device))[None, None]
        token = self.cond_token(cond)[:, None, None].expand(b, k, 1, -1)
        x = torch.cat([token, u], 2).reshape(b * k, h + 1, -1)
        out = self.transformer(x, mask=self.causal_mask.to(x.dtype), is_causal=True)
        delta = self.delta_head(out[:, 1:]).view(b, k, h, -1) * self.delta_scale
        return y0, delta

    def forward(self, frames: Tensor, chunks: Tensor) -> Tensor:
        """Predicted geometry ``[B, K, H + 1, 5]`` for every action of every chunk."""
        y0, delta = self.rollout(self.encoder(frames), chunks)
        return torch.cat([y0[:, None, None].expand(-1, chunks.shape[1], 1, -1), y0[:, None, None] + delta], 2)

    def compute_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """``0.5 · SmoothL1(y/s_g, g/s_g) + 1.0 · SmoothL1(δ/s_δ, Δg/s_δ)``, masked by ``action_valid``.

        Deterministic: ``generator`` is accepted for the trainer's interface and not used."""
        y0, delta = self.rollout(self.encoder(batch["frames"]), batch["actions"].float())
        g0 = batch["g"].float()[:, None, None].expand(-1, delta.shape[1], 1, -1)
        g = torch.cat([g0, batch["future_g"].float()], 2)
        source, change = self.loss_terms(y0, delta, g, batch["action_valid"])
        return self.config.source_weight * source + self.config.delta_weight * change

    def load_encoder_from(self, encoder_state: dict[str, Tensor]) -> None:
        """Initialise the mask encoder from the policy encoder's weights (names and shapes must match)."""
        self.encoder.load_state_dict(encoder_state, strict=True)

    def example_batch(self, n: int, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """A random batch of the right shapes and dtypes (benchmarks and smoke tests)."""
        enc = DiffusionConfig.from_dict(self.config.encoder)
        c = self.config
        frames = torch.randint(0, enc.n_labels, (n, enc.history, enc.views, enc.image_size, enc.image_size),
                               generator=generator, dtype=torch.uint8)
        low, high = self.action_low.cpu(), self.action_high.cpu()
        chunks = low + torch.rand((n, 8, c.horizon, c.action_dim), generator=generator) * (high - low)
        g = torch.randn((n, c.geometry_dim), generator=generator)
        future = torch.randn((n, 8, c.horizon, c.geometry_dim), generator=generator)
        valid = torch.ones((n, 8, c.horizon), dtype=torch.uint8)
        return {"frames": frames, "actions": chunks, "g": g, "future_g": future, "action_valid": valid}
