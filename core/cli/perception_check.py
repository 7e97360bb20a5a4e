"""``rodforesight perception-check``: geometry-estimator accuracy against ground truth.

Three regions per case of a case file (default: the 90 in-distribution cases): the case's initial
configuration; one seeded sample near the Stage 1 hand-off (radial ≤ 1.5 mm, depth -10 ± 1.5 mm,
tilt ≤ 3°); one inside the hole (depth 0–18 mm, radial ≤ 0.4 mm, tilt ≤ 1°: the tip is hidden and
extrapolated from the grasp); each with the case's hole placement and grasp, under each ``--sensing``
profile (``clean`` and ``realistic`` by default; see ``perception/sensing.py``). Rods are straight (the
analytic ground truth). Each is rendered at every requested resolution, segmented (``oracle``;
``noisy`` after ``--frames`` stationary frames so the tracker has memory, the estimate taken from the
last) and estimated. Errors: radial ‖(Δx, Δz)‖ and depth |Δd| in mm, tilt ‖(Δθx, Δθz)‖ in degrees;
median and 95th percentile; invalid estimates are counted and left out of the statistics. Also counts
how often the tip, hole and holder are in each camera's view.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    cases_from_args,
    config_from_args,
    out_dir,
    positive_int,
)
from rodforesight.core.config import write_run_manifest
from rodforesight.core.evaluation.perception import perception_report


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("perception-check", help="estimator accuracy vs ground truth (initial, hand-off, inserted)")
    add_config_args(p)
    add_case_args(p)
    p.add_argument("--resolutions", type=positive_int, nargs="+", default=[64, 128], help="image sizes (64 128)")
    p.add_argument("--segmenters", nargs="+", default=["oracle", "noisy"], help="segmenter plugins")
    p.add_argument("--frames", type=positive_int, default=4, help="stationary frames per estimate for noisy (4)")
    p.add_argument(
        "--sensing", nargs="+", default=["clean", "realistic"], help="sensing profiles (clean realistic)"
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--out", help="also write report.json and the run manifest here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate every (resolution, sensing, segmenter, region) and print a table or JSON."""
    cfg = config_from_args(args)
    cases = cases_from_args(args, cfg.task.material_names())
    if args.out:
        out_dir(args.out)
    report = perception_report(cfg, cases, args.resolutions, args.segmenters, args.frames, args.sensing)
    if args.out:
        out = Path(args.out)
        (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
        write_run_manifest(
            out,
            cfg,
            "perception-check",
            resolutions=args.resolutions,
            segmenters=args.segmenters,
            sensing=report["sensing"],
            frames=args.frames,
            cases=len(cases),
        )
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    print(f"estimator error vs ground truth over {len(cases)} cases (median / p95; invalid estimates excluded)")
    print(
        f"{'res':>4} {'sensing':<9} {'segmenter':<9} {'region':<8} {'n':>3} {'inv':>3}  {'radial mm':>13}"
        f"  {'depth mm':>13}  {'tilt deg':>13}"
    )
    for r in report["results"]:
        head = (
            f"{r['resolution']:>4} {r['sensing']:<9} {r['segmenter']:<9} {r['region']:<8} {r['n']:>3}"
            f" {r['invalid']:>3}"
        )
        if r["n"] == 0:
            print(f"{head}  (no estimate)")
            continue
        keys = ("radial_mm", "depth_mm", "tilt_deg")
        print(head + "  " + "  ".join(f"{r[k]['median']:6.3f}/{r[k]['p95']:6.3f}" for k in keys))
    print(
        "in view (cases, oracle): "
        + "; ".join(f"{k} side {v['side']} wrist {v['wrist']}" for k, v in report["visibility"].items())
    )
    print(
        "render both views (ms, median / p95): "
        + "; ".join(f"{k} px {v['median']:.2f} / {v['p95']:.2f}" for k, v in report["render_ms"].items())
    )
    print(f"({report['wall_s']:.1f} s)")
    return 0
