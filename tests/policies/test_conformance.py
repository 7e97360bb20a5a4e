"""Conformance: every registered policy and world model honours its interface and its stage's bounds."""

from __future__ import annotations

import numpy as np
import pytest

from rodforesight.core.policy import ChunkPolicy, Stage1Controller, WorldModel
from rodforesight.core.registry import get_registry
from rodforesight.core.task import TaskSpec

from .rigid import RigidPlant

REG = get_registry()
TASK = TaskSpec()


@pytest.mark.parametrize("name", REG.names("policies"))
def test_policy_conforms(name):
    policy = REG.create("policies", name)
    assert isinstance(policy, Stage1Controller | ChunkPolicy), f"{name} implements neither interface"
    if isinstance(policy, ChunkPolicy):
        plant = RigidPlant((0.8, -0.6, -10.0, 1.5, -1.0))
        policy.reset({"task": TASK})
        history = [plant.frame(), plant.frame()]
        a = policy.propose(history, TASK.stage2.proposals, np.random.default_rng(0))
        b = policy.propose(history, TASK.stage2.proposals, np.random.default_rng(0))
        assert a.shape == (TASK.stage2.proposals, TASK.stage2.horizon, 6)
        assert np.array_equal(a, b), "same history and seed must give the same proposals"
        assert np.all(a >= TASK.stage2.bounds.low_array - 1e-9) and np.all(a <= TASK.stage2.bounds.high_array + 1e-9)
    else:
        plant = RigidPlant((10.0, -5.0, -70.0, 8.0, -4.0))
        policy.reset({"task": TASK, "lever_mm": 80.0})
        for _ in range(5):
            a = policy.act(plant.frame())
            assert a.shape == (6,) and np.all(np.abs(a) <= 1.0 + 1e-9)
        assert policy.handed_off is False


@pytest.mark.parametrize("name", REG.names("world_models") or [pytest.param("none", marks=pytest.mark.skip(
    reason="no world model registered yet"))])
def test_world_model_conforms(name):
    model = REG.create("world_models", name)
    assert isinstance(model, WorldModel)
    plant = RigidPlant((0.5, 0.5, -10.0, 1.0, 1.0))
    chunks = np.zeros((8, 16, 6))
    g = model.predict([plant.frame(), plant.frame()], chunks)
    assert g.shape == (8, 17, 5) and np.all(np.isfinite(g))
