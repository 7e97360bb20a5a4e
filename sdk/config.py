"""Network configurations of learned components: pure data (no torch), validated, stored in checkpoints.

:class:`NetworkConfig` holds what every frame-based network has (the mask encoder's architecture, the
action box, the chunk shape and the shared trainer's settings); :class:`WorldModelConfig` adds the world
models' geometry scales and loss weights. A plugin's config is a subclass that adds its own fields and
declares its checks as class attributes, so validation, profiles, ``from_dict``/``to_dict`` and the
architecture a checkpoint is checked against come from here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, ClassVar

from rodforesight.core.errors import UserError
from rodforesight.core.task import Stage2Spec
from rodforesight.policies.diffusion.configuration import DiffusionConfig

#: s_g and s_δ: the geometry and per-step change scales the world models' loss divides by (mm, mm, mm, deg, deg).
G_SCALE = (2.5, 2.5, 15.0, 10.0, 10.0)
DELTA_SCALE = (1.0, 1.0, 4.0, 8.0, 8.0)
STAGE2_BOUNDS = Stage2Spec().bounds


def encoder_config(profile: str = "compact", **overrides: Any) -> dict[str, Any]:
    """The mask encoder's architecture as config data: the diffusion policy's ``profile`` with ``overrides``
    (e.g. ``image_size=16, encoder_channels=(8, 8)``); a policy checkpoint's encoder fits this data."""
    return DiffusionConfig.from_profile(profile, **overrides).to_dict()


def encoder_settings(data: dict[str, Any]) -> DiffusionConfig:
    """The validated encoder settings of config data made by :func:`encoder_config` (or a policy manifest)."""
    return DiffusionConfig.from_dict(data)


