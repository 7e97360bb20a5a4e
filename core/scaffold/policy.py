"""Templates of a policy plugin: a learned Stage 2 chunk policy on the SDK, trained by ``train policy``."""

from __future__ import annotations

from .common import distribution, plugin_module

PLUGIN = plugin_module("policy", "policies", "policy", "Policy", "stage2",
                       "a learned Stage 2 policy: a regressed chunk and rng-drawn neighbours (option checkpoint)")

OPTIONS = '''"""The network's configuration and the options a run configuration may set: pure data, no torch."""

from dataclasses import dataclass
from typing import ClassVar

from rodforesight.sdk import LearnedOptions, NetworkConfig, UserError


@dataclass(frozen=True)
class {{Prefix}}Config(NetworkConfig):
    """The SDK's network configuration (encoder, Stage 2 action box, training) plus a hidden width."""

    NAME: ClassVar[str] = "{{name}}"
    POSITIVE: ClassVar[tuple[str, ...]] = ("hidden",)

    hidden: int = 128


@dataclass(frozen=True)
class {{Prefix}}Options(LearnedOptions):
    """``stage2.options`` of ``type = "{{name}}"``: checkpoint, device, threads, seed, and ``spread``, the
    standard deviation (normalised units) of the proposals around the regressed chunk."""

    spread: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.spread >= 0:
            raise UserError(f"spread={self.spread!r} must be >= 0")
'''

MODELING = '''"""The network: the mask encoder's condition to one chunk, regressed on the demonstrations."""

import torch
from torch import nn

from rodforesight.sdk import MaskEncoder, decode_actions, encode_actions

from .options import {{Prefix}}Config


class {{Prefix}}Net(nn.Module):
    """Mask encoder and an MLP head to ``horizon`` actions in [-1, 1]; loss: mean squared error."""

    batch_fields = ("frames", "actions")

    def __init__(self, cfg: {{Prefix}}Config) -> None:
        super().__init__()
        self.config = cfg
        self.encoder = MaskEncoder(cfg.encoder)
        self.head = nn.Sequential(nn.Linear(self.encoder.cond_dim, cfg.hidden), nn.Mish(),
                                  nn.Linear(cfg.hidden, cfg.horizon * cfg.action_dim))
        self.register_buffer("action_low", torch.tensor(cfg.action_low), persistent=False)
        self.register_buffer("action_high", torch.tensor(cfg.action_high), persistent=False)

    def forward(self, frames):
        """Normalised chunks ``[B, H, 6]`` from label frames ``[B, T, V, H, W]``."""
        z = self.head(self.encoder(frames))
        return torch.tanh(z.view(-1, self.config.horizon, self.config.action_dim))

    def compute_loss(self, batch, generator=None):
        """Mean squared error of the normalised chunk (``generator`` unused: deterministic)."""
        target = encode_actions(batch["actions"].float(), self.action_low, self.action_high)
        return ((self(batch["frames"]) - target) ** 2).mean()

    def decode(self, z):
        """Physical actions of normalised ones, inside the box."""
        return decode_actions(z, self.action_low, self.action_high)
'''

POLICY = '''"""The policy RodForesight builds: the SDK's learned policy over this network."""

import numpy as np
import torch

from rodforesight.sdk import LearnedPolicy

from .modeling import {{Prefix}}Net
from .options import {{Prefix}}Config


class {{Prefix}}Policy(LearnedPolicy):
    """``k`` proposals: the regressed chunk and ``k - 1`` neighbours drawn from the controller's rng."""

    network = {{Prefix}}Net
    config_class = {{Prefix}}Config
    label = "{{name}} policy"
    train_hint = "rodforesight train policy --policy {{name}}"

    def __init__(self, spec=None, *, spread=0.1, **options):
        super().__init__(spec, **options)
        self.spread = float(spread)

    @torch.inference_mode()
    def propose(self, history, k, rng):
        """Chunks ``[k, H, 6]`` in physical units inside the task's Stage 2 box (the first: the regressed one)."""
        z = self.net(self.frames(history)[None])[0].cpu().numpy()
        noise = rng.normal(0.0, self.spread, (int(k), *z.shape))
        noise[0] = 0.0
        z = torch.from_numpy(np.clip(z[None] + noise, -1.0, 1.0)).to(self.device, torch.float32)
        return self.clip(self.net.decode(z).cpu().numpy())
'''

TESTS = '''"""The plugin's own tests: registration, options, conformance, training through the real command."""

import json
import warnings

import numpy as np
import pytest

from rodforesight.sdk import STAGE2_BOUNDS, Component, encoder_config, get_registry, run_cli
from rodforesight.testing import TINY_ENCODER, check_policy, make_demos


def test_registered_through_its_entry_point_and_options_checked():
    reg = get_registry()
    assert reg.entry("policies", "{{name}}").distribution == "{{dist}}"
    with pytest.raises(Exception, match="spread"):
        reg.validate("policies", Component("{{name}}", {"spread": -1.0}), "stage2", "stage2")


def test_untrained_policy_conforms_on_rendered_frames():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no weights yet: an untrained network
        policy = get_registry().create_from("policies", "{{name}}", slot="stage2")
    check_policy(policy)


def test_trains_with_the_real_command_and_the_checkpoint_conforms(tmp_path):
    rng = np.random.default_rng(0)
    low, high = STAGE2_BOUNDS.low_array, STAGE2_BOUNDS.high_array
    sets = [(split, {"frames": rng.integers(0, 5, (8, 2, 2, 16, 16), dtype=np.uint8),
                     "actions": low + rng.uniform(size=(8, 16, 6)) * (high - low)})
            for split in ("train", "train", "val")]
    demos = make_demos(tmp_path / "demos", sets)
    out = tmp_path / "trained"
    encoder = json.dumps(encoder_config(**TINY_ENCODER))  # a small encoder for the 16 px frames
    assert run_cli(["train", "policy", "--policy", "{{name}}", "--data", str(demos), "--out", str(out),
                    "--epochs", "1", "--device", "cpu", "--no-progress", "--set", f"encoder={encoder}"]) == 0
    trained = Component("{{name}}", {"checkpoint": str(out / "best.safetensors")})
    policy = get_registry().create_from("policies", trained, slot="stage2")
    assert policy.manifest["epoch"] == 1
    check_policy(policy)
'''

USAGE = '''Train it on expert demonstrations, then compare it with the diffusion policy:

```bash
rodforesight train policy --policy {{name}} --data DEMOS --out policy
rodforesight paired --limit 2 --variant diffusion \\
    --variant '{{name}}:checkpoint="policy/best.safetensors"' --out paired
```'''

FILES = {**distribution("policy", "policies", USAGE), "{{package}}/plugin.py": PLUGIN,
         "{{package}}/options.py": OPTIONS, "{{package}}/modeling.py": MODELING, "{{package}}/policy.py": POLICY,
         "tests/test_{{package}}.py": TESTS}
