"""The diffusion policy network: mask encoder, conditional temporal U-Net 1-D with FiLM, noise schedule, DDIM.

Shapes: frames ``uint8 [B, T, V, H, W]`` (labels 0..n_labels-1; T = 2 times oldest first, V = side, wrist),
actions ``[B, horizon, 6]`` in physical units; the network works on actions encoded to [-1, 1] by the
Stage 2 bounds. The decision hot path (:meth:`DiffusionModel.sample`) computes the condition once and
the FiLM scales and biases of every block for all DDIM steps in one gemm, then runs each step's U-Net on
all proposals at once through :class:`ChannelsLastUnet` (the same weights repacked for channels-last
im2col gemms, TorchScript-traced), with the DDIM update in place. The modules' own forward stays the
training path and the reference (``sample(..., reference=True)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rodforesight.core.errors import UserError

from .configuration import DiffusionConfig

# --------------------------------------------------------------------------- noise schedule and DDIM


def squared_cosine_betas(n: int, max_beta: float = 0.999) -> Tensor:
    """The cumulative squared-cosine schedule (Nichol & Dhariwal; diffusers' ``squaredcos_cap_v2``)."""

    def alpha_bar(t: float) -> float:
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = [min(1 - alpha_bar((i + 1) / n) / alpha_bar(i / n), max_beta) for i in range(n)]
    return torch.tensor(betas, dtype=torch.float64)


class NoiseSchedule:
    """Forward noising for training and the deterministic DDIM (eta = 0) reverse process for inference.

    Matches diffusers' ``DDPMScheduler.add_noise`` and ``DDIMScheduler`` (``set_alpha_to_one=True``,
    ``steps_offset=0``, leading spacing, ``clip_sample`` to [-1, 1]) for epsilon prediction.
    """

    def __init__(self, num_train_timesteps: int, num_inference_steps: int, clip_sample: bool = True) -> None:
        self.num_train_timesteps = num_train_timesteps
        self.num_inference_steps = num_inference_steps
        self.clip_sample = clip_sample
        betas = squared_cosine_betas(num_train_timesteps)
        self.alphas_cumprod = torch.cumprod(1.0 - betas, dim=0)
        ratio = num_train_timesteps // num_inference_steps
        self.timesteps = (torch.arange(num_inference_steps) * ratio).flip(0).long()
        prev = self.timesteps - ratio
        a_t = self.alphas_cumprod[self.timesteps]
        a_prev = torch.where(prev >= 0, self.alphas_cumprod[prev.clamp(min=0)], torch.ones(()))
        # x0 = (x - sqrt(1 - a_t) eps) / sqrt(a_t);  x_prev = sqrt(a_prev) x0 + sqrt(1 - a_prev) eps
        self.c_x0_x = (1.0 / a_t.sqrt()).float()
        self.c_x0_eps = (-(1.0 - a_t).sqrt() / a_t.sqrt()).float()
        self.c_prev_x0 = a_prev.sqrt().float()
        self.c_prev_eps = (1.0 - a_prev).sqrt().float()
        self.sqrt_a = self.alphas_cumprod.sqrt().float()
        self.sqrt_1ma = (1.0 - self.alphas_cumprod).sqrt().float()
        self._ddim_coefficients: list[tuple[float, float, float, float]] | None = None

    @property
    def ddim_coefficients(self) -> list[tuple[float, float, float, float]]:
        """Per inference step ``(c_x0_x, c_x0_eps, c_prev_x0, c_prev_eps)`` as Python floats, read from the
        tensors once (so the DDIM loop indexes no tensors)."""
        if self._ddim_coefficients is None:
            self._ddim_coefficients = list(zip(self.c_x0_x.tolist(), self.c_x0_eps.tolist(),
                                               self.c_prev_x0.tolist(), self.c_prev_eps.tolist(), strict=True))
        return self._ddim_coefficients

    def add_noise(self, x0: Tensor, noise: Tensor, t: Tensor) -> Tensor:
        """``x_t = sqrt(a_t) x0 + sqrt(1 - a_t) noise`` for integer timesteps ``t [B]``."""
        s1 = self.sqrt_a.to(x0.device)[t].view(-1, *([1] * (x0.dim() - 1)))
        s2 = self.sqrt_1ma.to(x0.device)[t].view(-1, *([1] * (x0.dim() - 1)))
        return s1 * x0 + s2 * noise

    def ddim(self, eps_fn: Callable[[Tensor, int], Tensor], x: Tensor) -> Tensor:
        """Run the reverse process from noise ``x`` (overwritten in place); ``eps_fn(x, i)`` is the noise
        prediction at the ``i``-th inference step (timestep ``self.timesteps[i]``). Returns x0."""
        x0 = torch.empty_like(x)
        for i, (c_x0_x, c_x0_eps, c_prev_x0, c_prev_eps) in enumerate(self.ddim_coefficients):
            eps = eps_fn(x, i)
            torch.mul(x, c_x0_x, out=x0)
            x0.add_(eps, alpha=c_x0_eps)
            if self.clip_sample:
                x0.clamp_(-1.0, 1.0)
            torch.mul(x0, c_prev_x0, out=x)
            x.add_(eps, alpha=c_prev_eps)
        return x0 if self.num_inference_steps else x


# --------------------------------------------------------------------------- mask encoders


def _gn(channels: int, groups: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(groups, channels), channels)


class CnnEncoder(nn.Module):
    """A small CNN: stride-2 3x3 conv + GroupNorm + ReLU per stage, then a linear map to ``feature_dim``."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = cfg.n_labels
        for c in cfg.encoder_channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), _gn(c, cfg.n_groups), nn.ReLU(inplace=True)]
            c_in = c
        self.body = nn.Sequential(*layers)
        side = cfg.image_size // 2 ** len(cfg.encoder_channels)
        self.head = nn.Linear(c_in * side * side, cfg.feature_dim)

    def forward(self, x: Tensor) -> Tensor:
        """Features ``[N, feature_dim]`` of one-hot masks ``[N, n_labels, H, W]``."""
        return self.head(self.body(x).flatten(1))


class BasicBlock(nn.Module):
    """ResNet basic block with GroupNorm in place of BatchNorm."""

    def __init__(self, c_in: int, c_out: int, stride: int, groups: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.gn1 = _gn(c_out, groups)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.gn2 = _gn(c_out, groups)
        self.down = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), _gn(c_out, groups))

    def forward(self, x: Tensor) -> Tensor:
        """Residual block output."""
        y = F.relu(self.gn1(self.conv1(x)), inplace=True)
        y = self.gn2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)), inplace=True)


class ResNet18GN(nn.Module):
    """ResNet-18 (2-2-2-2 basic blocks, 64..512 channels) with GroupNorm, global average pooling and a
    linear map to ``feature_dim``; written by hand (torchvision does not import beside the CPU build)."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        g = cfg.n_groups
        self.stem = nn.Sequential(nn.Conv2d(cfg.n_labels, 64, 7, 2, 3, bias=False), _gn(64, g),
                                  nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1))
        blocks, c_in = [], 64
        for i, c in enumerate((64, 128, 256, 512)):
            blocks += [BasicBlock(c_in, c, 1 if i == 0 else 2, g), BasicBlock(c, c, 1, g)]
            c_in = c
        self.layers = nn.Sequential(*blocks)
        self.head = nn.Linear(512, cfg.feature_dim)

    def forward(self, x: Tensor) -> Tensor:
        """Features ``[N, feature_dim]`` of one-hot masks ``[N, n_labels, H, W]``."""
        return self.head(self.layers(self.stem(x)).mean(dim=(2, 3)))


