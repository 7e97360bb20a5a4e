"""``rodforesight simulate``: replay an action sequence through the insertion environment."""

from __future__ import annotations

import argparse
import json

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    cases_from_args,
    config_from_args,
    existing_file,
    out_dir,
    positive_int,
)
from rodforesight.core.config import write_run_manifest
from rodforesight.core.errors import UserError
from rodforesight.core.files import load_json_checked
from rodforesight.core.geometry import G_NAMES
from rodforesight.core.rollout.env import InsertionEnv
from rodforesight.core.rollout.replay import load_actions, plot_trajectory, step_row


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("simulate", help="replay actions (JSON list of 6-vectors or .npy) through the env")
    add_config_args(p)
    add_case_args(p)
    p.add_argument("--actions", required=True, type=existing_file,
                   help="JSON list of [dx, dy, dz, rx, ry, rz] or an .npy [N, 6]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--stage", type=int, choices=(1, 2), default=1, help="stage rules and bounds (default 1)")
    p.add_argument("--segmenter", help="segmenter plugin (default: the config's segmenter.type)")
    p.add_argument("--resolution", type=positive_int, default=64, help="camera image size (default 64)")
    p.set_defaults(func=run)




def run(args: argparse.Namespace) -> int:
    """Reset the env at the case, step every action until the episode ends, write trajectory + plot."""
    cfg = config_from_args(args)
    cases = cases_from_args(args, cfg.task.material_names())
    if len(cases) != 1:
        raise UserError("simulate needs exactly one case: pass --case ID")
    case = cases[0]
    out = out_dir(args.out)
    if not str(args.actions).endswith(".npy"):
        load_json_checked(args.actions, "--actions file")  # encoding, size and nesting, naming the file
    actions = load_actions(args.actions)
    task = cfg.task
    if case.diameter_mm != task.rod.diameter_mm:
        task = task.with_diameter(case.diameter_mm)
    seg = args.segmenter or cfg.segmenter.type
    env = InsertionEnv.from_config(
        cfg,
        task=task,
        segmenter=seg,
        segmenter_options=cfg.segmenter.options if seg == cfg.segmenter.type else None,
        resolution=args.resolution,
        stage=args.stage,
    )
    _, info = env.reset(seed=cfg.seed, options={"case": case})
    steps = [step_row(0, info, None, 0.0)]
    end = {"terminated": False, "truncated": False}
    for a in actions:
        _, reward, terminated, truncated, info = env.step(a)
        steps.append(step_row(info["step"], info, a, reward))
        if terminated or truncated:
            end = {"terminated": terminated, "truncated": truncated}
            break
    doc = {
        "case": case.id,
        "stage": args.stage,
        "backend": cfg.backend.type,
        "segmenter": seg,
        "g_names": list(G_NAMES),
        "steps": steps,
        **end,
        "success": steps[-1]["success"],
        "failure": steps[-1]["failure"],
        "actions_given": len(actions),
        "actions_run": len(steps) - 1,
    }
    (out / "trajectory.json").write_text(json.dumps(doc, indent=1) + "\n")
    plot_trajectory(doc, out / "trajectory.png")
    write_run_manifest(
        out,
        cfg,
        "simulate",
        case=case.id,
        stage=args.stage,
        segmenter=seg,
        actions=str(args.actions),
        resolution=args.resolution,
    )
    last = steps[-1]
    final = ", ".join(f"{v:.2f}" for v in last["g"])
    print(
        f"{case.id}: {doc['actions_run']} of {len(actions)} actions, final g = [{final}], "
        f"success={last['success']}, failure={last['failure']}; "
        f"wrote {out / 'trajectory.json'} and {out / 'trajectory.png'}"
    )
    return 0




