"""``rodforesight run``: the main job — both stages on a handful of in-distribution cases, with a report.

By default it runs the paper's system: the Stage 1 servo, then the shipped diffusion policy proposing
chunks and the shipped GRU world model choosing among them (``--stage2 expert`` runs the privileged
geometry expert instead, without a world model). The report gains an animated GIF per case.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rodforesight.core.cli.arguments import (
    add_config_args,
    add_executor_args,
    cases_dir,
    checked_cases,
    config_from_args,
    out_dir,
)
from rodforesight.core.config import validate_components
from rodforesight.core.evaluation.campaign import evaluate
from rodforesight.core.registry import get_registry

DEFAULT_CASES = ("id-000", "id-001", "id-002", "id-003", "id-004", "id-005")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("run", help="the main job: the two-stage controller on a few cases, with a report")
    add_config_args(p)
    add_executor_args(p)
    p.add_argument("--cases", help="case file (default: the committed in_distribution.json)")
    p.add_argument("--case", action="append", help="case id (repeatable; default: six in-distribution cases)")
    p.add_argument("--stage2", help="Stage 2 policy by registered name (default: diffusion, the shipped weights)")
    p.add_argument("--world-model", help="world model by registered name, or none (default: gru with the "
                                          "diffusion policy, none otherwise)")
    p.add_argument("--out", default=None, help="report folder (default: runs/run-seed<N>)")
    p.set_defaults(func=run)


def learned_defaults(args: argparse.Namespace) -> list[str]:
    """Overrides that make the learned two-stage system the default, unless the user chose otherwise."""
    given = " ".join(getattr(args, "overrides", []) or [])
    out = []
    stage2 = args.stage2 or (None if "stage2.type" in given or args.config else "diffusion")
    if stage2:
        out.append(f'stage2.type="{stage2}"')
    world_model = args.world_model or (None if "world_model.type" in given or args.config or not stage2 else
                                       ("gru" if stage2 == "diffusion" else "none"))
    if world_model:
        out.append(f'world_model.type="{world_model}"')
    return out


def run(args: argparse.Namespace) -> int:
    """Run, print the per-case table and the success rate, point at the report."""
    from rodforesight.core.cases import find_case

    args.overrides = list(args.overrides or []) + learned_defaults(args)
    cfg = config_from_args(args)
    validate_components(cfg, get_registry())
    all_cases = checked_cases(args.cases or cases_dir() / "in_distribution.json")
    ids = args.case or (DEFAULT_CASES if not args.cases else [c.id for c in all_cases[:6]])
    cases = [find_case(all_cases, i) for i in ids]
    out = out_dir(args.out or Path(cfg.output_dir) / f"run-seed{cfg.seed}")
    print(f"two-stage RodForesight on {len(cases)} cases: backend {cfg.backend.type}, segmenter "
          f"{cfg.segmenter.type}, Stage 1 {cfg.stage1.type}, Stage 2 {cfg.stage2.type}, "
          f"world model {cfg.world_model.type}")
    results, summary = evaluate(cases, cfg, out, "run " + " ".join(sys.argv[2:]), snapshots=True)
    print((out / "results.md").read_text())
    print(f"report: {out} (config.json, cases/*.json, frames/*.png and *_stage2.gif, errors.png, results.md, "
          "summary.json)")
    return 0