class ObservationEncoder(nn.Module):
    """One mask encoder shared over views and times; adds a view and a time embedding to each feature and
    maps the concatenation of the ``T * V`` features to the ``cond_dim`` condition."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        self.n_labels = cfg.n_labels
        self.backbone = CnnEncoder(cfg) if cfg.encoder == "cnn" else ResNet18GN(cfg)
        self.view_embed = nn.Parameter(torch.randn(cfg.views, cfg.feature_dim) * 0.02)
        self.time_embed = nn.Parameter(torch.randn(cfg.history, cfg.feature_dim) * 0.02)
        n = cfg.history * cfg.views * cfg.feature_dim
        self.proj = nn.Sequential(nn.Mish(), nn.Linear(n, cfg.cond_dim))

    def forward(self, frames: Tensor) -> Tensor:
        """Condition ``[B, cond_dim]`` of label frames ``[B, T, V, H, W]`` (integers)."""
        b, t, v, h, w = frames.shape
        labels = frames.reshape(b * t * v, h, w).long().clamp_(0, self.n_labels - 1)
        onehot = F.one_hot(labels, self.n_labels).permute(0, 3, 1, 2).to(self.view_embed.dtype)
        feat = self.backbone(onehot).view(b, t, v, -1)
        feat = feat + self.view_embed[None, None] + self.time_embed[None, :, None]
        return self.proj(feat.reshape(b, -1))


# --------------------------------------------------------------------------- conditional U-Net 1-D


class SinusoidalPosEmb(nn.Module):
    """Sinusoidal embedding of the diffusion timestep."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: Tensor) -> Tensor:
        """``[N] -> [N, dim]``."""
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device) * (-math.log(10000.0) / max(half - 1, 1)))
        arg = t.float()[:, None] * freq[None]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class FastConv1d(nn.Conv1d):
    """A stride-1 Conv1d that, without autograd (inference), runs as im2col + one ``addmm``: on the tiny
    length-16 sequences of a decision this avoids oneDNN's per-call overhead; same weights, same result
    to float rounding. With autograd it is the ordinary convolution."""

    def forward(self, x: Tensor) -> Tensor:
        """``[B, C_in, L] -> [B, C_out, L]``."""
        if torch.is_grad_enabled() or self.stride != (1,) or self.dilation != (1,) or self.groups != 1:
            return super().forward(x)
        b, c, n = x.shape
        k, p = self.kernel_size[0], self.padding[0]
        if k == 1:
            cols = x.transpose(1, 2).reshape(b * n, c)
        else:
            cols = F.pad(x, (p, p)).unfold(2, k, 1).permute(0, 2, 1, 3).reshape(b * n, c * k)
        w = self.weight.reshape(self.out_channels, -1).t()
        y = torch.addmm(self.bias, cols, w) if self.bias is not None else cols @ w
        return y.view(b, n, -1).transpose(1, 2)


