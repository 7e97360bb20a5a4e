"""Shared fixtures of the plugin's tests: a tiny network config and a tiny learnable demonstration store.

Fixtures (not helper imports): under ``--import-mode=importlib`` test modules cannot import each other.
Without the distribution installed, the whole folder is skipped with the install command as the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from rodforesight.policies.diffusion.configuration import DiffusionConfig

pytest.importorskip("rodforesight_transformer_bc",
                    reason="the plugin is not installed: pip install -e plugins/rodforesight-transformer-bc")

#: a small mask encoder (16 px frames, 16-d condition) and a small Transformer: fast on two CPU cores
TINY_ENCODER = {"encoder_channels": (8, 8), "feature_dim": 16, "cond_dim": 16, "image_size": 16}
TINY_NET = {"d_model": 32, "layers": 2, "heads": 4, "ff": 64, "dropout": 0.0, "batch_size": 8, "lr": 3e-3,
            "ema_decay": 0.5}


@pytest.fixture(scope="session")
def tiny_overrides() -> dict:
    """Config overrides that make the network tiny (``build_trainable(profile, **overrides)``)."""
    return {"encoder": DiffusionConfig.from_profile("compact", **TINY_ENCODER).to_dict(), **TINY_NET}


@pytest.fixture
def tiny_config(tiny_overrides) -> Callable[..., object]:
    """A factory of tiny ``TransformerBCConfig`` objects (keyword arguments override fields)."""
    from rodforesight_transformer_bc.configuration import TransformerBCConfig

    def make(**kw) -> TransformerBCConfig:
        return TransformerBCConfig.from_profile("compact", **{**tiny_overrides, **kw})

    return make


def learnable_samples(n: int, seed: int) -> dict[str, np.ndarray]:
    """Frames whose content determines the sequence: a block of label 1 whose column encodes the actions
    (the mapping a policy must learn; a constant sequence cannot follow it)."""
    from rodforesight.core.task import one_stage

    rng = np.random.default_rng(seed)
    box = one_stage().bounds
    lo, hi = box.low_array, box.high_array
    frames = np.zeros((n, 2, 2, 16, 16), np.uint8)
    actions = np.zeros((n, 16, 6))
    for i in range(n):
        col = int(rng.integers(0, 13))
        frames[i, :, :, 4:12, col: col + 3] = 1
        u = col / 12.0
        z = np.array([2 * u - 1, u, 1 - 2 * u, 0.5 - u, 0.0, u - 0.5]) * 0.8 * np.linspace(1.0, 0.6, 16)[:, None]
        actions[i] = lo + (z + 1.0) * 0.5 * (hi - lo)
    return {"frames": frames, "actions": np.clip(actions, lo, hi)}


@pytest.fixture(scope="session")
def demo_dir(tmp_path_factory) -> Path:
    """A ``collect`` output folder with a tiny learnable store: 48 train and 16 val samples, three phases."""
    from rodforesight.core.data.store import DemoStore

    out = tmp_path_factory.mktemp("demos")
    with DemoStore.create(out / "demos.zarr", {"kind": "full-task expert demonstrations"}, frame_shape=(16, 16),
                          history=2, horizon=16) as store:
        for t, split in enumerate(("train", "train", "train", "val")):
            data = learnable_samples(16, seed=t)
            phase = np.array([0] * 10 + [1] * 4 + [2] * 2)
            store.append_trajectory(f"t{t}", {
                "frames": data["frames"], "actions": data["actions"], "g": np.zeros((16, 5)), "phase": phase,
                "split": split, "case_id": f"c{t}", "traj_index": t})
    return out


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One intra-op thread for these small networks (far faster than two on a busy two-core machine)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
