"""The GRU replicas as one world model; the profile settings; balanced sampling of branch panels."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rodforesight.core.learning.checkpoint import save_checkpoint
from rodforesight.core.learning.trainer import epoch_order
from rodforesight.policies.world_models.gru.configuration import GRUWorldModelConfig
from rodforesight.policies.world_models.gru.ensemble import GRUEnsembleOptions, GRUEnsembleWorldModel
from rodforesight.policies.world_models.gru.modeling import balanced_weights
from rodforesight.policies.world_models.gru.world_model import GRUWorldModel

from .test_gru import tiny_config
from .test_gru_world_model import _frames


def test_the_ensemble_mean_is_the_mean_of_its_members(tmp_path):
    paths = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        net = GRUWorldModel.build_trainable(**{**tiny_config().__dict__, "seed": seed})
        paths.append(str(save_checkpoint(tmp_path / f"r{seed}.safetensors", net, {"epoch": 0})))
    chunks = np.random.default_rng(1).uniform(-0.2, 0.2, (8, 16, 6))
    singles = [GRUWorldModel(checkpoint=p).predict(_frames(), chunks) for p in paths]
    ens = GRUEnsembleWorldModel(checkpoints=paths)
    members = ens.predict_members(_frames(), chunks)
    assert members.shape == (2, 8, 17, 5) and not np.allclose(members[0], members[1])
    assert np.allclose(members, singles) and np.allclose(ens.predict(_frames(), chunks), np.mean(singles, 0))


def test_an_ensemble_needs_two_members():
    with pytest.raises(ValueError, match="at least 2 members"):
        GRUEnsembleOptions(checkpoints=("one.safetensors",))


def test_profiles_set_the_training_length():
    assert GRUWorldModelConfig.from_profile("paper").epochs == 40
    assert GRUWorldModelConfig.from_profile("compact", epochs=3).epochs == 3
    with pytest.raises(ValueError, match="profile 'huge' is unknown"):
        GRUWorldModelConfig.from_profile("huge")


def test_balanced_weights_equalise_phases_and_favour_diverse_panels():
    rng = np.random.default_rng(0)
    phase = np.array([0] * 90 + [1] * 10)
    actions = np.zeros((100, 8, 16, 6))
    actions[:, :, :, 1] = rng.uniform(0, 1, (100, 8, 1))  # candidates differ on every panel
    actions[0] = 0.5  # panel 0: all candidates equal
    low, high = np.zeros(6), np.ones(6)
    w = balanced_weights(phase, actions, low, high)
    assert w.sum() == pytest.approx(1.0)
    assert w[phase == 0].sum() == pytest.approx(w[phase == 1].sum(), rel=0.3)
    assert w[0] < 0.5 * np.median(w[1:90])
    order = epoch_order(0, 3, 100, w)
    assert len(order) == 100 and np.array_equal(order, epoch_order(0, 3, 100, w))
    assert np.mean(phase[order] == 1) > 0.3  # the rare phase is drawn about half the time, not 10 %
    with pytest.raises(ValueError, match="sample weights"):
        epoch_order(0, 0, 3, np.array([1.0, -1.0, 1.0]))
