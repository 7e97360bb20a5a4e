"""The anchored world model network: rigid-rod kinematics from the perception estimate, plus a learned residual.

The source y_t is the perception estimate ê_t of the latest frame (``fused``: plus a correction from the
frames' condition and ê_t, zero at initialisation; ``learned``: the source head's estimate from the frames,
as the GRU's, in place of ê_t). The change after action k is the rigid lever's
(exact in free space: a rigid rod held at the grasp centre, moved by each action from ê_t) plus a residual
from a GRU over the action embedding, the condition, the step embedding and the rigid prior's own change,
so the network learns only what contact and bending add. The residual's output layer starts at zero, so
an untrained network is the rigid lever. Batches add ``estimate`` [B, 5] and ``lever_mm`` [B] to the
matched-branch panel fields (:class:`~rodforesight.sdk.WorldModelNet`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from rodforesight.core.errors import UserError
from rodforesight.sdk import WorldModelNet, balanced_weights

from .configuration import AnchoredWorldModelConfig


def _rotation(rotvec: Tensor) -> Tensor:
    """Rodrigues' formula: rotation vectors ``[..., 3]`` (rad) to matrices ``[..., 3, 3]``."""
    th = rotvec.norm(dim=-1, keepdim=True)[..., None]
    x, y, z = rotvec.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).view(*rotvec.shape[:-1], 3, 3)
    small = th < 1e-8
    ths = torch.where(small, torch.ones_like(th), th)
    a = torch.where(small, 1.0 - th**2 / 6.0, torch.sin(ths) / ths)
    b = torch.where(small, 0.5 - th**2 / 24.0, (1.0 - torch.cos(ths)) / ths**2)
    return torch.eye(3, dtype=rotvec.dtype, device=rotvec.device) + a * k + b * (k @ k)


def rigid_lever(g0: Tensor, chunks: Tensor, lever_mm: Tensor) -> Tensor:
    """Geometry ``[B, K, H, 5]`` after each action of chunks ``[B, K, H, 6]`` (mm, °) for a rigid rod held at
    the grasp centre, ``lever_mm`` [B] behind its tip, from ``g0`` [B, 5] = (x, z, d, θx, θz); the tip moves
    by Δp + R·lever − lever and the axis turns by R (the ``rigid-lever`` reference, batched)."""
    b, k, h, _ = chunks.shape
    g0 = g0.to(chunks.dtype)
    tip = torch.stack([g0[:, 0], g0[:, 2], g0[:, 1]], -1)[:, None].expand(b, k, 3)
    tx, tz = torch.deg2rad(g0[:, 3]), torch.deg2rad(g0[:, 4])
    axis = torch.stack([-torch.tan(tz), torch.ones_like(tx), torch.tan(tx)], -1)
    axis = (axis / axis.norm(dim=-1, keepdim=True))[:, None].expand(b, k, 3)
    lever = lever_mm.to(chunks.dtype)[:, None, None]
    rot = _rotation(torch.deg2rad(chunks[..., 3:]))  # [B, K, H, 3, 3]
    out = []
    for j in range(h):
        arm = lever * axis
        tip = tip + chunks[:, :, j, :3] + (rot[:, :, j] @ arm[..., None])[..., 0] - arm
        axis = (rot[:, :, j] @ axis[..., None])[..., 0]
        theta_x = torch.rad2deg(torch.atan2(axis[..., 2], axis[..., 1]))
        theta_z = torch.rad2deg(torch.atan2(-axis[..., 0], axis[..., 1]))
        out.append(torch.stack([tip[..., 0], tip[..., 2], tip[..., 1], theta_x, theta_z], -1))
    return torch.stack(out, 2)


