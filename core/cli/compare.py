"""``rodforesight compare``: the same statics and the same insertion on several backends, side by side.

The library is :mod:`rodforesight.core.physics.compare`; this module parses arguments and prints.
"""

from __future__ import annotations

import argparse

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    cases_from_args,
    config_from_args,
    finite_float,
    nonneg_float,
    out_dir,
    positive_float,
    positive_int,
)
from rodforesight.core.config import write_run_manifest
from rodforesight.core.errors import UserError
from rodforesight.core.physics.compare import CompareOptions, compare_backends


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser(
        "compare", help="run the same statics and insertion on several backends; write a report"
    )
    p.add_argument("--backends", default="cosserat,exudyn,mujoco", help="comma-separated backend names")
    p.add_argument("--reference", help="backend the trajectories are compared to (default: the first)")
    p.add_argument("--out", required=True, help="report folder")
    p.add_argument("--max-steps", type=positive_int, default=200, help="control budget of each insertion")
    p.add_argument("--target-depth-mm", type=finite_float, default=17.0, help="stop pushing at this depth")
    p.add_argument("--misalign-mm", type=nonneg_float, default=0.3, help="radial offset left at the hand-off")
    p.add_argument("--misalign-deg", type=nonneg_float, default=1.5, help="tilt (θx) left at the hand-off")
    p.add_argument(
        "--contact-gap-mm",
        type=nonneg_float,
        default=0.02,
        help="geometric contact: holder gap at or below this (the same for every backend)",
    )
    p.add_argument(
        "--tolerance-mm",
        type=positive_float,
        default=0.05,
        help="stated pre-contact agreement tolerance on the tip trajectory",
    )
    p.add_argument("--no-end-cases", action="store_true",
                   help="skip the rod-end verification pushes (offset 0.3 mm enters, 2 mm jams)")
    add_case_args(p)
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run every backend on the statics and on each selected case; write the report folder."""
    cfg = config_from_args(args)
    names = [n.strip() for n in args.backends.split(",") if n.strip()]
    if not names:
        raise UserError("--backends must name at least one backend")
    ref_name = args.reference or names[0]
    if ref_name not in names:
        raise UserError(f"--reference={ref_name!r} is not among --backends={names}")
    if args.cases is None and args.case is None:
        args.case = "id-000"  # one in-distribution case unless told otherwise
    cases = cases_from_args(args, cfg.task.material_names())
    out = out_dir(args.out)
    options = CompareOptions(args.max_steps, args.target_depth_mm, args.misalign_mm, args.misalign_deg,
                             args.contact_gap_mm, args.tolerance_mm, not args.no_end_cases)
    results, describe = compare_backends(cfg, names, ref_name, cases, out, options)
    write_run_manifest(out, cfg, "compare", backends=names, reference=ref_name, cases=[c.id for c in cases],
                       describe=describe)
    print((out / "report.md").read_text())
    failed = [n for c in results["cases"].values() for n, r in c["backends"].items() if r["failure"]]
    return 1 if failed else 0
