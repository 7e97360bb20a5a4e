"""``rodforesight evaluate``: run the two-stage controller over any case set and report success rates."""

from __future__ import annotations

import argparse
import json
import sys

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    add_controller_args,
    add_executor_args,
    cases_from_args,
    config_from_args,
    out_dir,
    positive_int,
)
from rodforesight.core.config import validate_components
from rodforesight.core.evaluation.campaign import evaluate
from rodforesight.core.evaluation.summary import errors_exit_code, errors_line
from rodforesight.core.registry import get_registry


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("evaluate", help="run both stages over a case set; per-case JSON, summary, plots")
    add_config_args(p)
    add_case_args(p)
    add_executor_args(p)
    add_controller_args(p)
    p.add_argument("--limit", type=positive_int, help="only the first N cases")
    p.add_argument("--out", required=True, help="report folder (re-running resumes: finished cases are kept)")
    p.add_argument("--frames", action="store_true", help="also write PNGs of both views at hand-off and end")
    p.add_argument("--view", action="store_true", help="also write a Rerun recording per case (view/ID.rrd, "
                                                       "traces/ID.npz; needs rodforesight[viz])")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the table (or JSON summary)."""
    cfg = config_from_args(args)
    validate_components(cfg, get_registry())
    cases = cases_from_args(args, cfg.task.material_names())
    if args.limit is not None:
        cases = cases[: args.limit]
    out = out_dir(args.out)
    results, summary = evaluate(cases, cfg, out, "evaluate " + " ".join(sys.argv[2:]), snapshots=args.frames,
                                progress=not args.json, view=args.view)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print((out / "results.md").read_text())
        print(f"report: {out}")
    errored = len(summary["errors"])
    line = errors_line(errored, len(results), "cases", "their messages: summary.json 'errors'")
    if line:  # on stderr under --json, so that stdout stays one JSON document
        print(line, file=sys.stderr if args.json else sys.stdout)
    return errors_exit_code(errored, len(results))