class Conv1dBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int) -> None:
        super().__init__(FastConv1d(c_in, c_out, kernel, padding=kernel // 2), _gn(c_out, groups), nn.Mish())


class FiLMResBlock(nn.Module):
    """Two conv blocks with a FiLM (per-channel scale and bias) from the condition between them."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.c_out = c_out
        self.block1 = Conv1dBlock(c_in, c_out, kernel, groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.residual = FastConv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: Tensor, film: Tensor) -> Tensor:
        """``x [B, c_in, L]``, ``film [B or 1, 2*c_out, 1]`` (from :meth:`film`) -> ``[B, c_out, L]``."""
        y = self.block1(x)
        y = torch.addcmul(film[:, self.c_out:], film[:, : self.c_out], y)
        return self.block2(y) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """Diffusion Policy's temporal U-Net: per level two FiLM residual blocks and a stride-2 down/up-sample,
    two middle blocks, skip connections; the FiLM input is the timestep embedding and the global condition."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        d, k, g = cfg.step_embed_dim, cfg.kernel_size, cfg.n_groups
        self.step_encoder = nn.Sequential(SinusoidalPosEmb(d), nn.Linear(d, 4 * d), nn.Mish(), nn.Linear(4 * d, d))
        cond = d + cfg.cond_dim
        chans = [cfg.action_dim, *cfg.unet_channels]
        pairs = list(zip(chans[:-1], chans[1:], strict=True))
        self.down = nn.ModuleList()
        for i, (ci, co) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([
                FiLMResBlock(ci, co, cond, k, g), FiLMResBlock(co, co, cond, k, g),
                nn.Conv1d(co, co, 3, 2, 1) if not last else nn.Identity()]))
        mid = chans[-1]
        self.mid = nn.ModuleList([FiLMResBlock(mid, mid, cond, k, g), FiLMResBlock(mid, mid, cond, k, g)])
        self.up = nn.ModuleList()
        for ci, co in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([
                FiLMResBlock(co * 2, ci, cond, k, g), FiLMResBlock(ci, ci, cond, k, g),
                nn.ConvTranspose1d(ci, ci, 4, 2, 1)]))
        start = cfg.unet_channels[0]
        self.final = nn.Sequential(Conv1dBlock(start, start, k, g), FastConv1d(start, cfg.action_dim, 1))
        self.blocks = [m for m in self.modules() if isinstance(m, FiLMResBlock)]

    def films(self, timesteps: Tensor, cond: Tensor) -> list[Tensor]:
        """FiLM parameters ``[N, 2*c, 1]`` of every residual block, in forward order, for timesteps ``[N]``
        and conditions ``[N, cond_dim]`` (one row per sample in training; one per DDIM step at inference)."""
        c = torch.cat([self.step_encoder(timesteps), cond], dim=-1)
        return [blk.film(c).unsqueeze(-1) for blk in self.blocks]

    def forward(self, x: Tensor, films: list[Tensor]) -> Tensor:
        """Noise prediction ``[B, horizon, action_dim]`` for noisy actions ``x [B, horizon, action_dim]``."""
        h = x.transpose(1, 2)
        it = iter(films)
        skips = []
        for b1, b2, down in self.down:
            h = b2(b1(h, next(it)), next(it))
            skips.append(h)
            h = down(h)
        for blk in self.mid:
            h = blk(h, next(it))
        for b1, b2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = b2(b1(h, next(it)), next(it))
            h = up(h)
        return self.final(h).transpose(1, 2)


