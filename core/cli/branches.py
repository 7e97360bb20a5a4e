"""``rodforesight branches``: matched branches of a frozen policy at every demonstration state.

The generation is :func:`rodforesight.core.data.branching.branch_set`; this command parses its options and
prints the summary. Output: ``DIR/branches.zarr`` (K candidates per row, frames once per panel),
``summary.json`` (counts, branch-steps/s, content hash), ``attempts.jsonl``; re-running resumes.
"""

from __future__ import annotations

import json
import sys

from rodforesight.core.cli.arguments import add_executor_args, executor_overrides, nonneg_int, out_dir, positive_int
from rodforesight.core.data.branching import branch_set
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.summary import errors_exit_code, errors_line
from rodforesight.core.specs import parse_component


def register(sub) -> None:
    """Add the subcommand."""
    p = sub.add_parser("branches", help="matched branches of a frozen policy at every demonstration state")
    add_executor_args(p)
    p.add_argument("--policy", required=True, help="the frozen policy's checkpoint (.safetensors)")
    p.add_argument("--policy-type", default="diffusion", help="registered Stage 2 policy (default diffusion)")
    p.add_argument("--data", required=True, help="a collect output folder (DIR/demos.zarr)")
    p.add_argument("--out", required=True, help="output folder (branches.zarr, summary.json)")
    p.add_argument("--limit", type=positive_int, help="only the first N demonstrations (in key order)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the policy's proposals")
    p.add_argument("--world-model", metavar="NAME[:k=v,..]",
                   help="branch at the states the predictive controller (the policy with this world model) reaches "
                        "from each demonstration's case, failed episodes included, instead of the demonstration's")
    p.add_argument("--selector", metavar="NAME[:k=v,..]", help="the controller's selector (default paper)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Branch every demonstration (resuming), then print the summary."""
    if args.selector and not args.world_model:
        raise UserError("--selector chooses among a world model's predictions: it needs --world-model")
    world_model = parse_component(args.world_model, "--world-model") if args.world_model else None
    selector = parse_component(args.selector, "--selector") if args.selector else None
    summary, ran, errored = branch_set(args.data, out_dir(args.out), args.policy_type, args.policy, limit=args.limit,
                                       seed=args.seed, executor=executor_overrides(args), world_model=world_model,
                                       selector=selector, command="branches " + " ".join(sys.argv[2:]))
    print(json.dumps({k: v for k, v in summary.items() if k != "counts"}, indent=1))
    line = errors_line(errored, ran, "demonstrations of this run", "their messages: attempts.jsonl")
    if line:
        print(line)
    return 0 if not summary["failed"] and not errors_exit_code(errored, ran) else 1
