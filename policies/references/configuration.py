"""Validated options of the Stage 2 reference policies."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rodforesight.core.errors import UserError


@dataclass(frozen=True)
class StraightConfig:
    """``straight``: push along +y at a fixed fraction of the axial bound, nothing else."""

    speed_fraction: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.speed_fraction, int | float) and 0.0 < self.speed_fraction <= 1.0):
            raise UserError(f"straight.speed_fraction={self.speed_fraction!r} must lie in (0, 1]")


@dataclass(frozen=True)
class NoisyExpertConfig:
    """``noisy-expert``: the privileged expert's chunk plus i.i.d. Gaussian noise on every action.

    ``noise`` is the standard deviation as a fraction of each component's half-range of the Stage 2
    bounds (0.5 mm transverse, 0.125 mm axial, 1° rotation), so one number sizes all components. The
    axial push is left clean unless ``axial`` is true: clipped to [0, 0.25] mm, noise there only slows the
    insertion down against the control budget, it does not take the rod off the hole axis.
    """

    noise: float = 0.2
    axial: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.noise, int | float) and math.isfinite(self.noise) and self.noise >= 0.0):
            raise UserError(f"noisy-expert.noise={self.noise!r} must be a finite number >= 0")


@dataclass(frozen=True)
class MeanChunkConfig:
    """``mean-chunk``: the mean training chunk of a demonstration set (``data``: a collect folder or store)."""

    data: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.data, str) or not self.data:
            raise UserError("mean-chunk.data must name a demonstration set (a collect output folder)")
