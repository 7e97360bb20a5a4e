"""``rodforesight reproduce``: every row of the paper's results table on our simulator, one report.

Uses the shipped compact weights (diffusion policy, GRU world model and its replicas) unless weights are
given; every row is a paired run that resumes per case and per controller, so an interrupted
reproduction continues where it stopped and a re-run only adds what is missing.
"""

from __future__ import annotations

import argparse
import sys

from rodforesight.core.cli.arguments import (
    add_config_args,
    add_executor_args,
    cases_dir,
    config_from_args,
    out_dir,
    positive_int,
)
from rodforesight.core.config import write_run_manifest
from rodforesight.core.evaluation.reproduce import CONTROLLERS, reproduce, row_names


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("reproduce", help="the paper's results table on our simulator (resumable rows)")
    add_config_args(p)
    add_executor_args(p)
    p.add_argument("--profile", default="compact", choices=("compact", "paper"),
                   help="which trained controller: compact (shipped weights) or paper (pass its weights)")
    p.add_argument("--policy-weights", help="diffusion policy checkpoint (default: the shipped compact one)")
    p.add_argument("--gru-weights", help="GRU world-model checkpoint (default: the shipped compact one)")
    p.add_argument("--gru-replicas", nargs="+", metavar="CKPT", help="GRU replica checkpoints for the ensemble")
    p.add_argument("--one-stage-weights", help="one-stage diffusion checkpoint (default: the shipped compact one)")
    p.add_argument("--bc-weights", help="Transformer BC plugin checkpoint (default: its shipped one)")
    p.add_argument("--transformer-weights", help="Transformer world-model plugin checkpoint (default: its shipped)")
    p.add_argument("--diameters-policy-weights",
                   help="the diameter rows' diffusion policy, trained on 2/4/6 mm (default: the shipped one)")
    p.add_argument("--diameters-gru-weights",
                   help="the diameter rows' GRU world model, trained on 2/4/6 mm (default: the shipped one)")
    p.add_argument("--only", action="append", default=[], choices=row_names(), metavar="ROW",
                   help=f"run only this row (repeatable): {', '.join(row_names())}")
    p.add_argument("--variant", action="append", default=[], choices=CONTROLLERS, metavar="NAME",
                   help="run only these controllers of each row (repeatable)")
    p.add_argument("--limit", type=positive_int, help="only the first N cases of each row (smoke runs)")
    p.add_argument("--out", required=True, help="report folder (re-running resumes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the rows and print the report."""
    cfg = config_from_args(args)
    out = out_dir(args.out)
    weights = {k: v for k, v in {"policy": args.policy_weights, "gru": args.gru_weights,
                                 "gru_replicas": args.gru_replicas, "transformer": args.transformer_weights,
                                 "one_stage": args.one_stage_weights, "bc": args.bc_weights,
                                 "diameters_policy": args.diameters_policy_weights,
                                 "diameters_gru": args.diameters_gru_weights}.items()
               if v}
    write_run_manifest(out, cfg, "reproduce " + " ".join(sys.argv[2:]), profile=args.profile, weights=weights,
                       only=args.only, limit=args.limit)
    reproduce(cfg.to_dict(), out, profile=args.profile, weights=weights, only=args.only, limit=args.limit,
              only_variants=args.variant, cases_dir=cases_dir(), progress=True,
              log=lambda m: print(m, file=sys.stderr))
    print((out / "report.md").read_text())
    print(f"report: {out} (report.md, report.json, success.png, ROW/cases/*.json)")
    return 0
