"""The Transformer network learns action-conditioned dynamics, is causal, and uses the GRU world model's loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rodforesight_transformer_wm.configuration import TransformerWorldModelConfig
from rodforesight_transformer_wm.modeling import TransformerWorldModelNet

from rodforesight.policies.world_models.gru.configuration import DELTA_SCALE, G_SCALE


def linear_system(n: int, rng: np.random.Generator, b: np.ndarray, cfg: TransformerWorldModelConfig):
    """Sources g0, chunks and the true geometry of ``g_{k+1} = g_k + B a_k`` (as the GRU test's system)."""
    g0 = rng.normal(size=(n, 5)) * np.array([0.5, 0.5, 3.0, 1.0, 1.0])
    low, high = np.array(cfg.action_low), np.array(cfg.action_high)
    a = low + rng.uniform(size=(n, 1, cfg.horizon, 6)) * (high - low)
    g = np.concatenate([g0[:, None, None], g0[:, None, None] + np.cumsum(a @ b.T, axis=2)], axis=2)
    return (torch.tensor(g0, dtype=torch.float32), torch.tensor(a, dtype=torch.float32),
            torch.tensor(g, dtype=torch.float32))


def test_tiny_transformer_fits_a_linear_system_far_better_than_no_change(tiny_config):
    """Trained on a linear system, the 4-step prediction beats 'no change' by far on held-out chunks."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = tiny_config()
    net = TransformerWorldModelNet(cfg)
    b = rng.normal(size=(5, 6)) * 0.5
    b[2] = [0, 1, 0, 0, 0, 0]  # depth follows the axial motion
    cond_map = torch.nn.Linear(5, 16)  # stands in for the image encoder: the condition carries g0
    params = [p for n_, p in net.named_parameters() if not n_.startswith("encoder")] + list(cond_map.parameters())
    opt = torch.optim.Adam(params, lr=3e-3)
    g0, a, g = linear_system(128, rng, b, cfg)
    first = None
    for _ in range(300):
        y0, delta = net.rollout(cond_map(g0), a)
        source, change = net.loss_terms(y0, delta, g)
        loss = 0.5 * source + change
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = float(loss.detach()) if first is None else first
    assert float(loss.detach()) < first / 10
    tg0, ta, tg = linear_system(128, np.random.default_rng(1), b, cfg)
    net.eval()
    with torch.no_grad():
        y0, delta = net.rollout(cond_map(tg0), ta)
    pred4 = (y0[:, None] + delta[:, :, 3]).numpy()[:, 0]
    true4 = tg[:, 0, 4].numpy()
    scale = np.array(cfg.delta_scale)
    mae = np.abs(pred4 - true4).mean(0) / scale
    no_change = np.abs(tg0.numpy() - true4).mean(0) / scale
    assert mae.sum() < 0.3 * no_change.sum(), (mae, no_change)


def test_forward_shapes_source_index_and_causality(tiny_config):
    """``[B, K, H + 1, 5]``; index 0 shared by all chunks; step k depends on actions 1..k only."""
    torch.manual_seed(0)
    cfg = tiny_config()
    net = TransformerWorldModelNet(cfg).eval()
    batch = net.example_batch(3, torch.Generator().manual_seed(0))
    with torch.no_grad():
        y = net(batch["frames"], batch["actions"])
        assert y.shape == (3, 8, cfg.horizon + 1, 5)
        assert torch.equal(y[:, :1, 0].expand(-1, 8, -1), y[:, :, 0])
        later = batch["actions"].clone()
        later[:, :, 6:] = torch.flip(later[:, :, 6:], dims=(1,))  # change actions 7..16 only
        z = net(batch["frames"], later)
    assert torch.allclose(y[:, :, :7], z[:, :, :7], atol=1e-5), "a prediction must not see later actions"
    assert not torch.allclose(y[:, :, 7:], z[:, :, 7:]), "later predictions must depend on later actions"
    assert torch.isfinite(net.compute_loss(batch))


def test_loss_is_the_gru_world_models(tiny_config):
    """Zero for a perfect prediction, 0.5 for one scale of source error, masked steps left out."""
    cfg = tiny_config()
    net = TransformerWorldModelNet(cfg)
    g = torch.randn(2, 8, cfg.horizon + 1, 5)
    g[:, :, 0] = g[:, :1, 0]
    y0, delta = g[:, 0, 0], g[:, :, 1:] - g[:, :, :1]
    source, change = net.loss_terms(y0, delta, g)
    assert float(source) == pytest.approx(0.0, abs=1e-7) and float(change) == pytest.approx(0.0, abs=1e-7)
    source, change = net.loss_terms(y0 + torch.tensor(cfg.g_scale), delta, g)
    assert float(source) == pytest.approx(0.5) and float(change) == pytest.approx(0.0, abs=1e-7)
    bad = delta.clone()
    bad[:, :, 5:] += 10.0
    valid = torch.zeros(2, 8, cfg.horizon, dtype=torch.uint8)
    valid[:, :, :5] = 1
    _, change = net.loss_terms(y0, bad, g, valid)
    assert float(change) == pytest.approx(0.0, abs=1e-7)


def test_compact_defaults():
    """The compact profile: d_model 128, 2 layers, 4 heads, ff 256, no dropout; 8 epochs, batch 32, 3e-4, 1 replica."""
    cfg = TransformerWorldModelConfig.from_profile("compact")
    assert (cfg.d_model, cfg.layers, cfg.heads, cfg.ff, cfg.dropout) == (128, 2, 4, 256, 0.0)
    assert (cfg.epochs, cfg.batch_size, cfg.lr, cfg.replicas, cfg.horizon) == (8, 32, 3e-4, 1, 16)
    assert cfg.g_scale == G_SCALE and cfg.delta_scale == DELTA_SCALE
    assert (cfg.source_weight, cfg.delta_weight) == (0.5, 1.0)
    assert "epochs" not in cfg.architecture() and "d_model" in cfg.architecture()
    assert TransformerWorldModelConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize(("kw", "match"), [
    ({"d_model": 30}, "multiple of heads"),
    ({"layers": 0}, "layers=0 must be an integer >= 1"),
    ({"dropout": 1.0}, r"dropout=1.0 must lie in \[0, 1\)"),
    ({"g_scale": (1.0, 1.0)}, "g_scale"),
    ({"lr": 0.0}, "lr=0.0 must be > 0"),
    ({"profile": "huge"}, "profile='huge' is unknown; allowed: compact"),
    ({"encoder": {}}, "DiffusionConfig data"),
])
def test_config_rejects_bad_values_clearly(kw, match):
    """Each bad value is one ValueError naming the field."""
    with pytest.raises(ValueError, match=match):
        TransformerWorldModelConfig(**kw)


def test_unknown_override_names_the_allowed_keys():
    """A misspelt override (``--set hiden=64``) is refused with the allowed keys."""
    with pytest.raises(ValueError, match="'hidden' is unknown; allowed: .*d_model"):
        TransformerWorldModelConfig.from_profile("compact", hidden=64)
