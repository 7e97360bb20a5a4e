"""Summaries of evaluated episodes: success rates per stage and overall, per material, failure reasons."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rodforesight.core.rollout.runner import EpisodeResult


def summarise(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Success rates per stage and overall (every case in the overall denominator), failure reasons."""
    n = len(results)
    s1 = [r for r in results if r.stage1_success]
    s2 = [r for r in s1 if r.stage2_success]
    reasons: dict[str, int] = {}
    for r in results:
        if r.failure:
            key = r.failure.split(" (")[0]
            reasons[key] = reasons.get(key, 0) + 1
    hr = [r.handoff_radial_mm for r in s1]
    ht = [r.handoff_tilt_deg for r in s1]
    return {
        "cases": n,
        "stage1_success": len(s1), "stage1_rate": len(s1) / n if n else 0.0,
        "stage2_success": len(s2), "stage2_rate": len(s2) / len(s1) if s1 else 0.0,
        "overall_rate": len(s2) / n if n else 0.0,
        "median_handoff_radial_mm": float(np.median(hr)) if hr else None,
        "median_handoff_tilt_deg": float(np.median(ht)) if ht else None,
        "failures": reasons,
        "per_material": {
            m: {"cases": sum(r.material == m for r in results),
                "overall_rate": float(np.mean([r.success for r in results if r.material == m]))}
            for m in sorted({r.material for r in results})
        },
    }


def errors_line(errored: int, total: int, what: str = "cases", detail: str = "") -> str:
    """A run's closing line about its jobs that ended in an error (raised, or their worker died: not a task
    failure), or ``""`` when none did; ``detail`` says where the messages are kept."""
    if not errored:
        return ""
    where = f" ({detail})" if detail else ""
    if errored >= total:
        return f"error: all {total} {what} ended in an error, not a task failure{where}; nothing was completed"
    return (f"warning: {errored} of {total} {what} ended in an error, not a task failure{where}; "
            f"re-running retries them")


def errors_exit_code(errored: int, total: int) -> int:
    """The exit status of a run whose every job ended in an error (1), else 0: a script that checks the
    status never mistakes a run that tried nothing for one that tried and failed."""
    return 1 if total and errored >= total else 0