# --------------------------------------------------------------------------- decision-time U-Net (channels-last)


def _mish(y: Tensor) -> Tensor:
    """Mish ``y * tanh(softplus(y))`` as exp, log1p and tanh, each its own (MKL-vectorised) kernel: the same
    formula as ``F.mish`` and the same numbers to float rounding, but 2-3x faster on CPU than the fused
    ``aten::mish`` kernel. Returns a new tensor."""
    e = torch.exp(y)
    e.log1p_()
    e.tanh_()
    return e.mul_(y)


class _PackedConv:
    """A ``Conv1d`` as one gemm of channels-last im2col columns ``[B*L_out, K*C_in]`` (tap-major) with the
    weight repacked to ``[K*C_in, C_out]``."""

    def __init__(self, conv: nn.Conv1d) -> None:
        if conv.dilation != (1,) or conv.groups != 1 or conv.padding_mode != "zeros" or conv.bias is None:
            raise UserError("only plain zero-padded Conv1d layers with a bias can be packed")
        w = conv.weight.detach()
        self.k, self.p, self.s = conv.kernel_size[0], int(conv.padding[0]), conv.stride[0]
        self.c_in, self.c_out = w.shape[1], w.shape[0]
        self.w = w.permute(2, 1, 0).reshape(self.k * self.c_in, self.c_out).contiguous()
        self.b = conv.bias.detach().clone()

    def out_length(self, n: int) -> int:
        """Output length for input length ``n``."""
        return (n + 2 * self.p - self.k) // self.s + 1

    def columns(self, h: Tensor, b: int, n: int) -> Tensor:
        """im2col of ``h [b, n, C_in]`` (contiguous): ``[b*L_out, K*C_in]``, tap ``j`` in columns
        ``j*C_in:(j+1)*C_in``."""
        c, k, p, s = self.c_in, self.k, self.p, self.s
        out = self.out_length(n)
        if k == 1 and s == 1 and p == 0:
            return h.reshape(b * n, c)
        xp = F.pad(h, (0, 0, p, p))
        return xp.as_strided((b, out, k * c), ((n + 2 * p) * c, s * c, 1)).reshape(b * out, k * c)

    def __call__(self, h: Tensor, b: int, n: int) -> tuple[Tensor, Tensor]:
        """``(y [b*L_out, C_out], columns)``."""
        cols = self.columns(h, b, n)
        return torch.addmm(self.b, cols, self.w), cols


