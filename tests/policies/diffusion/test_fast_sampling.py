"""The decision hot path (channels-last U-Net plan, TorchScript-traced) against a straightforward reference.

The reference below is written from the architecture's definition, independently of ``modeling.py``'s
forward code: ``F.conv1d`` / ``F.group_norm`` / ``F.mish`` / ``F.conv_transpose1d`` on ``[B, C, L]``
tensors with the modules' weights, per-block FiLM linears, and DDIM written from its formulas with the
schedule's ``alphas_cumprod``.
"""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from diffusion_fixtures import TASK, rendered_history, synthetic_samples, tiny_config
from torch import nn

from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.modeling import ChannelsLastUnet, DiffusionModel
from rodforesight.policies.diffusion.policy import DiffusionPolicy
from rodforesight.sdk.frames import observation_frames

# ----------------------------------------------------------------------------- the straightforward reference


def _conv(x, conv):
    return F.conv1d(x, conv.weight, conv.bias, stride=conv.stride, padding=conv.padding)


def _block(x, block):  # Conv1d -> GroupNorm -> Mish
    conv, gn, _ = block
    return F.mish(F.group_norm(_conv(x, conv), gn.num_groups, gn.weight, gn.bias, gn.eps))


def _res(x, blk, film):  # film [N, 2C, 1]: scale then bias
    c = blk.c_out
    y = film[:, :c] * _block(x, blk.block1) + film[:, c:]
    r = x if isinstance(blk.residual, nn.Identity) else _conv(x, blk.residual)
    return _block(y, blk.block2) + r


def reference_unet(unet, x, films):
    """Noise prediction ``[B, H, A]`` of ``x [B, H, A]`` with per-block FiLM ``[N, 2C, 1]``."""
    h, it, skips = x.transpose(1, 2), iter(films), []
    for b1, b2, down in unet.down:
        h = _res(_res(h, b1, next(it)), b2, next(it))
        skips.append(h)
        if not isinstance(down, nn.Identity):
            h = _conv(h, down)
    for blk in unet.mid:
        h = _res(h, blk, next(it))
    for b1, b2, up in unet.up:
        h = torch.cat([h, skips.pop()], dim=1)
        h = _res(_res(h, b1, next(it)), b2, next(it))
        h = F.conv_transpose1d(h, up.weight, up.bias, stride=up.stride, padding=up.padding)
    h = _block(h, unet.final[0])
    return _conv(h, unet.final[1]).transpose(1, 2)


def reference_films(model, cond, t: int):
    """Per-block FiLM ``[1, 2C, 1]`` at training timestep ``t`` (sinusoidal embedding, MLP, Mish, linear)."""
    unet, dtype = model.unet, cond.dtype
    d = model.config.step_embed_dim
    half = d // 2
    freq = torch.exp(torch.arange(half, dtype=dtype) * (-math.log(10000.0) / max(half - 1, 1)))
    arg = torch.tensor([float(t)], dtype=dtype)[:, None] * freq[None]
    emb = torch.cat([arg.sin(), arg.cos()], dim=-1)
    _, lin1, mish, lin2 = unet.step_encoder
    c = torch.cat([lin2(mish(lin1(emb))), cond], dim=-1)
    return [blk.film[1](F.mish(c)).unsqueeze(-1) for blk in unet.blocks]


def reference_sample(model, frames, noise, dtype=torch.float32):
    """DDIM (eta 0, clip to [-1, 1]) from its formulas, all in ``dtype``; physical chunks ``[K, H, A]``."""
    m = model if dtype == torch.float32 else copy.deepcopy(model).to(dtype)
    s = m.schedule
    ratio = s.num_train_timesteps // s.num_inference_steps
    ac = s.alphas_cumprod.to(dtype)
    with torch.no_grad():
        cond = m.encoder(frames[None])
        x, x0 = noise.to(dtype).clone(), None
        for t in s.timesteps.tolist():
            eps = reference_unet(m.unet, x, reference_films(m, cond, t))
            a_t = ac[t]
            a_prev = ac[t - ratio] if t - ratio >= 0 else torch.ones((), dtype=dtype)
            x0 = ((x - (1 - a_t).sqrt() * eps) / a_t.sqrt()).clamp(-1.0, 1.0)
            x = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
        low, high = m.action_low.to(dtype), m.action_high.to(dtype)
        return (low + (x0 + 1.0) * 0.5 * (high - low)).clamp(low, high).float()


