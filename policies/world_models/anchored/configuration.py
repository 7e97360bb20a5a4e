"""``AnchoredWorldModelConfig``: how the anchored world model starts and how wide its residual GRU is.

``source`` says where the current geometry y_t comes from: ``estimate`` (the perception estimate of the
latest frame, as Stage 1 and the references use it), ``fused`` (that estimate plus a correction learned
from the frames, zero at initialisation) or ``learned`` (the source head's estimate from the frames alone,
as the GRU's; the rigid prior then starts from it). ``residual`` switches the learned correction of the rigid-rod
change on (off: the rigid lever alone, a check of the prior). ``lever_mm`` is the grasp lever until an
episode's reset gives the case's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from rodforesight.core.errors import UserError
from rodforesight.sdk import LearnedOptions, WorldModelConfig

SOURCES = ("estimate", "fused", "learned")


@dataclass(frozen=True)
class AnchoredWorldModelConfig(WorldModelConfig):
    """A validated anchored world-model configuration (the GRU's width; training as the GRU's profiles)."""

    NAME: ClassVar[str] = "anchored"
    PROFILES: ClassVar[dict[str, dict[str, Any]]] = {"compact": {"epochs": 10}, "paper": {"epochs": 40}}
    POSITIVE: ClassVar[tuple[str, ...]] = ("hidden", "embed_dim")

    hidden: int = 256
    embed_dim: int = 128
    source: str = "estimate"
    residual: bool = True
    lever_mm: float = 75.0
    epochs: int = 40

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.source not in SOURCES:
            raise UserError(f"anchored.source={self.source!r}; allowed: {', '.join(SOURCES)}")
        if isinstance(self.lever_mm, bool) or not isinstance(self.lever_mm, int | float) or not 0 < self.lever_mm < 1e4:
            raise UserError(f"anchored.lever_mm={self.lever_mm!r} must lie in (0, 1e4) mm")
        if not isinstance(self.residual, bool):
            raise UserError(f"anchored.residual={self.residual!r} must be true or false")


class AnchoredWorldModelOptions(LearnedOptions):
    """The options a configuration may set under ``world_model.options`` for ``type = "anchored"``
    (:class:`~rodforesight.sdk.LearnedOptions`: checkpoint, device, threads, seed)."""
