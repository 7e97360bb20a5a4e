"""Chunk selectors beyond the paper's rule.

``disagreement``: the paper's rule applied to a pessimistic score, so that a candidate the world-model
replicas disagree on must look clearly better to be chosen: per candidate the members' predicted tilt
after ``execute`` actions gives mean + ``kappa`` · std (the upper bound of a one-sided band), ties within
``tol`` are broken the same way on the radial error, then by candidate index. With ``kappa = 0`` it is
the paper's rule on the member mean. Without members (a single world model) it falls back to that rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.policy import select_chunk


@dataclass(frozen=True)
class DisagreementSelectorOptions:
    """``kappa``: weight of the replicas' spread (std, same units as the error); ``tol``: tie tolerance."""

    kappa: float = 1.0
    tol: float = 1e-9

    def __post_init__(self) -> None:
        if not self.kappa >= 0:
            raise ValueError(f"kappa={self.kappa!r} must be >= 0")
        if not self.tol >= 0:
            raise ValueError(f"tol={self.tol!r} must be >= 0")


def pessimistic_errors(members: np.ndarray, execute: int, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate (tilt, radial) mean + ``kappa`` · std over members after ``execute`` actions."""
    g = np.asarray(members, dtype=float)[:, :, execute]  # [M, k, 5]
    tilt, radial = tilt_error(g), radial_error(g)
    return tilt.mean(0) + kappa * tilt.std(0), radial.mean(0) + kappa * radial.std(0)


class DisagreementSelector:
    """Ensemble-disagreement selection: the paper's rule on the members' pessimistic predicted errors."""

    uses_members = True

    def __init__(self, kappa: float = 1.0, tol: float = 1e-9) -> None:
        opts = DisagreementSelectorOptions(kappa, tol)
        self.kappa, self.tol = float(opts.kappa), float(opts.tol)

    def select(self, predicted: np.ndarray, chunks: np.ndarray, execute: int,
               members: np.ndarray | None = None) -> int:
        """Index of the chunk with the smallest pessimistic tilt, then radial error, then index."""
        if members is None or len(members) < 2:
            return select_chunk(predicted, execute, self.tol)
        tilt, radial = pessimistic_errors(members, execute, self.kappa)
        best = np.flatnonzero(tilt <= tilt.min() + self.tol)
        best = best[radial[best] <= radial[best].min() + self.tol]
        return int(best.min())