def policy_noise(cfg: DiffusionConfig, k: int, seed: int) -> torch.Tensor:
    """The start noise :meth:`DiffusionPolicy.propose` draws for ``np.random.default_rng(seed)``."""
    gen = torch.Generator().manual_seed(int(np.random.default_rng(seed).integers(0, 2**63 - 1)))
    return torch.randn((k, cfg.horizon, cfg.action_dim), generator=gen)


def random_frames(seed: int) -> torch.Tensor:
    return torch.randint(0, 5, (2, 2, 64, 64), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed))


# ----------------------------------------------------------------------------- tests


@pytest.mark.skipif(not DiffusionPolicy.shipped.exists(), reason="no shipped weights")
def test_shipped_policy_proposals_match_the_reference_to_1e5():
    """The real policy: fast proposals = reference proposals (same frames, same rng) to 1e-5."""
    policy = DiffusionPolicy()
    lo, hi = TASK.stage2.bounds.low_array, TASK.stage2.bounds.high_array
    histories = [rendered_history(resolution=64), rendered_history(g=(-0.3, 0.2, -2.5, 0.0, 0.6), resolution=128)]
    for hist in histories:
        frames = torch.from_numpy(observation_frames(hist, policy.config))
        for seed in (0, 1):
            fast = policy.propose(hist, 8, np.random.default_rng(seed))
            ref = reference_sample(policy.net, frames, policy_noise(policy.config, 8, seed)).numpy()
            np.testing.assert_allclose(fast, np.clip(ref.astype(np.float64), lo, hi), atol=1e-5, rtol=0)
            modules = policy.net.sample(frames, policy_noise(policy.config, 8, seed), reference=True)
            np.testing.assert_allclose(fast, np.clip(modules.numpy().astype(np.float64), lo, hi), atol=1e-5, rtol=0)
    frames = random_frames(3)
    noise = policy_noise(policy.config, 8, 5)
    fast = policy.net.sample(frames, noise.clone())
    torch.testing.assert_close(fast, reference_sample(policy.net, frames, noise), atol=1e-5, rtol=0)


