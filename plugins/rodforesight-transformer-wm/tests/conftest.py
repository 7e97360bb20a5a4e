"""Shared fixtures of the plugin's tests: a tiny config, a tiny frozen policy checkpoint, a tiny branch store.

Fixtures (not helper imports): under ``--import-mode=importlib`` test modules cannot import each other.
Without the distribution installed, the whole folder is skipped with the install command as the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from rodforesight.policies.diffusion.configuration import DiffusionConfig

pytest.importorskip("rodforesight_transformer_wm",
                    reason="the plugin is not installed: pip install -e plugins/rodforesight-transformer-wm")

#: a small policy encoder (16 px frames, 16-d condition) and a small Transformer: fast on two CPU cores
TINY_ENCODER = {"encoder_channels": (8, 8), "feature_dim": 16, "cond_dim": 16, "image_size": 16}
TINY_NET = {"d_model": 32, "layers": 2, "heads": 4, "ff": 64}


def _tiny_encoder() -> dict:
    return DiffusionConfig.from_profile("compact", **TINY_ENCODER).to_dict()


@pytest.fixture
def tiny_config() -> Callable[..., object]:
    """A factory of tiny ``TransformerWorldModelConfig`` objects (keyword arguments override fields)."""
    from rodforesight_transformer_wm.configuration import TransformerWorldModelConfig

    def make(**kw) -> TransformerWorldModelConfig:
        return TransformerWorldModelConfig(**{"encoder": _tiny_encoder(), **TINY_NET, **kw})

    return make


@pytest.fixture(scope="session")
def tiny_net_overrides() -> dict:
    """The ``--set`` overrides that make the Transformer tiny (the encoder comes from the policy)."""
    return dict(TINY_NET)


@pytest.fixture(scope="session")
def policy_checkpoint(tmp_path_factory) -> Path:
    """A frozen (untrained) diffusion-policy checkpoint with the tiny encoder."""
    import torch

    from rodforesight.core.learning.checkpoint import save_checkpoint
    from rodforesight.policies.diffusion.modeling import DiffusionModel

    torch.manual_seed(0)
    policy = DiffusionModel(DiffusionConfig.from_dict(_tiny_encoder()))
    return save_checkpoint(tmp_path_factory.mktemp("policy") / "policy.safetensors", policy, {"epoch": 0})


@pytest.fixture(scope="session")
def branch_dir(tmp_path_factory) -> Path:
    """A ``branches`` output folder with a tiny matched-branch store: 12 train and 4 val panels of 4 chunks."""
    from rodforesight.core.data.store import DemoStore
    from rodforesight.core.task import Stage2Spec

    out = tmp_path_factory.mktemp("branches")
    rng = np.random.default_rng(0)
    b, k, h = Stage2Spec().bounds, 4, 16
    with DemoStore.create(out / "branches.zarr", {"kind": "matched branches"}, frame_shape=(16, 16),
                          candidates=k) as store:
        for i, (split, n) in enumerate((("train", 6), ("train", 6), ("val", 4))):
            actions = b.low_array + rng.uniform(size=(n, k, h, 6)) * (b.high_array - b.low_array)
            g = rng.normal(size=(n, 5))
            future = g[:, None, None] + np.cumsum(actions[..., :5] * 0.1, axis=2)
            valid = np.ones((n, k, h), dtype=np.uint8)
            valid[0, 0, 10:] = 0  # a branch whose transition did not converge after step 10
            store.append_trajectory(f"t{i}", {
                "frames": rng.integers(0, 5, (n, 2, 2, 16, 16), dtype=np.uint8), "actions": actions, "g": g,
                "future_g": future, "action_valid": valid, "phase": np.ones(n, dtype=int), "split": split,
                "case_id": f"c{i}", "traj_index": i})
    return out


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One intra-op thread for these small networks (far faster than two on a busy two-core machine)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
