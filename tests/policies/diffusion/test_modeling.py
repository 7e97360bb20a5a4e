"""Diffusion policy network: config validation, schedule, DDIM, overfitting, the traced hot path."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from diffusion_fixtures import TASK, rendered_history, synthetic_samples, tiny_config

from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.modeling import DiffusionModel, NoiseSchedule, parameter_counts
from rodforesight.policies.diffusion.policy import DiffusionPolicy


def test_profiles_and_validation():
    compact, paper = DiffusionConfig.from_profile("compact"), DiffusionConfig.from_profile("paper")
    assert paper.encoder == "resnet18" and paper.unet_channels == (256, 512, 1024) and paper.cond_dim == 256
    assert compact.kernel_size == paper.kernel_size == 5 and compact.n_groups == 8
    assert compact.num_train_timesteps == 100 and compact.num_inference_steps == 20
    assert DiffusionConfig.from_dict(compact.to_dict()) == compact
    assert DiffusionConfig.from_profile("compact", epochs=3).profile == "compact"
    assert DiffusionConfig.from_profile("compact", unet_channels=(16, 32)).profile == "custom"
    for bad, match in [({"unet_channels": (12, 24)}, "multiples"), ({"kernel_size": 4}, "odd"),
                       ({"num_inference_steps": 200}, "exceeds"), ({"foo": 1}, "unknown"),
                       ({"horizon": 15}, "divisible")]:
        with pytest.raises(ValueError, match=match):
            DiffusionConfig.from_profile("compact", **bad)
    with pytest.raises(ValueError, match="allowed"):
        DiffusionConfig.from_profile("huge")


def test_squared_cosine_schedule_and_ddim_timesteps():
    s = NoiseSchedule(100, 20)
    assert s.timesteps.tolist() == list(range(95, -1, -5))
    a = s.alphas_cumprod
    assert torch.all(a[1:] < a[:-1]) and 0.99 < float(a[0]) < 1.0 and float(a[-1]) < 1e-3


def test_ddim_with_the_true_noise_recovers_a_known_chunk():
    s = NoiseSchedule(100, 20, clip_sample=True)
    x0 = torch.from_numpy(TASK.stage2.bounds.encode(synthetic_samples(3)["actions"])).float()
    ac = s.alphas_cumprod.float()

    def oracle(x, i):  # the exact noise of x relative to x0 at this step's timestep
        t = int(s.timesteps[i])
        return (x - ac[t].sqrt() * x0) / (1 - ac[t]).sqrt()

    out = s.ddim(oracle, torch.randn(x0.shape, generator=torch.Generator().manual_seed(1)))
    torch.testing.assert_close(out, x0, atol=1e-5, rtol=0)


def test_actions_round_trip_and_decode_stays_in_bounds():
    m = DiffusionModel(tiny_config())
    a = torch.from_numpy(synthetic_samples(4)["actions"])
    torch.testing.assert_close(m.decode_actions(m.encode_actions(a)), a, atol=1e-6, rtol=0)
    np.testing.assert_allclose(m.encode_actions(a).numpy(), TASK.stage2.bounds.encode(a.numpy()), atol=1e-6)
    wild = m.decode_actions(torch.full((2, 16, 6), 3.0) * torch.tensor([1, -1, 1, -1, 1, -1.0]))
    assert torch.all(wild >= m.action_low) and torch.all(wild <= m.action_high)
    assert torch.all(wild[..., 1] >= 0), "axial motion only into the hole"


def test_traced_hot_path_equals_eager():
    m = DiffusionModel(tiny_config()).eval()
    frames = torch.from_numpy(synthetic_samples(1)["frames"][0])
    noise = torch.randn(8, 16, 6, generator=torch.Generator().manual_seed(0))
    eager = m.sample(frames, noise.clone(), traced=False)
    traced = m.sample(frames, noise.clone(), traced=True)
    torch.testing.assert_close(traced, eager, atol=1e-5, rtol=0)


def test_parameter_counts_of_the_profiles():
    compact = parameter_counts(DiffusionModel(DiffusionConfig.from_profile("compact")))
    assert 0.5e6 < compact["total"] < 5e6
    paper = DiffusionConfig.from_profile("paper")
    with torch.device("meta"):
        counts = parameter_counts(DiffusionModel(paper))
    assert 11e6 < counts["encoder"] < 12e6 and counts["unet"] > 50e6


def _small(data):
    """The synthetic frames at 16 px (the test network's input size: fast on 2 shared cores)."""
    return {"frames": data["frames"][..., ::4, ::4], "actions": data["actions"]}


def test_a_tiny_model_overfits_a_handful_of_samples():
    """Four training examples (observation, chunk, diffusion step, noise), fixed: the loss falls >= 10x."""
    torch.manual_seed(0)
    model = DiffusionModel(tiny_config(image_size=16))
    batch = {k: torch.from_numpy(v) for k, v in _small(synthetic_samples(4)).items()}
    gen = torch.Generator().manual_seed(0)
    noise = torch.randn((4, 16, 6), generator=gen)
    t = torch.tensor([3, 30, 60, 90])
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.0)
    losses = []
    for _ in range(150):
        loss = model.compute_loss(batch, noise=noise, timesteps=t)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])


def test_shipped_policy_uses_its_observation_on_held_out_cells():
    """The shipped compact weights, on 48 samples of the held-out hole cells (never trained on): the noise
    prediction is far better with each sample's own frames than with another sample's, which an
    observation-blind network cannot be."""
    from pathlib import Path

    from rodforesight.policies.diffusion.policy import DiffusionPolicy

    model, manifest = DiffusionPolicy.load(DiffusionPolicy.shipped)
    data = np.load(Path(__file__).parent / "data" / "val_samples.npz")
    frames, actions = torch.from_numpy(data["frames"]), torch.from_numpy(data["actions"])
    n = len(frames)
    gen = torch.Generator().manual_seed(0)
    noise, t = torch.randn((n, 16, 6), generator=gen), torch.randint(0, 100, (n,), generator=gen)
    other = torch.roll(torch.arange(n), n // 2)
    with torch.no_grad():
        right = float(model.compute_loss({"frames": frames, "actions": actions}, noise=noise, timesteps=t))
        wrong = float(model.compute_loss({"frames": frames[other], "actions": actions}, noise=noise, timesteps=t))
    assert right < 0.7 * wrong, (right, wrong)
    assert manifest["val_loss"] < 1.5 * manifest["train_loss"], "validation within 1.5x of training"


def test_policy_reads_rendered_128px_frames_and_refuses_missing_observations():
    policy = DiffusionPolicy.from_model(DiffusionModel(tiny_config()))
    hist = rendered_history(resolution=128)
    assert {1, 2, 3}.issubset(set(np.unique(hist[0].observation["side"]).tolist()))  # rod, hole, holder seen
    a = policy.propose(hist, 8, np.random.default_rng(0))
    assert a.shape == (8, 16, 6)
    from rodforesight.core.policy import Frame

    with pytest.raises(ValueError, match="observation"):
        policy.propose([Frame(None, True), Frame(None, True)], 8, np.random.default_rng(0))
