"""How hard is a task variant? Stage 2 success of the trivial references and the expert, paired per case.

For each cell of (rod end shape × sensing profile) every case runs Stage 1 once and then, from the same
hand-off, the ``straight`` push, the ``noisy-expert`` at a few noise levels and the privileged
``expert``. A variant on which ``straight`` already succeeds cannot tell controllers apart; one on which
the expert fails is not solvable from the hand-off. Results resume per (cell, case).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rodforesight.core.cases import InsertionCase
from rodforesight.core.config import RunConfig, apply_override, build
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.paired import Stage2Variant, run_paired, success_table

END_KEY = "task.rod.end.shape"
SENSING_KEY = "perception.sensing"


@dataclass(frozen=True)
class DifficultyPlan:
    """The cells and the controllers of a difficulty sweep."""

    ends: tuple[str, ...] = ("flat", "hemisphere")
    sensing: tuple[str, ...] = ("realistic", "clean")
    noise: tuple[float, ...] = (0.1, 0.3, 0.6)

    def __post_init__(self) -> None:
        if not self.ends or not self.sensing:
            raise UserError("a difficulty sweep needs at least one rod end and one sensing profile")
        if any(not (n >= 0) for n in self.noise):
            raise UserError(f"noise levels {list(self.noise)} must all be >= 0")

    def variants(self) -> tuple[Stage2Variant, ...]:
        """``straight``, ``noisy-expert`` at each noise level, ``expert``."""
        out = [Stage2Variant("straight", {"type": "straight", "options": {}})]
        out += [Stage2Variant(f"noisy-expert@{n:g}", {"type": "noisy-expert", "options": {"noise": float(n)}})
                for n in self.noise]
        out.append(Stage2Variant("expert", {"type": "expert", "options": {}}))
        return tuple(out)

    def cells(self) -> list[tuple[str, str]]:
        """Every (rod end, sensing profile) pair."""
        return list(itertools.product(self.ends, self.sensing))


def cell_config(base: RunConfig, end: str, sensing: str) -> RunConfig:
    """The base configuration with the cell's rod end and sensing profile."""
    data = base.to_dict()
    apply_override(data, f'{END_KEY}="{end}"')
    apply_override(data, f'{SENSING_KEY}="{sensing}"')
    return build(RunConfig, data)


def run_difficulty(cases: Sequence[InsertionCase], base: RunConfig, plan: DifficultyPlan, out: Path,
                   progress: bool = True) -> dict[str, Any]:
    """Run every cell (resuming finished cases), write ``difficulty.json``, ``difficulty.md`` and the plot."""
    if not cases:
        raise UserError("the difficulty sweep needs at least one case")
    out.mkdir(parents=True, exist_ok=True)
    variants = plan.variants()
    names = [v.name for v in variants]
    report: dict[str, Any] = {"cases": len(cases), "variants": names, "noise": list(plan.noise), "cells": {}}
    for end, sensing in plan.cells():
        cfg = cell_config(base, end, sensing)
        ordered = run_paired(cases, cfg, variants, out / "cells" / f"{end}-{sensing}", f"{end}/{sensing}",
                             progress)
        handed = sum(r["stage1_success"] for r in ordered)
        report["cells"][f"{end}/{sensing}"] = {
            "end": end, "sensing": sensing, "stage1_success": handed,
            "stage1_rate": handed / len(ordered),
            "variants": success_table(ordered, names),
        }
    (out / "difficulty.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "difficulty.md").write_text(markdown(report))
    plot(report, out / "difficulty.png")
    return report


def markdown(report: dict[str, Any]) -> str:
    """One row per cell: Stage 1 hand-offs, then Stage 2 success of each variant (and solver failures)."""
    names = report["variants"]
    head = "| rod end | sensing | Stage 1 | " + " | ".join(names) + " | solver failures (max) |"
    lines = [head, "|" + " --- |" * (len(names) + 4)]
    for cell in report["cells"].values():
        v = cell["variants"]
        worst = max(x["solver_failure_rate"] for x in v.values())
        lines.append(
            f"| {cell['end']} | {cell['sensing']} | {cell['stage1_success']}/{report['cases']} | "
            + " | ".join(f"{x['stage2_success']}/{x['handoffs']} ({100 * x['stage2_rate']:.0f} %)"
                         for x in (v[n] for n in names))
            + f" | {100 * worst:.2f} % |"
        )
    lines += ["", "Stage 2 success over each cell's Stage 1 hand-offs; every variant starts from the same "
              "committed hand-off state. Solver failures: share of non-converged Stage 2 steps.", ""]
    return "\n".join(lines)


def plot(report: dict[str, Any], path: Path) -> None:
    """Stage 2 success against expert action noise per cell; ``straight`` dashed, ``expert`` at noise 0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    noise = report["noise"]
    for k, (name, cell) in enumerate(report["cells"].items()):
        v = cell["variants"]
        colour = f"C{k}"
        xs = [0.0, *noise]
        ys = [100 * v["expert"]["stage2_rate"], *(100 * v[f"noisy-expert@{n:g}"]["stage2_rate"] for n in noise)]
        ax.plot(xs, ys, "o-", color=colour, label=f"{name}: noisy expert")
        ax.axhline(100 * v["straight"]["stage2_rate"], color=colour, ls="--", lw=1, label=f"{name}: straight")
    ax.set_xlabel("expert action noise (fraction of each bound's half-range)")
    ax.set_ylabel("Stage 2 success (%)")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"task difficulty over {report['cases']} cases (paired hand-offs)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
