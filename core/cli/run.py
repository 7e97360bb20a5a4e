"""``rodforesight run``: the main job — both stages on a handful of in-distribution cases, with a report.

It runs the configured system, by default the paper's: the Stage 1 servo, then the shipped diffusion policy
proposing chunks and the shipped GRU world model choosing among them (``--stage2 expert`` runs the
privileged geometry expert instead, without a world model). The report gains an animated GIF per case, and
with ``--view`` a Rerun recording per case.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rodforesight.core.cli.arguments import (
    add_config_args,
    add_controller_args,
    add_executor_args,
    cases_dir,
    checked_cases,
    config_from_args,
    out_dir,
)
from rodforesight.core.config import validate_components
from rodforesight.core.evaluation.campaign import evaluate
from rodforesight.core.evaluation.summary import errors_exit_code, errors_line
from rodforesight.core.registry import get_registry

DEFAULT_CASES = ("id-000", "id-001", "id-002", "id-003", "id-004", "id-005")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("run", help="the main job: the two-stage controller on a few cases, with a report")
    add_config_args(p)
    add_executor_args(p)
    p.add_argument("--cases", help="case file (default: the committed in_distribution.json)")
    p.add_argument("--case", action="append", help="case id (repeatable; default: six in-distribution cases)")
    add_controller_args(p)
    p.add_argument("--out", default=None, help="report folder (default: runs/run-seed<N>)")
    p.add_argument("--view", action="store_true", help="also write a Rerun recording per case (view/ID.rrd, "
                                                       "traces/ID.npz; needs rodforesight[viz])")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run, print the per-case table and the success rate, point at the report."""
    from rodforesight.core.cases import find_case

    cfg = config_from_args(args)
    validate_components(cfg, get_registry())
    all_cases = checked_cases(args.cases or cases_dir() / "in_distribution.json", cfg.task.material_names())
    ids = args.case or (DEFAULT_CASES if not args.cases else [c.id for c in all_cases[:6]])
    cases = [find_case(all_cases, i) for i in ids]
    out = out_dir(args.out or Path(cfg.output_dir) / f"run-seed{cfg.seed}")
    print(f"two-stage RodForesight on {len(cases)} cases: backend {cfg.backend.type}, segmenter "
          f"{cfg.segmenter.type}, Stage 1 {cfg.stage1.type}, Stage 2 {cfg.stage2.type}, "
          f"world model {cfg.world_model.type}")
    results, summary = evaluate(cases, cfg, out, "run " + " ".join(sys.argv[2:]), snapshots=True, view=args.view)
    print((out / "results.md").read_text())
    print(f"report: {out} (config.json, cases/*.json, frames/*.png and *_stage2.gif, errors.png, results.md, "
          "summary.json)")
    if args.view:
        print(f"recordings: {out / 'view'}/*.rrd (open one with: rerun {out / 'view' / (ids[0] + '.rrd')})")
    errored = len(summary["errors"])
    line = errors_line(errored, len(results), "cases", "their messages: summary.json 'errors'")
    if line:
        print(line)
    return errors_exit_code(errored, len(results))
