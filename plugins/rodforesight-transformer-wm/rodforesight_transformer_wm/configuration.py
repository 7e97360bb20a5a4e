"""``TransformerWorldModelConfig`` and ``TransformerWorldModelOptions``: pure data, no torch.

The config holds the architecture, the loss scales (the GRU world model's, so the two are trained and
compared on equal terms) and the training settings the shared trainer reads from ``model.config``
(``epochs``, ``batch_size``, ``lr``, ``weight_decay``, ``ema_decay``, ``grad_clip``, ``seed``, and
``replicas`` for ``train world-model``). ``encoder`` holds the frozen policy's ``DiffusionConfig`` data,
so the mask encoder can start from the policy's encoder weights.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from rodforesight.core.task import Stage2Spec
from rodforesight.policies.world_models.gru.configuration import DELTA_SCALE, G_SCALE

_BOUNDS = Stage2Spec().bounds

#: Network profiles: field overrides of the defaults (which are the compact profile).
PROFILES: dict[str, dict[str, Any]] = {"compact": {}}

#: Fields that do not change the weights' shapes or meaning (not checked when a checkpoint loads).
TRAINING_FIELDS = frozenset({"profile", "epochs", "batch_size", "lr", "weight_decay", "ema_decay", "grad_clip",
                             "replicas", "seed", "source_weight", "delta_weight"})


def _default_encoder() -> dict[str, Any]:
    from rodforesight.policies.diffusion.configuration import DiffusionConfig

    return DiffusionConfig.from_profile("compact").to_dict()


@dataclass(frozen=True)
class TransformerWorldModelConfig:
    """A validated Transformer world-model configuration (defaults: the compact profile).

    Architecture: a causal pre-norm ``nn.TransformerEncoder`` of ``layers`` layers, ``heads`` heads,
    width ``d_model`` and feed-forward width ``ff`` over ``[condition token, u_1 .. u_horizon]``. Loss:
    ``source_weight · SmoothL1(y/s_g) + delta_weight · SmoothL1(δ/s_δ)`` with ``g_scale`` = s_g and
    ``delta_scale`` = s_δ. Training: AdamW(``lr``, ``weight_decay``), ``epochs``, ``batch_size``,
    ``replicas`` independent replicas (seeds ``seed``, ``seed + 1``, ...).
    """

    profile: str = "compact"
    encoder: dict[str, Any] = field(default_factory=_default_encoder)
    d_model: int = 128
    layers: int = 2
    heads: int = 4
    ff: int = 256
    dropout: float = 0.0
    horizon: int = 16
    action_dim: int = 6
    geometry_dim: int = 5
    g_scale: tuple[float, ...] = G_SCALE
    delta_scale: tuple[float, ...] = DELTA_SCALE
    source_weight: float = 0.5
    delta_weight: float = 1.0
    action_low: tuple[float, ...] = field(default_factory=lambda: tuple(_BOUNDS.low))
    action_high: tuple[float, ...] = field(default_factory=lambda: tuple(_BOUNDS.high))
    # training (compact: 8 epochs, batch 32, AdamW 3e-4, one replica)
    epochs: int = 8
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-6
    ema_decay: float = 0.0
    grad_clip: float = 1.0
    replicas: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"transformer.profile={self.profile!r} is unknown; allowed: {', '.join(PROFILES)}")
        for name in ("g_scale", "delta_scale", "action_low", "action_high"):
            value = getattr(self, name)
            if isinstance(value, str) or not hasattr(value, "__iter__"):
                raise ValueError(f"transformer.{name}={value!r} must be a list of numbers")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        for name in ("d_model", "layers", "heads", "ff", "horizon", "action_dim", "geometry_dim", "epochs",
                     "batch_size", "replicas"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"transformer.{name}={v!r} must be an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"transformer.seed={self.seed!r} must be an integer >= 0")
        if self.d_model % self.heads:
            raise ValueError(f"transformer.d_model={self.d_model} must be a multiple of heads={self.heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"transformer.dropout={self.dropout} must lie in [0, 1)")
        for name in ("g_scale", "delta_scale"):
            v = getattr(self, name)
            if len(v) != self.geometry_dim or any(not s > 0 for s in v):
                raise ValueError(f"transformer.{name}={list(v)} must be {self.geometry_dim} positive scales")
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise ValueError(f"transformer.action_low/high need {self.action_dim} values each")
        if any(lo > hi for lo, hi in zip(self.action_low, self.action_high, strict=True)):
            raise ValueError("transformer.action_low must not exceed action_high")
        for name in ("lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"transformer.{name}={getattr(self, name)} must be > 0")
        if self.weight_decay < 0:
            raise ValueError(f"transformer.weight_decay={self.weight_decay} must be >= 0")
        if self.source_weight < 0 or self.delta_weight < 0:
            raise ValueError("transformer.source_weight and transformer.delta_weight must be >= 0")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"transformer.ema_decay={self.ema_decay} must lie in [0, 1)")
        if not isinstance(self.encoder, dict) or "encoder" not in self.encoder:
            raise ValueError("transformer.encoder must be the policy's DiffusionConfig data (a table)")

    @classmethod
    def from_profile(cls, profile: str = "compact", **overrides: Any) -> TransformerWorldModelConfig:
        """The profile's configuration with ``overrides`` (unknown keys are an error naming the allowed ones)."""
        if profile not in PROFILES:
            raise ValueError(f"transformer world-model profile {profile!r} is unknown; allowed: {', '.join(PROFILES)}")
        return cls.from_dict({**PROFILES[profile], **overrides, "profile": profile})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransformerWorldModelConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"transformer config key {unknown[0]!r} is unknown; allowed: {', '.join(sorted(known))}")
        return cls(**data)

    def with_encoder(self, encoder: dict[str, Any]) -> TransformerWorldModelConfig:
        """The same configuration with another policy encoder architecture."""
        return replace(self, encoder=dict(encoder))

    def to_dict(self) -> dict[str, Any]:
        """JSON data (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def architecture(self) -> dict[str, Any]:
        """The fields that determine the weights' shapes and meaning (checked when a checkpoint loads)."""
        return {k: v for k, v in self.to_dict().items() if k not in TRAINING_FIELDS}


@dataclass(frozen=True)
class TransformerWorldModelOptions:
    """The options a configuration may set under ``world_model.options`` for ``type = "transformer"``.

    ``checkpoint``: weights written by ``rodforesight train world-model --world-model transformer``; empty:
    the plugin's shipped ``weights/compact.safetensors`` if present, else an untrained network (with a
    warning). ``device``: ``cpu``, ``cuda`` or ``cuda:N``. ``threads``: torch intra-op threads (0: leave
    torch's default). ``seed``: initialisation of the untrained network.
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