class _PackedBlock:
    """:class:`Conv1dBlock` (conv -> GroupNorm -> Mish) on channels-last ``[b, n, C]`` activations; the
    GroupNorm runs on a channels-last 4-D view, so no transpose is ever copied."""

    def __init__(self, block: Conv1dBlock) -> None:
        conv, gn, _ = block
        self.conv = _PackedConv(conv)
        if self.conv.s != 1 or 2 * self.conv.p != self.conv.k - 1:
            raise UserError("a conv block must keep the length (stride 1, padding kernel // 2)")
        self.groups, self.eps = gn.num_groups, gn.eps
        self.gamma, self.beta = gn.weight.detach().clone(), gn.bias.detach().clone()

    def __call__(self, h: Tensor, b: int, n: int) -> tuple[Tensor, Tensor]:
        """``(mish(gn(conv(h))) [b, n, C_out], the conv's im2col columns)``."""
        y, cols = self.conv(h, b, n)
        c = self.conv.c_out
        y = F.group_norm(y.as_strided((b, c, n, 1), (n * c, 1, c, c)), self.groups, self.gamma, self.beta, self.eps)
        return _mish(y.permute(0, 2, 3, 1).reshape(b, n, c)), cols


class _PackedResBlock:
    """:class:`FiLMResBlock`; its FiLM scale and bias are columns ``offset + [0, C)`` and
    ``offset + [C, 2C)`` of the step's FiLM row, and a 1x1 residual conv reads the centre tap's columns of
    the first conv's im2col (no second copy of the input)."""

    def __init__(self, block: FiLMResBlock, offset: int) -> None:
        self.block1, self.block2 = _PackedBlock(block.block1), _PackedBlock(block.block2)
        self.c, self.offset = block.c_out, offset
        self.residual = None if isinstance(block.residual, nn.Identity) else _PackedConv(block.residual)
        if self.residual is not None and (self.residual.k, self.residual.s, self.residual.p) != (1, 1, 0):
            raise UserError("the residual of a FiLM block must be a 1x1 conv")
        conv = self.block1.conv
        self.centre = slice(conv.p * conv.c_in, (conv.p + 1) * conv.c_in)

    def __call__(self, h: Tensor, film: Tensor, b: int, n: int) -> Tensor:
        """``h [b, n, C_in]``, ``film [1, 1, total]`` -> ``[b, n, C_out]``."""
        y, cols = self.block1(h, b, n)
        c, o = self.c, self.offset
        y = torch.addcmul(film[..., o + c: o + 2 * c], film[..., o: o + c], y)
        y, _ = self.block2(y, b, n)
        if self.residual is None:
            return y.add_(h)
        r = torch.addmm(self.residual.b, cols[:, self.centre], self.residual.w)
        return y.add_(r.view(b, n, c))


