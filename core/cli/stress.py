"""``rodforesight stress``: fault injection over every backend, the executors and the data files."""

from __future__ import annotations

import argparse
import json
import sys

from rodforesight.core.cli.arguments import nonneg_int, positive_int, robot_tasks
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.stress import run_stress, table


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("stress", help="fault injection: bad actions, invalid frames, solver failures, killed "
                       "workers, corrupted files; table of outcomes")
    p.add_argument("--steps", type=positive_int, default=10_000,
                   help="physics steps in all (default 10000; about 90 %% on the native backend)")
    p.add_argument("--backends", help="comma-separated registered backends (default: every registered one)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="fault seed (default 0)")
    p.add_argument("--no-workers", action="store_true", help="skip the killed-worker faults (no process pool)")
    p.add_argument("--robot-modes", default="limited",
                   help="comma-separated task.robot.mode values, one stress run each (default limited; e.g. "
                   "limited,displacement)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run, print the table; exit 1 when anything crashed, left a NaN state or lost data."""
    names = [n.strip() for n in args.backends.split(",") if n.strip()] if args.backends else None
    if args.backends is not None and not names:
        raise UserError("--backends must name at least one backend")
    if names:
        from rodforesight.core.registry import get_registry

        known = get_registry().names("backends")
        unknown = [n for n in names if n not in known]
        if unknown:
            raise UserError(f"--backends: {unknown[0]!r} is not a registered backend; registered: {', '.join(known)}")
    tasks = robot_tasks(args.robot_modes, "--robot-modes")
    say = None if args.json else (lambda text: print(f"stress: {text}", file=sys.stderr, flush=True))
    from rodforesight.core.cli.main import main

    reports = {}
    for mode, task in tasks.items():
        if say:
            say(f"robot mode {mode}")
        reports[mode] = run_stress(args.steps, names, args.seed, workers=not args.no_workers, progress=say,
                                   cli=main, task=task)
    if args.json:
        out = {m: r.as_dict() for m, r in reports.items()}
        print(json.dumps(out[next(iter(out))] if len(out) == 1 else out, indent=1))
    else:
        print("\n\n".join(f"robot mode {m}\n{table(r)}" if len(reports) > 1 else table(r) for m, r in reports.items()))
    bad = any(t["crashes"] or t["nan_states"] or t["data_lost"] for t in (r.totals() for r in reports.values()))
    return 1 if bad else 0