class AnchoredWorldModelNet(WorldModelNet):
    """Source from the estimate (optionally corrected), change = rigid lever + GRU residual; the trainable."""

    batch_fields = (*WorldModelNet.batch_fields, "estimate", "lever_mm")
    sampling = "balanced over phase and candidate diversity"

    def __init__(self, cfg: AnchoredWorldModelConfig) -> None:
        super().__init__(cfg)
        c, e, h, d = self.encoder.cond_dim, cfg.embed_dim, cfg.hidden, cfg.geometry_dim
        self.correction = nn.Sequential(nn.Linear(c + d, c), nn.Mish(), nn.Linear(c, d))
        self.h0 = nn.Sequential(nn.Linear(c + d, h), nn.Tanh())
        self.action_embed = nn.Sequential(nn.Linear(cfg.action_dim + d, e), nn.Mish(), nn.Linear(e, e))
        self.cond_proj = nn.Linear(c, e)
        self.step_embed = nn.Embedding(cfg.horizon, e)
        self.gru = nn.GRU(e, h, batch_first=True)
        self.residual_head = nn.Sequential(nn.Linear(h, h), nn.Mish(), nn.Linear(h, d))
        for head in (self.correction[-1], self.residual_head[-1]):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def rollout(self, cond: Tensor, chunks: Tensor, estimate: Tensor | None = None,
                lever_mm: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Source geometry ``[B, 5]`` and changes ``[B, K, H, 5]`` (physical units) from conditions ``[B, c]``,
        the estimate ``[B, 5]`` (None: the source head's estimate from the frames, as the GRU's) and the
        grasp lever ``[B]`` (None or NaN: the config's)."""
        cfg = self.config
        if chunks.shape[2] != cfg.horizon:
            raise UserError(f"chunks of {chunks.shape[2]} actions; the world model was built for {cfg.horizon}")
        chunks = chunks.to(cond.dtype)
        if cfg.source == "learned" or estimate is None:
            est = self.source_head(cond) * self.g_scale
        else:
            est = estimate.to(cond.dtype)
        lever_mm = self._lever(lever_mm, est)
        est_n = est / self.g_scale
        prior = rigid_lever(est.detach(), chunks, lever_mm) - est.detach()[:, None, None]
        y0 = est
        if cfg.source == "fused":
            y0 = est + self.correction(torch.cat([cond, est_n], -1)) * self.g_scale
        if not cfg.residual:
            return y0, prior
        b, k, h, _ = chunks.shape
        x = self.action_embed(torch.cat([self.encode_actions(chunks), prior / self.delta_scale], -1))
        x = x + self.cond_proj(cond)[:, None, None] + self.step_embed.weight[:h][None, None]
        h0 = self.h0(torch.cat([cond, est_n], -1))[:, None].expand(b, k, -1).reshape(1, b * k, -1).contiguous()
        out, _ = self.gru(x.reshape(b * k, h, -1), h0)
        return y0, prior + self.residual_head(out).view(b, k, h, -1) * self.delta_scale

    def forward(self, frames: Tensor, chunks: Tensor, estimate: Tensor | None = None,
                lever_mm: Tensor | None = None) -> Tensor:
        """Predicted geometry ``[B, K, H + 1, 5]`` for every action of every chunk, from the frames, the
        estimate ``[B, 5]`` of the latest one (None: the source head's) and the grasp lever ``[B]``."""
        y0, delta = self.rollout(self.encoder(frames), chunks, estimate, lever_mm)
        return torch.cat([y0[:, None, None].expand(-1, chunks.shape[1], 1, -1), y0[:, None, None] + delta], 2)

    def _lever(self, lever_mm: Tensor | None, like: Tensor) -> Tensor:
        default = torch.full(like.shape[:1], float(self.config.lever_mm), dtype=like.dtype, device=like.device)
        if lever_mm is None:
            return default
        lever = lever_mm.to(like.dtype).reshape(-1)
        return torch.where(torch.isfinite(lever), lever, default)

    def compute_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """The world-model loss (:meth:`~rodforesight.sdk.WorldModelNet.loss_terms`) of the anchored rollout;
        a panel without an estimate starts from the true source (none of a branch store has)."""
        g_src = batch["g"].float()
        est = batch["estimate"].float()
        est = torch.where(torch.isfinite(est), est, g_src)
        y0, delta = self.rollout(self.encoder(batch["frames"]), batch["actions"].float(), est, batch["lever_mm"])
        g = torch.cat([g_src[:, None, None].expand(-1, delta.shape[1], 1, -1), batch["future_g"].float()], 2)
        source, change = self.loss_terms(y0, delta, g, batch["action_valid"])
        return self.config.source_weight * source + self.config.delta_weight * change

    def example_batch(self, n: int, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """A random batch of the right shapes and dtypes, with estimates near the source and the default lever."""
        batch = super().example_batch(n, generator)
        batch["estimate"] = batch["g"] + 0.1 * torch.randn(batch["g"].shape, generator=generator)
        batch["lever_mm"] = torch.full((n,), float(self.config.lever_mm))
        return batch

    def sample_weights(self, view) -> np.ndarray:
        """Per-panel sampling weights of a branch-store view (:func:`~rodforesight.sdk.balanced_weights`)."""
        return balanced_weights(view.column("phase"), view.column("actions"), self.action_low.cpu().numpy(),
                                self.action_high.cpu().numpy())