class _PackedUpsample:
    """``ConvTranspose1d(C, C', 4, stride=2, padding=1)`` as one gemm of k=3 im2col columns
    ``[x[m-1], x[m], x[m+1]]``: output ``2m`` takes taps 3 and 1, output ``2m+1`` taps 2 and 0, so the
    ``[b*n, 2C']`` product is the ``[b, 2n, C']`` output as it lies in memory."""

    def __init__(self, up: nn.ConvTranspose1d) -> None:
        if (up.kernel_size, up.stride, up.padding, up.output_padding, up.dilation, up.groups) != (
                (4,), (2,), (1,), (0,), (1,), 1) or up.bias is None:
            raise UserError("only ConvTranspose1d(kernel 4, stride 2, padding 1) with a bias can be packed")
        w = up.weight.detach()  # [C_in, C_out, 4]
        zero = torch.zeros_like(w[:, :, 0])
        even = torch.cat([w[:, :, 3], w[:, :, 1], zero], 0)
        odd = torch.cat([zero, w[:, :, 2], w[:, :, 0]], 0)
        self.w = torch.cat([even, odd], 1).contiguous()
        self.b = up.bias.detach().repeat(2)
        self.c_in, self.c_out = w.shape[0], w.shape[1]

    def __call__(self, h: Tensor, b: int, n: int) -> Tensor:
        """``h [b, n, C_in]`` -> ``[b, 2n, C_out]``."""
        c = self.c_in
        cols = F.pad(h, (0, 0, 1, 1)).as_strided((b, n, 3 * c), ((n + 2) * c, c, 1)).reshape(b * n, 3 * c)
        return torch.addmm(self.b, cols, self.w).view(b, 2 * n, self.c_out)


class ChannelsLastUnet(nn.Module):
    """The decision-time forward of a :class:`ConditionalUnet1D` for a fixed batch (proposal count).

    Same weights and the same arithmetic as the module's forward, reorganised for tiny CPU tensors:
    activations stay channels-last ``[B, L, C]`` (the layout of the action chunk itself, so the input and
    output need no transpose), every convolution is one ``addmm`` over tap-major im2col columns, the
    transposed convolution is one ``addmm`` too, GroupNorm runs on a channels-last view, Mish runs as
    three vectorised unary kernels, and all FiLM scales and biases of a DDIM step are one row of a table
    computed once per decision (:meth:`films`). The weights are copied at construction: rebuild after the
    module's parameters change (:class:`DiffusionModel` does, keyed on the parameters' versions).
    Batch and horizon are fixed so that every shape is a Python constant (the forward traces to a graph
    without shape arithmetic).
    """

    def __init__(self, unet: ConditionalUnet1D, batch: int, horizon: int) -> None:
        super().__init__()
        self.batch, self.horizon = int(batch), int(horizon)
        linears = [blk.film[1] for blk in unet.blocks]
        self.film_w = torch.cat([lin.weight.detach() for lin in linears], 0)
        self.film_b = torch.cat([lin.bias.detach() for lin in linears], 0)
        offsets = [sum(lin.out_features for lin in linears[:i]) for i in range(len(linears))]
        blocks = iter([_PackedResBlock(blk, off) for blk, off in zip(unet.blocks, offsets, strict=True)])
        self.down = [(next(blocks), next(blocks), None if isinstance(dn, nn.Identity) else _PackedConv(dn))
                     for _, _, dn in unet.down]
        self.mid = [next(blocks) for _ in unet.mid]
        self.up = [(next(blocks), next(blocks), _PackedUpsample(up)) for _, _, up in unet.up]
        self.final, self.out = _PackedBlock(unet.final[0]), _PackedConv(unet.final[1])
        self.step_encoder = unet.step_encoder

    def films(self, timesteps: Tensor, cond: Tensor) -> Tensor:
        """The FiLM table ``[N, 1, 1, total]`` for timesteps ``[N]`` and conditions ``[N, cond_dim]``: one
        ``[1, 1, total]`` row per DDIM step, every block's scale and bias side by side."""
        c = torch.cat([self.step_encoder(timesteps), cond], dim=-1)
        return F.linear(F.mish(c), self.film_w, self.film_b)[:, None, None]

    def forward(self, x: Tensor, film: Tensor) -> Tensor:
        """Noise prediction ``[B, horizon, action_dim]`` for ``x [B, horizon, action_dim]`` and one FiLM row
        ``[1, 1, total]`` of :meth:`films`."""
        b, n = self.batch, self.horizon
        h, skips = x, []
        for r1, r2, down in self.down:
            h = r2(r1(h, film, b, n), film, b, n)
            skips.append(h)
            if down is not None:
                y, _ = down(h, b, n)
                n = down.out_length(n)
                h = y.view(b, n, down.c_out)
        for r in self.mid:
            h = r(h, film, b, n)
        for r1, r2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=-1)
            h = up(r2(r1(h, film, b, n), film, b, n), b, n)
            n *= 2
        h, _ = self.final(h, b, n)
        y, _ = self.out(h, b, n)
        return y.view(b, n, self.out.c_out)


