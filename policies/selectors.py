"""Chunk selectors beyond the paper's rule.

``disagreement``: the paper's rule applied to a pessimistic score, so that a candidate the world-model
replicas disagree on must look clearly better to be chosen: per candidate the members' predicted tilt
after ``execute`` actions gives mean + ``kappa`` · std (the upper bound of a one-sided band), ties within
``tol`` are broken the same way on the radial error, then by candidate index. With ``kappa = 0`` it is
the paper's rule on the member mean. Without members (a single world model) it falls back to that rule.

``margin``: the policy's first proposal unless the paper's choice is predicted better by more than the
world model can tell apart: its tilt lower by ``tilt_margin_deg``, or its tilt no worse and its radial
error lower by ``radial_margin_mm``. Why: a world model ranks candidates by predicted differences, and a
difference below its own error selects on that error (the rule then prefers the chunks the model is
wrong about). The defaults are one standard deviation of the difference of two independent errors,
√2 × the shipped GRU's RMSE of the predicted change in contact on the held-out hole cells (0.224°,
0.159 mm; docs/results/wm-diagnostics/).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.policy import select_chunk


@dataclass(frozen=True)
class DisagreementSelectorOptions:
    """``kappa``: weight of the replicas' spread (std, same units as the error); ``tol``: tie tolerance."""

    kappa: float = 1.0
    tol: float = 1e-9

    def __post_init__(self) -> None:
        if not self.kappa >= 0:
            raise UserError(f"kappa={self.kappa!r} must be >= 0")
        if not self.tol >= 0:
            raise UserError(f"tol={self.tol!r} must be >= 0")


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


@dataclass(frozen=True)
class MarginSelectorOptions:
    """Margins (° of tilt, mm of radial error) a candidate must win by to replace the first proposal."""

    tilt_margin_deg: float = 0.32
    radial_margin_mm: float = 0.22

    def __post_init__(self) -> None:
        for name in ("tilt_margin_deg", "radial_margin_mm"):
            if not getattr(self, name) >= 0:
                raise UserError(f"{name}={getattr(self, name)!r} must be >= 0")


class MarginSelector:
    """The first proposal unless the paper's choice is predicted better by more than the margins."""

    uses_members = False

    def __init__(self, tilt_margin_deg: float = 0.32, radial_margin_mm: float = 0.22) -> None:
        opts = MarginSelectorOptions(tilt_margin_deg, radial_margin_mm)
        self.tilt_margin, self.radial_margin = float(opts.tilt_margin_deg), float(opts.radial_margin_mm)

    def select(self, predicted: np.ndarray, chunks: np.ndarray, execute: int) -> int:
        """0, or the paper's choice when it wins on tilt, or on radial at no worse tilt, by a margin."""
        best = select_chunk(predicted, execute)
        g = np.asarray(predicted, dtype=float)[:, execute]
        tilt, radial = tilt_error(g), radial_error(g)
        if tilt[best] < tilt[0] - self.tilt_margin:
            return best
        if tilt[best] <= tilt[0] and radial[best] < radial[0] - self.radial_margin:
            return best
        return 0
