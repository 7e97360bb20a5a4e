"""``rodforesight paired``: Stage 2 variants from the same Stage 1 hand-offs, with exact McNemar tests.

Stage 1 runs once per case; each variant (a Stage 2 policy, optionally with a world model) starts from
a copy of the same committed hand-off state with the same seeds. Every failure stays in the denominator.
"""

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
    nonneg_float,
    out_dir,
    positive_int,
)
from rodforesight.core.evaluation.paired import default_variants, paired_study, parse_variant


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("paired", help="Stage 2 variants from the same Stage 1 hand-offs; rates and McNemar")
    add_config_args(p)
    add_case_args(p)
    add_executor_args(p)
    p.add_argument("--variant", action="append", default=[], metavar="[LABEL=]POLICY[:k=v,..][+WM[:k=v,..]]",
                   help="a Stage 2 variant (repeatable; default: the configured controller, diffusion+gru, then "
                        "straight and expert), e.g. "
                        "--variant diffusion --variant gru=diffusion+gru --variant noisy-expert:noise=0.3")
    p.add_argument("--limit", type=positive_int, help="only the first N cases")
    p.add_argument("--degrade", type=nonneg_float, nargs=2, default=(0.0, 0.0), metavar=("RADIAL_MM", "TILT_DEG"),
                   help="move every hand-off to this radial offset and tilt (seeded directions) before Stage 2")
    p.add_argument("--out", required=True, help="report folder (re-running resumes)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the variants and print the tables."""
    cfg = config_from_args(args)
    variants = [parse_variant(s) for s in args.variant] if args.variant else default_variants(cfg)
    cases = cases_from_args(args, cfg.task.material_names())
    if args.limit is not None:
        cases = cases[: args.limit]
    out = out_dir(args.out)
    report = paired_study(cases, cfg, variants, out, command="paired " + " ".join(sys.argv[2:]),
                          progress=not args.json, degrade=tuple(args.degrade))
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print((out / "report.md").read_text())
        print(f"report: {out} (report.md, report.json, cases/*.json)")
    return 0