@pytest.mark.parametrize("overrides, k", [
    ({}, 8),
    ({"unet_channels": (16, 32, 64), "kernel_size": 3}, 3),
    ({"unet_channels": (16, 32), "kernel_size": 1, "n_groups": 4}, 1),
])
def test_one_unet_call_matches_the_reference(overrides, k):
    """One U-Net call of the plan (traced and not) = the reference forward, for 2- and 3-level U-Nets,
    kernels 5/3/1 and 8, 3 or 1 proposals."""
    torch.manual_seed(11)
    model = DiffusionModel(tiny_config(**overrides)).eval()
    frames = torch.from_numpy(synthetic_samples(1)["frames"][0])
    x = torch.randn(k, 16, 6, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        cond = model.encoder(frames[None])
        for traced in (True, False):
            plan, run = model.decision_unet(k, traced)
            assert isinstance(run, torch.jit.ScriptModule) == traced
            table = plan.films(model.schedule.timesteps, cond.expand(model.config.num_inference_steps, -1))
            for i in (0, 7, 19):
                t = int(model.schedule.timesteps[i])
                ref = reference_unet(model.unet, x, reference_films(model, cond, t))
                torch.testing.assert_close(run(x, table[i]), ref, atol=1e-5, rtol=1e-5)


def test_fast_sampling_of_random_networks_is_as_accurate_as_the_reference():
    """On random networks DDIM amplifies float32 rounding (x0 = x / sqrt(a_t) - ..., a_t ~ 0.006 at the first
    step), so two float32 orderings differ by ~1e-5 there; the fast path stays as close to a float64
    evaluation as the float32 reference does."""
    for name, cfg in [("tiny", tiny_config()), ("compact", DiffusionConfig.from_profile("compact"))]:
        torch.manual_seed(5)
        model = DiffusionModel(cfg).eval()
        err_fast, err_ref = [], []
        for seed in range(3):
            frames, noise = random_frames(seed), torch.randn(8, 16, 6, generator=torch.Generator().manual_seed(seed))
            exact = reference_sample(model, frames, noise, torch.float64)
            err_fast.append(float((model.sample(frames, noise.clone()) - exact).abs().max()))
            err_ref.append(float((reference_sample(model, frames, noise) - exact).abs().max()))
        assert max(err_fast) <= 2 * max(err_ref) + 2e-6, (name, err_fast, err_ref)
        assert max(err_fast) < 1e-4, (name, err_fast)


def test_traced_plan_eager_plan_and_module_forward():
    """Traced plan = the plan op by op (bit for bit); the modules' forward agrees to float rounding."""
    torch.manual_seed(1)
    model = DiffusionModel(DiffusionConfig.from_profile("compact")).eval()
    frames, noise = random_frames(0), torch.randn(8, 16, 6, generator=torch.Generator().manual_seed(0))
    traced = model.sample(frames, noise.clone())
    eager = model.sample(frames, noise.clone(), traced=False)
    modules = model.sample(frames, noise.clone(), reference=True)
    torch.testing.assert_close(traced, eager, atol=0, rtol=0)
    torch.testing.assert_close(traced, modules, atol=1e-4, rtol=0)


def test_plan_is_rebuilt_when_the_weights_change():
    """Cached plans copy the weights; loading or updating weights, training mode or ``.to()`` rebuilds them;
    copies and pickles leave them behind."""
    torch.manual_seed(2)
    model = DiffusionModel(tiny_config()).eval()
    frames, noise = random_frames(1), torch.randn(8, 16, 6, generator=torch.Generator().manual_seed(1))
    model.sample(frames, noise.clone())
    other = DiffusionModel(tiny_config())
    model.load_state_dict(other.state_dict())
    torch.testing.assert_close(model.sample(frames, noise.clone()), reference_sample(model, frames, noise),
                               atol=1e-4, rtol=0)
    with torch.no_grad():
        for p in model.unet.parameters():
            p.mul_(0.5)
    torch.testing.assert_close(model.sample(frames, noise.clone()), reference_sample(model, frames, noise),
                               atol=1e-4, rtol=0)
    assert model._plans
    assert copy.deepcopy(model)._plans == {} and pickle.loads(pickle.dumps(model))._plans == {}
    model.train()
    assert model._plans == {}
    model.eval().sample(frames, noise.clone())
    model.to(torch.float32)
    assert model._plans == {}


def test_falls_back_when_tracing_or_the_plan_is_unavailable(monkeypatch):
    """A failing trace runs the plan op by op (same numbers); a U-Net the plan cannot express runs the
    modules' forward."""
    torch.manual_seed(4)
    model = DiffusionModel(tiny_config()).eval()
    frames, noise = random_frames(2), torch.randn(8, 16, 6, generator=torch.Generator().manual_seed(2))
    traced = model.sample(frames, noise.clone())
    model._plans = {}

    def broken(*args, **kwargs):
        raise RuntimeError("no tracing here")

    monkeypatch.setattr(torch.jit, "trace", broken)
    plan, run = model.decision_unet(8)
    assert run is plan
    torch.testing.assert_close(model.sample(frames, noise.clone()), traced, atol=0, rtol=0)

    def unsupported(self, *args, **kwargs):
        raise ValueError("not expressible")

    model._plans = {}
    monkeypatch.setattr(ChannelsLastUnet, "__init__", unsupported)
    assert model.decision_unet(8) is None
    torch.testing.assert_close(model.sample(frames, noise.clone()),
                               model.sample(frames, noise.clone(), reference=True), atol=0, rtol=0)