# --------------------------------------------------------------------------- the policy network


class DiffusionModel(nn.Module):
    """Observation encoder + conditional U-Net + schedule; the trainable of the diffusion policy.

    Implements the learning room's trainable interface: ``config`` (a dataclass with ``to_dict``),
    :meth:`compute_loss` on a batch dict and :meth:`sample_batch_shapes`.
    """

    batch_fields = ("frames", "actions")

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        self.config = cfg
        self.encoder = ObservationEncoder(cfg)
        self.unet = ConditionalUnet1D(cfg)
        self.schedule = NoiseSchedule(cfg.num_train_timesteps, cfg.num_inference_steps, cfg.clip_sample)
        low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
        self.register_buffer("action_low", low, persistent=False)
        self.register_buffer("action_high", high, persistent=False)
        self._step_t = self.schedule.timesteps.clone()
        self._plans: dict[tuple, tuple] = {}

    # ---------------------------------------------------------------- normalisation
    def encode_actions(self, a: Tensor) -> Tensor:
        """Physical actions -> [-1, 1] per component (degenerate components -> 0)."""
        span = self.action_high - self.action_low
        safe = torch.where(span > 0, span, torch.ones_like(span))
        return torch.where(span > 0, 2.0 * (a - self.action_low) / safe - 1.0, torch.zeros_like(a))

    def decode_actions(self, z: Tensor) -> Tensor:
        """[-1, 1] -> physical actions, clamped to the bounds (axial motion only into the hole)."""
        a = self.action_low + (z + 1.0) * 0.5 * (self.action_high - self.action_low)
        return torch.maximum(torch.minimum(a, self.action_high), self.action_low)

    # ---------------------------------------------------------------- training
    def compute_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None, *,
                     noise: Tensor | None = None, timesteps: Tensor | None = None) -> Tensor:
        """``||eps_theta(A_tau, c, tau) - eps||^2`` with tau uniform over the training steps and eps ~ N(0, I)
        drawn from ``generator`` (or the given ``noise`` and ``timesteps``)."""
        frames, actions = batch["frames"], batch["actions"]
        x0 = self.encode_actions(actions.float())
        b = x0.shape[0]
        dev = x0.device
        if noise is None:
            noise = torch.randn(x0.shape, generator=generator, device=dev)
        t = timesteps
        if t is None:
            t = torch.randint(0, self.config.num_train_timesteps, (b,), generator=generator, device=dev)
        xt = self.schedule.add_noise(x0, noise, t)
        cond = self.encoder(frames)
        pred = self.unet(xt, self.unet.films(t, cond))
        return F.mse_loss(pred.float(), noise)

    def example_batch(self, n: int, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """A random batch of the right shapes and dtypes (benchmarks and smoke tests)."""
        c = self.config
        frames = torch.randint(0, c.n_labels, (n, c.history, c.views, c.image_size, c.image_size),
                               generator=generator, dtype=torch.uint8)
        low, high = self.action_low.cpu(), self.action_high.cpu()
        actions = low + torch.rand((n, c.horizon, c.action_dim), generator=generator) * (high - low)
        return {"frames": frames, "actions": actions}

    # ---------------------------------------------------------------- inference
    def _weights_version(self) -> tuple[int, ...]:
        """Changes whenever a U-Net parameter is replaced or updated in place (training, loading)."""
        return tuple(v for p in self.unet.parameters() for v in (id(p), p._version))

    def decision_unet(self, batch: int, traced: bool = True) -> tuple[ChannelsLastUnet, Callable] | None:
        """The :class:`ChannelsLastUnet` for ``batch`` proposals and the callable that runs it: its
        TorchScript trace (no compiler needed, so it works wherever torch runs; one graph without Python
        or shape arithmetic per step) or, if ``traced`` is off or tracing fails, the plan itself. Cached
        per batch, device and dtype; rebuilt when the weights change. ``None`` for a U-Net the plan cannot
        express (then the modules' forward runs)."""
        p = next(self.unet.parameters())
        key = (int(batch), p.device.type, p.device.index, p.dtype, bool(traced))
        version = self._weights_version()
        hit = self._plans.get(key)
        if hit is not None and hit[0] == version:
            return hit[1]
        with torch.inference_mode(False), torch.no_grad():
            try:
                plan = ChannelsLastUnet(self.unet, batch, self.config.horizon)
            except ValueError:
                self._plans[key] = (version, None)
                return None
            run: Callable[[Tensor, Tensor], Tensor] = plan
            if traced:
                x = torch.zeros(batch, self.config.horizon, self.config.action_dim, device=p.device, dtype=p.dtype)
                film = torch.zeros(1, 1, plan.film_w.shape[0], device=p.device, dtype=p.dtype)
                try:
                    import warnings

                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        run = torch.jit.trace(plan, (x, film), check_trace=False)
                except Exception:  # noqa: BLE001 - tracing is an optimisation; the plan gives the same numbers
                    run = plan
        self._plans[key] = (version, (plan, run))
        return plan, run

    def train(self, mode: bool = True) -> DiffusionModel:
        """Switch mode; cached decision-time plans are dropped (they are rebuilt on the next decision)."""
        self._plans = {}
        return super().train(mode)

    def _apply(self, fn: Callable, *args, **kwargs) -> DiffusionModel:  # .to(), .cuda(), .half(), ...
        self._plans = {}
        return super()._apply(fn, *args, **kwargs)

    def __getstate__(self) -> dict:
        """Pickle / deepcopy without the cached plans (TorchScript traces do not pickle; a copy rebuilds
        its own)."""
        state = dict(self.__dict__)
        state["_plans"] = {}
        return state

    @torch.inference_mode()
    def sample(self, frames: Tensor, noise: Tensor, traced: bool = True, reference: bool = False) -> Tensor:
        """Physical chunks ``[K, horizon, action_dim]`` for one observation ``frames [T, V, H, W]`` from the
        initial noise ``[K, horizon, action_dim]`` (consumed).

        The decision hot path: the condition once, the FiLM table of all DDIM steps in one gemm, then per
        step one call of the cached :class:`ChannelsLastUnet` on all K proposals (its TorchScript trace
        if ``traced``, else the same ops one by one: identical numbers) and the DDIM update in place.
        ``reference=True`` (or a model in training mode): the modules' own forward instead, the
        straightforward implementation; the two agree to float rounding."""
        cond = self.encoder(frames[None])
        steps = self._step_t.to(cond.device)
        fast = None if reference or self.training else self.decision_unet(noise.shape[0], traced)
        if fast is not None:
            plan, run = fast
            table = plan.films(steps, cond.expand(len(steps), -1))
            # the trace runs as recorded: TorchScript's optimising executor would split each addmm into
            # mm + add (other rounding), so traced and op-by-op results would differ
            with torch.jit.optimized_execution(False):
                x0 = self.schedule.ddim(lambda x, i: run(x, table[i]), noise)
        else:
            films = self.unet.films(steps, cond.expand(len(steps), -1))
            per_step = [[f[i: i + 1] for f in films] for i in range(len(steps))]
            x0 = self.schedule.ddim(lambda x, i: self.unet(x, per_step[i]), noise)
        return self.decode_actions(x0)


def parameter_counts(model: DiffusionModel) -> dict[str, int]:
    """Parameters of the encoder, the U-Net and the total."""
    enc = sum(p.numel() for p in model.encoder.parameters())
    unet = sum(p.numel() for p in model.unet.parameters())
    return {"encoder": enc, "unet": unet, "total": enc + unet}
