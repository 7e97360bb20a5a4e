"""``GRUWorldModelConfig``: architecture, loss scales and training settings of the GRU world model.

The mask encoder has the policy's architecture (``encoder`` holds the policy's DiffusionConfig data), so
it can be initialised from the frozen policy's encoder weights, as the paper does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from rodforesight.core.task import Stage2Spec

_BOUNDS = Stage2Spec().bounds
G_SCALE = (2.5, 2.5, 15.0, 10.0, 10.0)  # s_g: mm, mm, mm, deg, deg
DELTA_SCALE = (1.0, 1.0, 4.0, 8.0, 8.0)  # s_δ
# Training settings per profile: the paper's 40 epochs, and a compact run that fits an hour on 2 CPU cores
# with its three replicas (the architecture is the same; the encoder follows the policy checkpoint).
PROFILES: dict[str, dict[str, Any]] = {"compact": {"epochs": 10}, "paper": {"epochs": 40}}


def _default_encoder() -> dict[str, Any]:
    from rodforesight.policies.diffusion.configuration import DiffusionConfig

    return DiffusionConfig.from_profile("compact").to_dict()


@dataclass(frozen=True)
class GRUWorldModelConfig:
    """A validated GRU world-model configuration."""

    profile: str = "compact"
    encoder: dict[str, Any] = field(default_factory=_default_encoder)
    hidden: int = 256
    embed_dim: int = 128
    horizon: int = 16
    action_dim: int = 6
    geometry_dim: int = 5
    g_scale: tuple[float, ...] = G_SCALE
    delta_scale: tuple[float, ...] = DELTA_SCALE
    source_weight: float = 0.5
    delta_weight: float = 1.0
    action_low: tuple[float, ...] = field(default_factory=lambda: tuple(_BOUNDS.low))
    action_high: tuple[float, ...] = field(default_factory=lambda: tuple(_BOUNDS.high))
    # training (paper: 40 epochs, batch 32, AdamW 3e-4, three replicas)
    epochs: int = 40
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-6
    ema_decay: float = 0.0
    grad_clip: float = 1.0
    replicas: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("g_scale", "delta_scale", "action_low", "action_high"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        for name in ("hidden", "embed_dim", "horizon", "action_dim", "geometry_dim", "epochs", "batch_size",
                     "replicas"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"gru.{name}={v!r} must be an integer >= 1")
        for name in ("g_scale", "delta_scale"):
            v = getattr(self, name)
            if len(v) != self.geometry_dim or any(s <= 0 for s in v):
                raise ValueError(f"gru.{name}={list(v)} must be {self.geometry_dim} positive scales")
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise ValueError(f"gru.action_low/high need {self.action_dim} values each")
        for name in ("lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"gru.{name}={getattr(self, name)} must be > 0")
        if self.source_weight < 0 or self.delta_weight < 0:
            raise ValueError("gru.source_weight and gru.delta_weight must be >= 0")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"gru.ema_decay={self.ema_decay} must lie in [0, 1)")
        if not isinstance(self.encoder, dict) or "encoder" not in self.encoder:
            raise ValueError("gru.encoder must be the policy's DiffusionConfig data (a table)")

    @classmethod
    def from_profile(cls, profile: str, **overrides: Any) -> GRUWorldModelConfig:
        """The profile's settings (``compact`` or ``paper``) with ``overrides`` on top."""
        if profile not in PROFILES:
            raise ValueError(f"world-model profile {profile!r} is unknown; allowed: {', '.join(PROFILES)}")
        return cls(**{"profile": profile, **PROFILES[profile], **overrides})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GRUWorldModelConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"gru config key {unknown[0]!r} is unknown; allowed: {', '.join(sorted(known))}")
        return cls(**data)

    def with_encoder(self, encoder: dict[str, Any]) -> GRUWorldModelConfig:
        """The same configuration with another policy encoder architecture."""
        return replace(self, encoder=dict(encoder))

    def to_dict(self) -> dict[str, Any]:
        """JSON data (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def architecture(self) -> dict[str, Any]:
        """The fields that determine the weights' shapes and meaning (checked when a checkpoint loads)."""
        training = {"epochs", "batch_size", "lr", "weight_decay", "ema_decay", "grad_clip", "replicas", "seed",
                    "profile", "source_weight", "delta_weight"}
        return {k: v for k, v in self.to_dict().items() if k not in training}


@dataclass(frozen=True)
class GRUWorldModelOptions:
    """The options a configuration may set under ``world_model.options`` for ``type = "gru"``.

    ``checkpoint``: weights written by ``rodforesight train world-model``; empty: the shipped compact
    weights if present, else an untrained network (with a warning). ``device``: ``cpu`` or ``cuda``.
    ``threads``: torch intra-op threads (0: leave torch's default).
    """

    checkpoint: str = ""
    device: str = "cpu"
    threads: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise ValueError(f"device={self.device!r}; allowed: cpu, cuda, cuda:N")
        if self.threads < 0:
            raise ValueError(f"threads={self.threads} must be >= 0")