@dataclass(frozen=True)
class NetworkConfig:
    """A validated configuration of a frame-based network; subclass it and add fields.

    Class attributes a subclass may set: ``NAME`` (the prefix of its error messages), ``PROFILES`` (field
    overrides per profile; the defaults are the ``compact`` profile), ``TRAINING_FIELDS`` (fields that do
    not change the weights, left out of the checkpoint check), ``POSITIVE`` (integer fields >= 1),
    ``FRACTIONS`` (fields in [0, 1)), ``SCALES`` (tuples of positive numbers), ``MULTIPLES`` (``(a, b)``:
    field ``a`` a multiple of field ``b``).
    """

    NAME: ClassVar[str] = "network"
    PROFILES: ClassVar[dict[str, dict[str, Any]]] = {"compact": {}}
    TRAINING_FIELDS: ClassVar[frozenset[str]] = frozenset(
        {"profile", "epochs", "batch_size", "lr", "weight_decay", "ema_decay", "grad_clip", "seed"})
    POSITIVE: ClassVar[tuple[str, ...]] = ()
    FRACTIONS: ClassVar[tuple[str, ...]] = ()
    SCALES: ClassVar[tuple[str, ...]] = ()
    MULTIPLES: ClassVar[tuple[tuple[str, str], ...]] = ()

    profile: str = "compact"
    encoder: dict[str, Any] = field(default_factory=encoder_config)
    horizon: int = 16
    action_dim: int = 6
    action_low: tuple[float, ...] = field(default_factory=lambda: tuple(STAGE2_BOUNDS.low))
    action_high: tuple[float, ...] = field(default_factory=lambda: tuple(STAGE2_BOUNDS.high))
    epochs: int = 8
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-6
    ema_decay: float = 0.0
    grad_clip: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        n = self.NAME
        if self.profile not in self.PROFILES:
            raise UserError(f"{n}.profile={self.profile!r} is unknown; allowed: {', '.join(self.PROFILES)}")
        for name in ("action_low", "action_high", *self.SCALES):
            value = getattr(self, name)
            if isinstance(value, str) or not hasattr(value, "__iter__"):
                raise UserError(f"{n}.{name}={value!r} must be a list of numbers")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        for name in ("horizon", "action_dim", "epochs", "batch_size", *self.POSITIVE):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise UserError(f"{n}.{name}={v!r} must be an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise UserError(f"{n}.seed={self.seed!r} must be an integer >= 0")
        for a, b in self.MULTIPLES:
            if getattr(self, a) % getattr(self, b):
                raise UserError(f"{n}.{a}={getattr(self, a)} must be a multiple of {b}={getattr(self, b)}")
        for name in ("ema_decay", *self.FRACTIONS):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise UserError(f"{n}.{name}={getattr(self, name)} must lie in [0, 1)")
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise UserError(f"{n}.action_low/high need {self.action_dim} values each")
        if any(lo > hi for lo, hi in zip(self.action_low, self.action_high, strict=True)):
            raise UserError(f"{n}.action_low={list(self.action_low)} exceeds action_high={list(self.action_high)}")
        for name in ("lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise UserError(f"{n}.{name}={getattr(self, name)} must be > 0")
        if self.weight_decay < 0:
            raise UserError(f"{n}.weight_decay={self.weight_decay} must be >= 0")
        if not isinstance(self.encoder, dict) or "encoder" not in self.encoder:
            raise UserError(f"{n}.encoder must be the mask encoder's config data (a table, see encoder_config)")
        if self.encoder.get("horizon", self.horizon) != self.horizon:
            raise UserError(f"{n}.encoder has horizon {self.encoder.get('horizon')}, the network {self.horizon}")

    @classmethod
    def profile_fields(cls, profile: str) -> dict[str, Any]:
        """The field overrides of ``profile`` (a subclass may add e.g. the profile's encoder)."""
        return dict(cls.PROFILES[profile])

    @classmethod
    def from_profile(cls, profile: str = "compact", **overrides: Any) -> NetworkConfig:
        """The profile's configuration with ``overrides`` (unknown keys are an error naming the allowed ones)."""
        if profile not in cls.PROFILES:
            raise UserError(f"{cls.NAME} profile {profile!r} is unknown; allowed: {', '.join(cls.PROFILES)}")
        return cls.from_dict({**cls.profile_fields(profile), **overrides, "profile": profile})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NetworkConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UserError(f"{cls.NAME} config key {unknown[0]!r} is unknown; allowed: {', '.join(sorted(known))}")
        return cls(**data)

    def with_encoder(self, encoder: dict[str, Any]) -> NetworkConfig:
        """The same configuration with another mask encoder architecture (e.g. a frozen policy's)."""
        return replace(self, encoder=dict(encoder))

    def to_dict(self) -> dict[str, Any]:
        """JSON data (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def architecture(self) -> dict[str, Any]:
        """The fields that determine the weights' shapes and meaning (checked when a checkpoint loads)."""
        return {k: v for k, v in self.to_dict().items() if k not in self.TRAINING_FIELDS}


@dataclass(frozen=True)
class WorldModelConfig(NetworkConfig):
    """A world-model network's configuration: geometry size, loss scales s_g and s_δ, loss weights, replicas.

    The loss is ``source_weight · SmoothL1(y/s_g) + delta_weight · SmoothL1(δ/s_δ)``
    (:meth:`rodforesight.sdk.WorldModelNet.compute_loss`); ``replicas`` is how many independent networks
    ``rodforesight train world-model`` trains, the lowest validation loss kept.
    """

    TRAINING_FIELDS: ClassVar[frozenset[str]] = NetworkConfig.TRAINING_FIELDS | {"replicas", "source_weight",
                                                                                 "delta_weight"}
    SCALES: ClassVar[tuple[str, ...]] = ("g_scale", "delta_scale")

    geometry_dim: int = 5
    g_scale: tuple[float, ...] = G_SCALE
    delta_scale: tuple[float, ...] = DELTA_SCALE
    source_weight: float = 0.5
    delta_weight: float = 1.0
    replicas: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.NAME
        for name in ("geometry_dim", "replicas"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise UserError(f"{n}.{name}={v!r} must be an integer >= 1")
        for name in ("g_scale", "delta_scale"):
            v = getattr(self, name)
            if len(v) != self.geometry_dim or any(not s > 0 for s in v):
                raise UserError(f"{n}.{name}={list(v)} must be {self.geometry_dim} positive scales")
        if self.source_weight < 0 or self.delta_weight < 0:
            raise UserError(f"{n}.source_weight and {n}.delta_weight must be >= 0")


@dataclass(frozen=True)
class TransformerShape:
    """The shape of a pre-norm Transformer stack (:func:`rodforesight.sdk.transformer_stack`), mixed into a
    config: ``class MyConfig(TransformerShape, WorldModelConfig)``; its checks come with it."""

    POSITIVE: ClassVar[tuple[str, ...]] = ("d_model", "layers", "heads", "ff")
    FRACTIONS: ClassVar[tuple[str, ...]] = ("dropout",)
    MULTIPLES: ClassVar[tuple[tuple[str, str], ...]] = (("d_model", "heads"),)

    d_model: int = 128
    layers: int = 2
    heads: int = 4
    ff: int = 256
    dropout: float = 0.0
