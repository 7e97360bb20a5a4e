"""``rodforesight diagnose world-model``: prediction and selection diagnostics of world models on matched branches.

Every world model predicts each panel's K candidate chunks of a branch store (``rodforesight branches``);
the predictions are compared with the true rolled-out geometry (errors after ``execute`` actions and after
each action) and the selector's picks with the oracle's pick on the truth (exact match, regret). Output:
``DIR/diagnostics.json``, ``DIR/diagnostics.md``, ``DIR/error_vs_step.png``, ``DIR/panels.png``.
"""

from __future__ import annotations

import argparse
import json
import sys

from rodforesight.core.cli.arguments import out_dir, positive_int
from rodforesight.core.data.store import SPLITS


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``diagnose`` with its ``world-model`` action."""
    p = sub.add_parser("diagnose", help="diagnostics of learned components on stored data")
    s = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    w = s.add_parser("world-model", help="world-model prediction errors and chunk-selection regret on matched branches")
    w.add_argument("--branches", required=True, help="a branches output folder (DIR/branches.zarr) or the zarr store")
    w.add_argument("--world-model", action="append", default=[], metavar="[LABEL=]NAME[:k=v,..]",
                   help="a world model (repeatable; default: static, rigid-lever, gru), e.g. --world-model static "
                        "--world-model trained=gru:checkpoint=runs/wm/best.safetensors")
    w.add_argument("--split", default="val", choices=(*SPLITS, "all"), help="panels of this split (default val)")
    w.add_argument("--limit", type=positive_int, help="only the first N panels of the split (canonical order)")
    w.add_argument("--selector", default="paper", metavar="NAME[:k=v,..]",
                   help="registered chunk selector for the models' picks (default paper)")
    w.add_argument("--out", required=True, help="output folder: diagnostics.json, diagnostics.md, plots")
    w.add_argument("--no-plots", action="store_true", help="write no plots")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    w.add_argument("--json", action="store_true", help="print the report as JSON")
    w.set_defaults(func=run_world_model)


def run_world_model(args: argparse.Namespace) -> int:
    """Run the diagnostics and print the tables."""
    from rodforesight.core.evaluation.world_model_diagnostics import (
        DEFAULT_MODELS,
        diagnose_world_models,
        parse_model_spec,
        parse_selector_spec,
    )

    models = [parse_model_spec(s) for s in (args.world_model or DEFAULT_MODELS)]
    selector = parse_selector_spec(args.selector)
    out = out_dir(args.out)
    report = diagnose_world_models(args.branches, models, out, split=None if args.split == "all" else args.split,
                                   limit=args.limit, selector=selector, progress=not (args.no_progress or args.json),
                                   plots=not args.no_plots)
    for name, m in report["models"].items():
        for msg in m["warnings"]:
            print(f"rodforesight diagnose: warning: {name}: {msg}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print((out / "diagnostics.md").read_text())
        print(f"report: {out} (diagnostics.md, diagnostics.json{', plots' if report['plots'].get('files') else ''})")
    return 0
