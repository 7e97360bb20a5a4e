"""``rodforesight reproduce``: every row of a declared experiment (default: the paper's table), one report.

Uses the shipped compact weights of every learned component unless weights are given; every row is a
paired run that resumes per case and per controller, so an interrupted reproduction continues where it
stopped and a re-run only adds what is missing.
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
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.reproduce import reproduce

# The named weight flags: which component (SET/NAME: of a row's weight set) each one gives weights to.
WEIGHT_FLAGS = {"policy_weights": "diffusion", "gru_weights": "gru", "gru_replicas": "gru-ensemble",
                "one_stage_weights": "diffusion-one-stage", "bc_weights": "transformer-bc",
                "transformer_weights": "transformer", "anchored_weights": "anchored",
                "diameters_policy_weights": "diameters/diffusion", "diameters_gru_weights": "diameters/gru"}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("reproduce", help="the paper's results table on our simulator (resumable rows)")
    add_config_args(p)
    add_executor_args(p)
    p.add_argument("--experiment", default="paper",
                   help="a shipped experiment by name, or an experiment TOML file (default: paper)")
    p.add_argument("--profile", default="compact", choices=("compact", "paper"),
                   help="which trained controller: compact (shipped weights) or paper (pass its weights)")
    p.add_argument("--policy-weights", help="diffusion policy checkpoint (default: the shipped compact one)")
    p.add_argument("--gru-weights", help="GRU world-model checkpoint (default: the shipped compact one)")
    p.add_argument("--gru-replicas", nargs="+", metavar="CKPT", help="GRU replica checkpoints for the ensemble")
    p.add_argument("--one-stage-weights", help="one-stage diffusion checkpoint (default: the shipped compact one)")
    p.add_argument("--bc-weights", help="Transformer BC plugin checkpoint (default: its shipped one)")
    p.add_argument("--transformer-weights", help="Transformer world-model plugin checkpoint (default: its shipped)")
    p.add_argument("--anchored-weights", help="anchored world-model checkpoint (default: the shipped compact one)")
    p.add_argument("--weights", action="append", default=[], metavar="NAME=CKPT",
                   help="weights of any learned component by registered name (SET/NAME: of a weight set; "
                        "repeatable)")
    p.add_argument("--diameters-policy-weights",
                   help="the diameter rows' diffusion policy, trained on 2/4/6 mm (default: the shipped one)")
    p.add_argument("--diameters-gru-weights",
                   help="the diameter rows' GRU world model, trained on 2/4/6 mm (default: the shipped one)")
    p.add_argument("--only", action="append", default=[], metavar="ROW",
                   help="run only this row of the experiment (repeatable)")
    p.add_argument("--variant", action="append", default=[], metavar="NAME",
                   help="run only these controllers of each row (repeatable)")
    p.add_argument("--limit", type=positive_int, help="only the first N cases of each row (smoke runs)")
    p.add_argument("--out", required=True, help="report folder (re-running resumes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the rows and print the report."""
    cfg = config_from_args(args)
    out = out_dir(args.out)
    weights = {name: getattr(args, flag) for flag, name in WEIGHT_FLAGS.items() if getattr(args, flag)}
    for pair in args.weights:
        name, sep, path = pair.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise UserError(f"--weights {pair!r} must look like NAME=CHECKPOINT")
        weights[name.strip()] = path.strip()
    write_run_manifest(out, cfg, "reproduce " + " ".join(sys.argv[2:]), experiment=args.experiment,
                       profile=args.profile, weights=weights, only=args.only, limit=args.limit)
    reproduce(cfg.to_dict(), out, experiment=args.experiment, profile=args.profile, weights=weights,
              only=args.only, limit=args.limit,
              only_variants=args.variant, cases_dir=cases_dir(), progress=True,
              log=lambda m: print(m, file=sys.stderr))
    print((out / "report.md").read_text())
    print(f"report: {out} (report.md, report.json, success.png, ROW/cases/*.json)")
    return 0
