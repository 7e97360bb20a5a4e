"""``rodforesight handoffs``: Stage 1 alone over a case set; the hand-off distribution Stage 2 starts from."""

from __future__ import annotations

import argparse
import json
import sys

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    add_executor_args,
    cases_from_args,
    config_from_args,
    out_dir,
    positive_int,
)
from rodforesight.core.evaluation.handoffs import handoff_table, run_handoffs


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("handoffs", help="Stage 1 alone over a case set: success and the hand-off distribution")
    add_config_args(p)
    add_case_args(p)
    add_executor_args(p)
    p.add_argument("--limit", type=positive_int, help="only the first N cases")
    p.add_argument("--out", required=True, help="report folder (re-running resumes: finished cases are kept)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run Stage 1 on every case and print the hand-off table (or the JSON summary)."""
    cfg = config_from_args(args)
    cases = cases_from_args(args, cfg.task.material_names())
    if args.limit is not None:
        cases = cases[: args.limit]
    out = out_dir(args.out)
    _, summary = run_handoffs(cases, cfg, out, "handoffs " + " ".join(sys.argv[2:]), progress=not args.json)
    print(json.dumps(summary, indent=1) if args.json else handoff_table(summary) + f"report: {out}")
    return 0
