"""The anchored world model: rigid-rod kinematics from the perception estimate, plus a learned residual."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rodforesight.core.policy import Frame
from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.world_models.anchored.configuration import AnchoredWorldModelConfig
from rodforesight.policies.world_models.anchored.modeling import AnchoredWorldModelNet, rigid_lever
from rodforesight.policies.world_models.anchored.world_model import AnchoredWorldModel
from rodforesight.policies.world_models.references import RigidLeverWorldModel
from rodforesight.testing import check_learns_dynamics, one_torch_thread


def tiny_config(**kw) -> AnchoredWorldModelConfig:
    enc = DiffusionConfig.from_profile("compact", encoder_channels=(8, 8), feature_dim=16, cond_dim=16,
                                      image_size=16).to_dict()
    return AnchoredWorldModelConfig(encoder=enc, hidden=32, embed_dim=16, **kw)


def _frames(estimate, n=2, size=32, seed=0):
    rng = np.random.default_rng(seed)
    return [Frame({"side": rng.integers(0, 5, (size, size), dtype=np.uint8),
                   "wrist": rng.integers(0, 5, (size, size), dtype=np.uint8)}, True,
                  None if estimate is None else np.asarray(estimate, dtype=float)) for _ in range(n)]


def _chunks(k=8, seed=1):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-0.3, 0.3, (k, 16, 6))
    c[..., 3:] = rng.uniform(-1.0, 1.0, (k, 16, 3))
    return c


def test_batched_rigid_lever_is_the_reference_model_to_float_precision():
    g0 = np.array([0.4, -0.3, -2.0, 1.2, -0.8])
    chunks = _chunks()
    ref = RigidLeverWorldModel(lever_mm=62.5)
    want = ref.predict(_frames(g0), chunks)[:, 1:]
    got = rigid_lever(torch.tensor(g0[None]), torch.tensor(chunks[None]), torch.tensor([62.5]))[0].numpy()
    assert np.abs(got - want).max() < 1e-9


@pytest.mark.parametrize("source", ["estimate", "fused"])
def test_untrained_it_is_the_rigid_lever_from_the_estimate(source):
    torch.manual_seed(0)
    wm = AnchoredWorldModel.from_net(AnchoredWorldModelNet(tiny_config(source=source)))
    wm.reset({"lever_mm": 70.0})
    g0 = np.array([0.2, 0.1, -1.5, 0.9, 0.4])
    y = wm.predict(_frames(g0), _chunks())
    ref = RigidLeverWorldModel(lever_mm=70.0).predict(_frames(g0), _chunks())
    assert y.shape == (8, 17, 5)
    assert np.abs(y - ref).max() < 1e-3  # float32 network against the float64 reference


def test_without_an_estimate_it_names_what_is_missing():
    wm = AnchoredWorldModel.from_net(AnchoredWorldModelNet(tiny_config()))
    wm.reset({})
    with pytest.raises(ValueError, match="perception estimate"):
        wm.predict(_frames(None), _chunks())


def test_tiny_anchored_fits_a_linear_system_far_better_than_no_change():
    with one_torch_thread():
        check_learns_dynamics(AnchoredWorldModelNet(tiny_config()), samples=128, steps=300)


def test_training_corrects_a_biased_estimate_and_bent_kinematics():
    """Panels whose truth is the rigid lever plus a bending-like pull and whose estimate is offset: training
    must bring the fused source and the change far below the untrained (rigid-lever) model's loss."""
    torch.manual_seed(0)
    net = AnchoredWorldModelNet(tiny_config())
    batch = net.example_batch(32, torch.Generator().manual_seed(0))
    actions = batch["actions"] * 0.5
    true = rigid_lever(batch["g"], actions, batch["lever_mm"])
    pull = torch.cumsum(actions[..., :1], 2) * torch.tensor([-0.5, 0, 0, 0, 0])  # bending takes half of x
    g = torch.cat([batch["g"][:, None, None].expand(-1, 8, 1, -1), true + pull], 2)
    estimate = batch["g"] + torch.tensor([0.2, -0.1, 0.0, 0.3, 0.0])
    with torch.no_grad():
        cond = net.encoder(batch["frames"])

    def loss_now():
        y0, delta = net.rollout(cond, actions, estimate, batch["lever_mm"])
        source, change = net.loss_terms(y0, delta, g)
        return 0.5 * source + change

    with torch.no_grad():
        before = float(loss_now())
    opt = torch.optim.Adam([p for n, p in net.named_parameters() if not n.startswith("encoder")], lr=3e-3)
    with one_torch_thread():
        for _ in range(200):
            loss = loss_now()
            opt.zero_grad()
            loss.backward()
            opt.step()
    assert float(loss.detach()) < 0.2 * before


def test_config_rejects_an_unknown_source():
    with pytest.raises(ValueError, match="source"):
        tiny_config(source="truth")
