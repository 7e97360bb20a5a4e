"""Paired statistics between controllers evaluated on the same cases: the exact McNemar test."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from math import comb

from rodforesight.core.errors import UserError


@dataclass(frozen=True)
class McNemarResult:
    """Discordant pair counts and the exact two-sided p-value."""

    a_only: int  # cases A solved and B did not
    b_only: int  # cases B solved and A did not
    both: int
    neither: int
    p_value: float

    @property
    def discordant(self) -> int:
        """Number of cases on which the two controllers disagree."""
        return self.a_only + self.b_only


def exact_binomial_two_sided(k: int, n: int) -> float:
    """Two-sided exact binomial p-value of ``k`` successes in ``n`` trials at p = 1/2.

    ``min(1, 2 · P[X ≤ min(k, n − k)])``; with p = 1/2 the distribution is symmetric, so this equals
    the sum of the probabilities of all outcomes no more likely than the observed one.
    """
    if n < 0 or not 0 <= k <= n:
        raise UserError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 1.0
    tail = sum(comb(n, i) for i in range(min(k, n - k) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def mcnemar(a: Sequence[bool], b: Sequence[bool]) -> McNemarResult:
    """Exact paired McNemar test of two controllers' per-case successes (same cases, same order)."""
    if len(a) != len(b):
        raise UserError(f"paired outcomes must have equal length, got {len(a)} and {len(b)}")
    a_only = sum(bool(x) and not bool(y) for x, y in zip(a, b, strict=True))
    b_only = sum(bool(y) and not bool(x) for x, y in zip(a, b, strict=True))
    both = sum(bool(x) and bool(y) for x, y in zip(a, b, strict=True))
    neither = len(a) - a_only - b_only - both
    return McNemarResult(a_only, b_only, both, neither, exact_binomial_two_sided(a_only, a_only + b_only))
