"""The GRU world model network (paper Sec. world model).

A mask encoder (the policy's architecture) maps the two latest side + wrist frames to a condition c; a
source head estimates the current geometry y_t; a hidden-state initialiser h_0(c); for each action k of
a chunk a GRU of ``hidden`` units steps h_k = f(h_{k-1}, u_k + v_t + e_k) with the action embedding u_k,
the projected condition v_t and a step embedding e_k; a delta decoder gives y_{t+k+1} = y_t + δ_k.
All candidate chunks of one observation share its condition (one encoder call per decision).

Shapes: frames ``uint8 [B, T, V, H, W]``, chunks ``[B, K, H, 6]`` (physical units), geometry
``[B, K, H + 1, 5]`` (index 0 = y_t). Training batches are matched-branch panels (a branch store row):
``frames``, ``actions`` [B, K, H, 6], source ``g`` [B, 5], ``future_g`` [B, K, H, 5] and ``action_valid``
[B, K, H] (steps after a transition that did not converge are left out of the loss).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.modeling import ObservationEncoder

from .configuration import GRUWorldModelConfig


def balanced_weights(phase: np.ndarray, actions: np.ndarray, low: np.ndarray, high: np.ndarray,
                     execute: int = 4) -> np.ndarray:
    """Sampling weights of branch panels, balanced over phase and candidate diversity.

    Each phase gets the same total weight; inside a phase a panel weighs in proportion to the spread of
    its K candidates over the first ``execute`` actions (std over candidates of the actions normalised by
    the Stage 2 bounds), relative to its phase's mean and clipped to [0.25, 4], so panels whose chunks
    differ, where the world model decides something, are seen more often.
    """
    phase = np.asarray(phase).reshape(-1)
    a = np.asarray(actions, dtype=float)[:, :, :execute]
    span = np.where(high - low > 0, high - low, 1.0)
    spread = ((a - low) / span).std(axis=1).mean(axis=(1, 2))
    w = np.empty(len(phase))
    for p in np.unique(phase):
        m = phase == p
        rel = spread[m] / max(spread[m].mean(), 1e-12)
        w[m] = np.clip(rel, 0.25, 4.0) / m.sum()
    return w / w.sum()


class GRUWorldModelNet(nn.Module):
    """Encoder, source head, hidden initialiser, GRU and delta decoder; the world model's trainable."""

    batch_fields = ("frames", "actions", "g", "future_g", "action_valid")
    sampling = "balanced over phase and candidate diversity"

    def __init__(self, cfg: GRUWorldModelConfig) -> None:
        super().__init__()
        self.config = cfg
        enc = DiffusionConfig.from_dict(cfg.encoder)
        self.encoder = ObservationEncoder(enc)
        c, e, h = enc.cond_dim, cfg.embed_dim, cfg.hidden
        self.source_head = nn.Sequential(nn.Linear(c, c), nn.Mish(), nn.Linear(c, cfg.geometry_dim))
        self.h0 = nn.Sequential(nn.Linear(c, h), nn.Tanh())
        self.action_embed = nn.Sequential(nn.Linear(cfg.action_dim, e), nn.Mish(), nn.Linear(e, e))
        self.cond_proj = nn.Linear(c, e)
        self.step_embed = nn.Embedding(cfg.horizon, e)
        self.gru = nn.GRU(e, h, batch_first=True)
        self.delta_head = nn.Sequential(nn.Linear(h, h), nn.Mish(), nn.Linear(h, cfg.geometry_dim))
        self.register_buffer("g_scale", torch.tensor(cfg.g_scale), persistent=False)
        self.register_buffer("delta_scale", torch.tensor(cfg.delta_scale), persistent=False)
        self.register_buffer("action_low", torch.tensor(cfg.action_low), persistent=False)
        self.register_buffer("action_high", torch.tensor(cfg.action_high), persistent=False)

    def encode_actions(self, a: Tensor) -> Tensor:
        """Physical actions -> [-1, 1] per component (degenerate components -> 0)."""
        span = self.action_high - self.action_low
        safe = torch.where(span > 0, span, torch.ones_like(span))
        return torch.where(span > 0, 2.0 * (a - self.action_low) / safe - 1.0, torch.zeros_like(a))

    def rollout(self, cond: Tensor, chunks: Tensor) -> tuple[Tensor, Tensor]:
        """Source geometry ``[B, 5]`` and deltas ``[B, K, H, 5]`` (physical) from conditions ``[B, c]``."""
        b, k, h, _ = chunks.shape
        y0 = self.source_head(cond) * self.g_scale
        u = self.action_embed(self.encode_actions(chunks.to(cond.dtype)))
        steps = torch.arange(h, device=cond.device)
        x = u + self.cond_proj(cond)[:, None, None] + self.step_embed(steps)[None, None]
        h0 = self.h0(cond)[:, None].expand(b, k, -1).reshape(1, b * k, -1).contiguous()
        out, _ = self.gru(x.reshape(b * k, h, -1), h0)
        delta = self.delta_head(out).view(b, k, h, -1) * self.delta_scale
        return y0, delta

    def forward(self, frames: Tensor, chunks: Tensor) -> Tensor:
        """Predicted geometry ``[B, K, H + 1, 5]`` for every action of every chunk."""
        y0, delta = self.rollout(self.encoder(frames), chunks)
        return torch.cat([y0[:, None, None].expand(-1, chunks.shape[1], 1, -1), y0[:, None, None] + delta], 2)

    def sample_weights(self, view) -> np.ndarray:
        """Per-panel sampling weights of a branch-store view (:func:`balanced_weights`)."""
        return balanced_weights(view.column("phase"), view.column("actions"), self.action_low.cpu().numpy(),
                                self.action_high.cpu().numpy())

    def loss_terms(self, y0: Tensor, delta: Tensor, g: Tensor, valid: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Paper loss terms: SmoothL1 of y/s_g against g/s_g (all steps) and of δ/s_δ against Δg/s_δ.

        ``g`` is the true geometry ``[B, K, H + 1, 5]``; ``valid`` ``[B, K, H]`` masks steps out."""
        k = g.shape[1]
        y = torch.cat([y0[:, None, None].expand(-1, k, 1, -1), y0[:, None, None] + delta], 2)
        src = F.smooth_l1_loss(y / self.g_scale, g / self.g_scale, reduction="none").mean(-1)
        true_delta = g[:, :, 1:] - g[:, :, :1]
        chg = F.smooth_l1_loss(delta / self.delta_scale, true_delta / self.delta_scale, reduction="none").mean(-1)
        if valid is None:
            return src.mean(), chg.mean()
        w = valid.to(chg.dtype)
        w_src = torch.cat([torch.ones_like(w[..., :1]), w], -1)
        return (src * w_src).sum() / w_src.sum(), (chg * w).sum() / w.sum().clamp_min(1.0)

    def compute_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """``0.5 · SmoothL1(y/s_g, g/s_g) + 1.0 · SmoothL1(δ/s_δ, Δg/s_δ)`` over all 16 steps of every branch."""
        y0, delta = self.rollout(self.encoder(batch["frames"]), batch["actions"].float())
        g0 = batch["g"].float()[:, None, None].expand(-1, delta.shape[1], 1, -1)
        g = torch.cat([g0, batch["future_g"].float()], 2)
        source, change = self.loss_terms(y0, delta, g, batch["action_valid"])
        return self.config.source_weight * source + self.config.delta_weight * change

    def load_encoder_from(self, encoder_state: dict[str, Tensor]) -> None:
        """Initialise the mask encoder from the policy encoder's weights (shapes must match)."""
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
