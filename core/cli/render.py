"""``rodforesight render``: PNGs of both camera views (labels in colour, depth) and a 3-D scene plot."""

from __future__ import annotations

import argparse
import json

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    cases_from_args,
    config_from_args,
    out_dir,
    positive_int,
)
from rodforesight.core.config import write_run_manifest
from rodforesight.core.evaluation.views import case_task, plot_scene, straight_geometry, write_views
from rodforesight.core.registry import get_registry


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("render", help="write PNGs of the side and wrist views and a 3-D plot of a case")
    add_config_args(p)
    add_case_args(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resolution", type=positive_int, default=256, help="image size in pixels (default 256)")
    p.add_argument("--renderer", default="raycast", help="renderer plugin (default raycast)")
    p.add_argument(
        "--straight",
        action="store_true",
        help="render the analytic straight initial rod instead of the backend's reset state",
    )
    p.set_defaults(func=run)










def run(args: argparse.Namespace) -> int:
    """Render each selected case (normally one, by --case)."""
    cfg = config_from_args(args)
    reg = get_registry()
    out = out_dir(args.out)
    cases = cases_from_args(args, cfg.task.material_names())
    written = {}
    for case in cases:
        task = case_task(cfg.task, case)
        if args.straight:
            geometry = straight_geometry(task, case)
        else:
            backend = reg.create_from("backends", cfg.backend, slot="backend", task=task)
            geometry = backend.geometry(backend.reset(case))
        renderer = reg.create_from("perception", args.renderer, slot="perception.renderer", task=task,
                                   resolution=args.resolution)
        frames = renderer.render(geometry, case.hole_offset_mm)
        d = out / case.id if len(cases) > 1 else out
        d.mkdir(parents=True, exist_ok=True)
        files = write_views(
            frames,
            renderer,
            d,
            f"{case.id} ({case.material}, grasp {case.grasp}, hole offset {list(case.hole_offset_mm)} mm)",
        )
        plot_scene(task, geometry, case, d / "scene3d.png", (frames.side.camera, frames.wrist.camera))
        cams = {v.camera.name: v.camera.as_dict() for v in (frames.side, frames.wrist)}
        (d / "cameras.json").write_text(json.dumps(cams, indent=1) + "\n")
        written[case.id] = [str(d / f) for f in files + ["scene3d.png", "cameras.json"]]
        print(f"{case.id}: wrote {', '.join(files + ['scene3d.png', 'cameras.json'])} to {d}")
    write_run_manifest(
        out,
        cfg,
        "render",
        cases=[c.id for c in cases],
        resolution=args.resolution,
        renderer=args.renderer,
        straight=bool(args.straight),
        outputs=written,
    )
    return 0
