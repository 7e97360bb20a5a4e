"""``rodforesight difficulty``: can a task variant tell Stage 2 controllers apart?

Stage 2 success of ``straight``, ``noisy-expert`` at a few noise levels and the privileged ``expert``,
all from the same Stage 1 hand-offs, under each rod end shape and sensing profile; table and plot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    add_executor_args,
    cases_from_args,
    config_from_args,
    positive_int,
)
from rodforesight.core.config import write_run_manifest
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.difficulty import DifficultyPlan, run_difficulty


def _names(text: str) -> tuple[str, ...]:
    out = tuple(n.strip() for n in text.split(",") if n.strip())
    if not out:
        raise argparse.ArgumentTypeError(f"{text!r} must name at least one value")
    return out


def _levels(text: str) -> tuple[float, ...]:
    try:
        out = tuple(float(n) for n in text.split(",") if n.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be comma-separated numbers, e.g. 0.1,0.3") from None
    if any(not (v >= 0) for v in out):
        raise argparse.ArgumentTypeError(f"noise levels {text!r} must be >= 0")
    return out


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("difficulty", help="Stage 2 success of the trivial references and the expert per task variant")
    add_config_args(p)
    add_case_args(p)
    add_executor_args(p)
    p.add_argument("--ends", type=_names, default=("flat", "hemisphere"), help="rod end shapes (flat,hemisphere)")
    p.add_argument("--sensing", type=_names, default=("realistic", "clean"), help="sensing profiles")
    p.add_argument("--noise", type=_levels, default=(0.1, 0.3, 0.6),
                   help="noisy-expert levels, as fractions of each bound's half-range (0.1,0.3,0.6)")
    p.add_argument("--limit", type=positive_int, help="only the first N cases")
    p.add_argument("--out", required=True, help="report folder (re-running resumes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Sweep the cells and print the table."""
    cfg = config_from_args(args)
    cases = cases_from_args(args, cfg.task.material_names())
    if args.limit is not None:
        if args.limit < 1:
            raise UserError(f"--limit={args.limit} must be >= 1")
        cases = cases[: args.limit]
    plan = DifficultyPlan(args.ends, args.sensing, args.noise)
    out = Path(args.out)
    write_run_manifest(out, cfg, "difficulty " + " ".join(sys.argv[2:]), cases=[c.id for c in cases],
                       ends=list(plan.ends), sensing=list(plan.sensing), noise=list(plan.noise))
    run_difficulty(cases, cfg, plan, out)
    print((out / "difficulty.md").read_text())
    print(f"report: {out} (difficulty.json, difficulty.md, difficulty.png, cells/*/*.json)")
    return 0
