"""``DiffusionConfig``: every architectural, diffusion and training setting of the Stage 2 policy.

Two profiles:

* ``paper``: a hand-written ResNet-18 with GroupNorm as the mask encoder (shared over views and times),
  a conditional temporal U-Net 1-D with channels 256/512/1024, trained 80 epochs (paper Sec. Stage 2);
* ``compact``: a 4-layer CNN mask encoder and a small U-Net, sized to train on the full demonstration set
  in well under an hour on two CPU cores and to decide in under 50 ms.

Both: one-hot label input (5 labels), view and time embeddings into a 256-d condition, kernel 5, 8 groups,
FiLM, squared-cosine schedule with 100 training steps, epsilon prediction, DDIM with 20 reverse steps,
actions normalised to [-1, 1] by the Stage 2 bounds. The config is pure data (no torch) so it can be
validated, written into a checkpoint manifest and compared on load.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from rodforesight.core.errors import UserError
from rodforesight.core.task import Stage2Spec

ENCODERS = ("cnn", "resnet18")
SCHEDULES = ("squaredcos_cap_v2",)
PREDICTIONS = ("epsilon",)

_BOUNDS = Stage2Spec().bounds


@dataclass(frozen=True)
class DiffusionConfig:
    """A validated diffusion-policy configuration; build one with :meth:`from_profile`."""

    profile: str = "compact"
    # observation
    history: int = 2
    views: int = 2
    image_size: int = 64
    n_labels: int = 5
    # mask encoder
    encoder: str = "cnn"
    encoder_channels: tuple[int, ...] = (16, 32, 64, 64)
    feature_dim: int = 128
    cond_dim: int = 256
    # conditional temporal U-Net 1-D
    horizon: int = 16
    action_dim: int = 6
    unet_channels: tuple[int, ...] = (64, 128, 256)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128
    # diffusion
    num_train_timesteps: int = 100
    num_inference_steps: int = 20
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    # action normalisation (Stage 2 bounds; index 1 = axial, into the hole only)
    action_low: tuple[float, ...] = field(default_factory=lambda: tuple(_BOUNDS.low))
    action_high: tuple[float, ...] = field(default_factory=lambda: tuple(_BOUNDS.high))
    # training
    epochs: int = 80
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    ema_decay: float = 0.999
    grad_clip: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("encoder_channels", "unet_channels", "action_low", "action_high"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        positive = ("history", "views", "image_size", "n_labels", "feature_dim", "cond_dim", "horizon",
                    "action_dim", "kernel_size", "n_groups", "step_embed_dim", "num_train_timesteps",
                    "num_inference_steps", "epochs", "batch_size")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise UserError(f"diffusion.{name}={v!r} must be an integer >= 1")
        if self.profile not in PROFILES and self.profile != "custom":
            raise UserError(f"diffusion.profile={self.profile!r}; allowed: {', '.join(PROFILES)}, custom")
        if self.encoder not in ENCODERS:
            raise UserError(f"diffusion.encoder={self.encoder!r}; allowed: {', '.join(ENCODERS)}")
        if self.beta_schedule not in SCHEDULES:
            raise UserError(f"diffusion.beta_schedule={self.beta_schedule!r}; allowed: {', '.join(SCHEDULES)}")
        if self.prediction_type not in PREDICTIONS:
            raise UserError(f"diffusion.prediction_type={self.prediction_type!r}; allowed: epsilon")
        if self.kernel_size % 2 == 0:
            raise UserError(f"diffusion.kernel_size={self.kernel_size} must be odd")
        if not self.unet_channels or any(c < 1 or c % self.n_groups for c in self.unet_channels):
            raise UserError(f"diffusion.unet_channels={self.unet_channels} must be non-empty multiples of "
                             f"n_groups={self.n_groups}")
        if self.encoder == "cnn" and (not self.encoder_channels
                                      or any(c < 1 or c % self.n_groups for c in self.encoder_channels)):
            raise UserError(f"diffusion.encoder_channels={self.encoder_channels} must be non-empty multiples "
                             f"of n_groups={self.n_groups}")
        if self.encoder == "cnn" and self.image_size % 2 ** len(self.encoder_channels):
            raise UserError(f"diffusion.image_size={self.image_size} must be divisible by "
                             f"2**len(encoder_channels)={2 ** len(self.encoder_channels)}")
        if self.horizon % 2 ** (len(self.unet_channels) - 1):
            raise UserError(f"diffusion.horizon={self.horizon} must be divisible by "
                             f"2**(len(unet_channels)-1)={2 ** (len(self.unet_channels) - 1)}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise UserError(f"diffusion.num_inference_steps={self.num_inference_steps} exceeds "
                             f"num_train_timesteps={self.num_train_timesteps}")
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise UserError(f"diffusion.action_low/high need {self.action_dim} values each")
        if any(lo > hi for lo, hi in zip(self.action_low, self.action_high, strict=True)):
            raise UserError(f"diffusion.action_low={self.action_low} exceeds action_high={self.action_high}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise UserError(f"diffusion.ema_decay={self.ema_decay} must lie in [0, 1)")
        for name in ("lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise UserError(f"diffusion.{name}={getattr(self, name)} must be > 0")
        if self.weight_decay < 0:
            raise UserError(f"diffusion.weight_decay={self.weight_decay} must be >= 0")

    @classmethod
    def from_profile(cls, profile: str = "compact", **overrides: Any) -> DiffusionConfig:
        """The named profile with ``overrides`` applied (an override marks it ``custom`` only if it
        changes the architecture; training settings such as ``epochs`` keep the profile's name)."""
        if profile not in PROFILES:
            raise UserError(f"profile={profile!r} is unknown; allowed: {', '.join(PROFILES)}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise UserError(f"diffusion option {unknown[0]!r} is unknown; allowed: {', '.join(sorted(known))}")
        base = cls(**PROFILES[profile])
        cfg = replace(base, **overrides)
        if cfg.architecture() != base.architecture() and "profile" not in overrides:
            cfg = replace(cfg, profile="custom")
        return cfg

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DiffusionConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UserError(f"diffusion config key {unknown[0]!r} is unknown")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """JSON data (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def architecture(self) -> dict[str, Any]:
        """The fields that determine the weights' shapes and meaning (checked when a checkpoint loads)."""
        training = {"epochs", "batch_size", "lr", "weight_decay", "ema_decay", "grad_clip", "seed", "profile"}
        return {k: v for k, v in self.to_dict().items() if k not in training}


PROFILES: dict[str, dict[str, Any]] = {
    "compact": {
        "profile": "compact",
        "encoder": "cnn",
        "encoder_channels": (16, 32, 64, 64),
        "feature_dim": 128,
        "unet_channels": (64, 128),
        "step_embed_dim": 64,
        "epochs": 40,
        "lr": 3e-4,
    },
    "paper": {
        "profile": "paper",
        "encoder": "resnet18",
        "feature_dim": 256,
        "unet_channels": (256, 512, 1024),
        "step_embed_dim": 128,
        "epochs": 80,
        "lr": 1e-4,
    },
}


@dataclass(frozen=True)
class DiffusionPolicyOptions:
    """The options a configuration may set under ``stage2.options`` for ``type = "diffusion"``.

    ``checkpoint``: weights written by ``rodforesight train policy`` (``best.safetensors``; the JSON manifest
    beside it); empty: the shipped compact weights if present, else an untrained network (with a warning).
    ``profile``: the architecture of an untrained network. ``device``: ``cpu`` or ``cuda``. ``threads``:
    torch intra-op threads (0: leave torch's default). ``traced``: run the U-Net of each DDIM step as a
    TorchScript trace (same numbers, less per-op overhead).
    """

    checkpoint: str = ""
    profile: str = "compact"
    device: str = "cpu"
    threads: int = 0
    seed: int = 0
    traced: bool = True

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise UserError(f"profile={self.profile!r}; allowed: {', '.join(PROFILES)}")
        from rodforesight.sdk.options import check_device

        check_device(self.device, self.threads)
