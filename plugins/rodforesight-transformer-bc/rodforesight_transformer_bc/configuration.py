"""``TransformerBCConfig`` and ``TransformerBCOptions``: pure data, no torch.

The config holds the architecture, the action box the outputs are normalised by (the one-stage task's,
:data:`~rodforesight.core.task.ONE_STAGE_TASK`) and the training settings the shared trainer reads from
``model.config`` (``epochs``, ``batch_size``, ``lr``, ``weight_decay``, ``ema_decay``, ``grad_clip``,
``seed``). ``encoder`` holds a ``DiffusionConfig``'s data: the mask encoder is the diffusion policy's
architecture (shared over views and times, view and time embeddings), trained here from scratch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from rodforesight.core.task import ONE_STAGE_BOUNDS

#: Fields that do not change the weights' shapes or meaning (not checked when a checkpoint loads).
TRAINING_FIELDS = frozenset({"profile", "epochs", "batch_size", "lr", "weight_decay", "ema_decay", "grad_clip",
                             "seed", "dropout"})


def _encoder(profile: str) -> dict[str, Any]:
    from rodforesight.policies.diffusion.configuration import DiffusionConfig

    return DiffusionConfig.from_profile(profile).to_dict()


#: Network profiles: field overrides of the defaults (which are the compact profile).
PROFILES: dict[str, dict[str, Any]] = {
    "compact": {},
    "paper": {"d_model": 256, "layers": 4, "ff": 1024, "epochs": 80, "lr": 1e-4},
}


@dataclass(frozen=True)
class TransformerBCConfig:
    """A validated behaviour-cloning configuration (defaults: the compact profile).

    Architecture: the mask encoder gives a condition c; a pre-norm ``nn.TransformerEncoder`` of ``layers``
    layers, ``heads`` heads, width ``d_model`` and feed-forward ``ff`` runs over ``[c token, q_1 .. q_H]``
    (learned per-step queries); a head maps each query's output to a normalised action (tanh, then the
    box). Loss: mean squared error of the normalised actions over the valid steps. Deterministic: one
    sequence per observation.
    """

    profile: str = "compact"
    encoder: dict[str, Any] = field(default_factory=lambda: _encoder("compact"))
    d_model: int = 128
    layers: int = 3
    heads: int = 4
    ff: int = 256
    dropout: float = 0.1
    horizon: int = 16
    action_dim: int = 6
    action_low: tuple[float, ...] = field(default_factory=lambda: ONE_STAGE_BOUNDS.low)
    action_high: tuple[float, ...] = field(default_factory=lambda: ONE_STAGE_BOUNDS.high)
    # training (compact: 30 epochs, batch 64, AdamW 3e-4, EMA 0.999)
    epochs: int = 30
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    ema_decay: float = 0.999
    grad_clip: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"transformer-bc.profile={self.profile!r} is unknown; allowed: {', '.join(PROFILES)}")
        for name in ("action_low", "action_high"):
            value = getattr(self, name)
            if isinstance(value, str) or not hasattr(value, "__iter__"):
                raise ValueError(f"transformer-bc.{name}={value!r} must be a list of numbers")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        for name in ("d_model", "layers", "heads", "ff", "horizon", "action_dim", "epochs", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"transformer-bc.{name}={v!r} must be an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"transformer-bc.seed={self.seed!r} must be an integer >= 0")
        if self.d_model % self.heads:
            raise ValueError(f"transformer-bc.d_model={self.d_model} must be a multiple of heads={self.heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"transformer-bc.dropout={self.dropout} must lie in [0, 1)")
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise ValueError(f"transformer-bc.action_low/high need {self.action_dim} values each")
        if any(lo > hi for lo, hi in zip(self.action_low, self.action_high, strict=True)):
            raise ValueError(f"transformer-bc.action_low={list(self.action_low)} exceeds "
                             f"action_high={list(self.action_high)}")
        for name in ("lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"transformer-bc.{name}={getattr(self, name)} must be > 0")
        if self.weight_decay < 0:
            raise ValueError(f"transformer-bc.weight_decay={self.weight_decay} must be >= 0")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"transformer-bc.ema_decay={self.ema_decay} must lie in [0, 1)")
        if not isinstance(self.encoder, dict) or "encoder" not in self.encoder:
            raise ValueError("transformer-bc.encoder must be a DiffusionConfig's data (a table with 'encoder')")
        if self.encoder.get("horizon", self.horizon) != self.horizon:
            raise ValueError(f"transformer-bc.encoder has horizon {self.encoder.get('horizon')}, the policy "
                             f"{self.horizon}")

    @classmethod
    def from_profile(cls, profile: str = "compact", **overrides: Any) -> TransformerBCConfig:
        """The profile's configuration with ``overrides`` (unknown keys are an error naming the allowed ones);
        the ``paper`` profile's mask encoder is the diffusion policy's paper encoder (ResNet-18, GroupNorm)."""
        if profile not in PROFILES:
            raise ValueError(f"transformer-bc profile {profile!r} is unknown; allowed: {', '.join(PROFILES)}")
        return cls.from_dict({"encoder": _encoder(profile), **PROFILES[profile], **overrides, "profile": profile})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransformerBCConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"transformer-bc config key {unknown[0]!r} is unknown; "
                             f"allowed: {', '.join(sorted(known))}")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """JSON data (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def architecture(self) -> dict[str, Any]:
        """The fields that determine the weights' shapes and meaning (checked when a checkpoint loads)."""
        return {k: v for k, v in self.to_dict().items() if k not in TRAINING_FIELDS}


@dataclass(frozen=True)
class TransformerBCOptions:
    """The options a configuration may set under ``stage2.options`` for ``type = "transformer-bc"``.

    ``checkpoint``: weights written by ``rodforesight train policy --policy transformer-bc``; empty: the
    distribution's shipped compact weights if present, else an untrained network (with a warning).
    ``device``: ``cpu`` or ``cuda``. ``threads``: torch intra-op threads (0: torch's default).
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
