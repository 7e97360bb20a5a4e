"""Building blocks of frame-based networks: the action box normalisation and the world-model network base.

:class:`WorldModelNet` is everything a world-model network shares: the mask encoder, the source head that
estimates the current geometry y_t, the scales, the loss, encoder initialisation and a random example
batch; a subclass builds its layers and implements :meth:`WorldModelNet.deltas` (how the actions of a
chunk change the geometry). Shapes: frames ``uint8 [B, T, V, H, W]``, chunks ``[B, K, H, 6]`` (physical
units), geometry ``[B, K, H + 1, 5]`` (index 0 = y_t). Training batches are matched-branch panels:
``frames``, ``actions`` [B, K, H, 6], source ``g`` [B, 5], ``future_g`` [B, K, H, 5], ``action_valid``
[B, K, H] (steps after a transition that did not converge are left out of the loss).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rodforesight.core.errors import UserError

from .config import TransformerShape, WorldModelConfig
from .encoder import MaskEncoder


def encode_actions(a: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """Physical actions -> [-1, 1] per component of the box ``[low, high]`` (degenerate components -> 0)."""
    span = high - low
    safe = torch.where(span > 0, span, torch.ones_like(span))
    return torch.where(span > 0, 2.0 * (a - low) / safe - 1.0, torch.zeros_like(a))


def decode_actions(z: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """[-1, 1] -> physical actions of the box ``[low, high]``, clamped to it."""
    a = low + (z + 1.0) * 0.5 * (high - low)
    return torch.maximum(torch.minimum(a, high), low)


def balanced_weights(phase: np.ndarray, actions: np.ndarray, low: np.ndarray, high: np.ndarray,
                     execute: int = 4) -> np.ndarray:
    """Sampling weights of branch panels, balanced over phase and candidate diversity.

    Each phase gets the same total weight; inside a phase a panel weighs in proportion to the spread of
    its K candidates over the first ``execute`` actions (std over candidates of the actions normalised by
    the box), relative to its phase's mean and clipped to [0.25, 4], so panels whose chunks differ, where
    the world model decides something, are seen more often.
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


def transformer_stack(cfg: TransformerShape) -> nn.TransformerEncoder:
    """A pre-norm ``nn.TransformerEncoder`` (GELU, batch first, final LayerNorm) of ``cfg``'s shape."""
    layer = nn.TransformerEncoderLayer(cfg.d_model, cfg.heads, cfg.ff, cfg.dropout, activation="gelu",
                                       batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, cfg.layers, norm=nn.LayerNorm(cfg.d_model), enable_nested_tensor=False)


class WorldModelNet(nn.Module):
    """Mask encoder, source head, scales and loss of a world-model network; subclasses add :meth:`deltas`."""

    batch_fields = ("frames", "actions", "g", "future_g", "action_valid")

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        self.config = cfg
        self.encoder = MaskEncoder(cfg.encoder)
        if self.encoder.settings.action_dim != cfg.action_dim:
            raise UserError(f"the encoder's config has action_dim {self.encoder.settings.action_dim}; the world "
                             f"model has {cfg.action_dim}")
        c = self.encoder.cond_dim
        self.source_head = nn.Sequential(nn.Linear(c, c), nn.Mish(), nn.Linear(c, cfg.geometry_dim))
        self.register_buffer("g_scale", torch.tensor(cfg.g_scale), persistent=False)
        self.register_buffer("delta_scale", torch.tensor(cfg.delta_scale), persistent=False)
        self.register_buffer("action_low", torch.tensor(cfg.action_low), persistent=False)
        self.register_buffer("action_high", torch.tensor(cfg.action_high), persistent=False)

    def encode_actions(self, a: Tensor) -> Tensor:
        """Physical actions -> [-1, 1] by this network's action box."""
        return encode_actions(a, self.action_low, self.action_high)

    def deltas(self, cond: Tensor, actions: Tensor) -> Tensor:
        """Scaled changes δ ``[B, K, H, 5]`` after each action, from conditions ``[B, c]`` and normalised
        actions ``[B, K, H, 6]``; the geometry after action k is ``y_t + s_δ ⊙ δ_k``. Subclasses implement it."""
        raise NotImplementedError(f"{type(self).__name__} must implement deltas(cond, actions)")

    def rollout(self, cond: Tensor, chunks: Tensor) -> tuple[Tensor, Tensor]:
        """Source geometry ``[B, 5]`` and deltas ``[B, K, H, 5]`` (physical) from conditions ``[B, c]``."""
        if chunks.shape[2] != self.config.horizon:
            raise UserError(f"chunks of {chunks.shape[2]} actions; the world model was built for "
                             f"{self.config.horizon}")
        y0 = self.source_head(cond) * self.g_scale
        return y0, self.deltas(cond, self.encode_actions(chunks.to(cond.dtype))) * self.delta_scale

    def forward(self, frames: Tensor, chunks: Tensor) -> Tensor:
        """Predicted geometry ``[B, K, H + 1, 5]`` for every action of every chunk."""
        y0, delta = self.rollout(self.encoder(frames), chunks)
        return torch.cat([y0[:, None, None].expand(-1, chunks.shape[1], 1, -1), y0[:, None, None] + delta], 2)

    def loss_terms(self, y0: Tensor, delta: Tensor, g: Tensor, valid: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """The loss terms: SmoothL1 of y/s_g against g/s_g (all steps) and of δ/s_δ against Δg/s_δ.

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
        """``source_weight · SmoothL1(y/s_g, g/s_g) + delta_weight · SmoothL1(δ/s_δ, Δg/s_δ)``, masked by
        ``action_valid``. Deterministic: ``generator`` belongs to the trainer's interface and is not used."""
        y0, delta = self.rollout(self.encoder(batch["frames"]), batch["actions"].float())
        g0 = batch["g"].float()[:, None, None].expand(-1, delta.shape[1], 1, -1)
        g = torch.cat([g0, batch["future_g"].float()], 2)
        source, change = self.loss_terms(y0, delta, g, batch["action_valid"])
        return self.config.source_weight * source + self.config.delta_weight * change

    def load_encoder_from(self, encoder_state: dict[str, Tensor]) -> None:
        """Initialise the mask encoder from a policy encoder's weights (names and shapes must match)."""
        self.encoder.load_state_dict(encoder_state, strict=True)

    def example_batch(self, n: int, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """A random batch of the right shapes and dtypes (benchmarks and smoke tests)."""
        enc, c = self.encoder.settings, self.config
        frames = torch.randint(0, enc.n_labels, (n, enc.history, enc.views, enc.image_size, enc.image_size),
                               generator=generator, dtype=torch.uint8)
        low, high = self.action_low.cpu(), self.action_high.cpu()
        chunks = low + torch.rand((n, 8, c.horizon, c.action_dim), generator=generator) * (high - low)
        g = torch.randn((n, c.geometry_dim), generator=generator)
        future = torch.randn((n, 8, c.horizon, c.geometry_dim), generator=generator)
        valid = torch.ones((n, 8, c.horizon), dtype=torch.uint8)
        return {"frames": frames, "actions": chunks, "g": g, "future_g": future, "action_valid": valid}
