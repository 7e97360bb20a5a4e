"""``rodforesight branches``: matched branches of a frozen policy at every demonstration state.

Each demonstration is replayed (bit-identically: the replay must reproduce the stored samples), and at
each of its samples the policy proposes K chunks that are rolled out on the physics from the committed
state the expert had there. Output: ``DIR/branches.zarr`` (K candidates per row, frames once per panel),
``summary.json`` (counts, branch-steps/s, content hash), ``attempts.jsonl``; re-running resumes.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from rodforesight.core.cli.arguments import add_executor_args, executor_overrides, out_dir, positive_int
from rodforesight.core.config import RunConfig, apply_override, build, versions, write_run_manifest
from rodforesight.core.data.branches import BranchJob, branch_job, sample_digest
from rodforesight.core.data.collect import demo_case
from rodforesight.core.data.store import DemoStore
from rodforesight.core.evaluation.summary import errors_exit_code, errors_line
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import check_components
from rodforesight.core.rollout.executors import is_failure, make_executor
from rodforesight.core.weights import component_weights


def _open(data: str) -> DemoStore:
    p = Path(data)
    p = p / "demos.zarr" if (p / "demos.zarr").exists() else p
    if not p.exists():
        raise ValueError(f"--data {data!r}: no demonstration store there (expected DIR/demos.zarr)")
    return DemoStore.open(p)


def register(sub) -> None:
    """Add the subcommand."""
    p = sub.add_parser("branches", help="matched branches of a frozen policy at every demonstration state")
    add_executor_args(p)
    p.add_argument("--policy", required=True, help="the frozen policy's checkpoint (.safetensors)")
    p.add_argument("--policy-type", default="diffusion", help="registered Stage 2 policy (default diffusion)")
    p.add_argument("--data", required=True, help="a collect output folder (DIR/demos.zarr)")
    p.add_argument("--out", required=True, help="output folder (branches.zarr, summary.json)")
    p.add_argument("--limit", type=positive_int, help="only the first N demonstrations (in key order)")
    p.add_argument("--seed", type=int, default=0, help="seed of the policy's proposals")
    p.set_defaults(func=run)


def run(args) -> int:
    """Branch every demonstration (resuming), then write the summary."""
    from rodforesight.core.data.collect import val_cells

    demos = _open(args.data)
    meta = demos.meta
    collected = meta.get("collect") or {}
    if collected.get("full_task"):
        raise ValueError(f"--data {args.data!r} is a full-task set (collect --full-task): matched branches "
                         "replay Stage 2 demonstrations; pass a set collected without --full-task")
    diameters = collected.get("diameters")  # the diameter study: each trajectory's rod, as collected
    data = dict(meta["config"])
    for assignment in executor_overrides(args):
        apply_override(data, assignment)
    cfg = build(RunConfig, data)
    out = out_dir(args.out)
    policy = {"type": args.policy_type, "options": {"checkpoint": str(args.policy), "threads": 1}}
    check_components(cfg, None, [("policies", policy, "stage2")])  # the replay's parts and the frozen policy
    write_run_manifest(out, cfg, "branches " + " ".join(sys.argv[2:]), demos=demos.content_hash(), policy=policy)
    s2 = cfg.task.stage2
    store_meta = {"kind": "matched branches", "demos": demos.content_hash(), "policy": policy,
                  "policy_weights": component_weights(get_registry(), "policies", policy),
                  "config": cfg.to_dict(), "versions": versions(), "seed": args.seed}
    frame = tuple(demos.schema["frame_shape"])
    store = DemoStore.open_or_create(out / "branches.zarr", store_meta, frame, history=s2.history,
                                     horizon=s2.horizon, candidates=s2.proposals,
                                     match=("demos", "policy", "policy_weights", "seed"))
    held = val_cells(cfg.cases, cfg.seed)
    records = sorted(demos.records, key=lambda r: r.key)[: args.limit]
    jobs = []
    for rec in records:
        if store.has(rec.key):
            continue
        t = demos.trajectory(rec.key)
        case = demo_case(rec.traj_index, cfg.cases, cfg.seed, diameters).to_dict()
        jobs.append((rec.key, BranchJob(rec.traj_index, case, cfg.to_dict(), held, policy,
                                        sample_digest(t["frames"], t["actions"]), args.seed)))
    t0 = time.perf_counter()
    failures = []
    errored = 0
    run_steps = 0
    try:
        with make_executor(cfg.executor) as ex, (out / "attempts.jsonl").open("a") as log:
            for i, res in ex.imap_unordered(branch_job, [j for _, j in jobs], desc="branches"):
                key = jobs[i][0]
                if is_failure(res):
                    errored += 1
                    res = {"index": jobs[i][1].index, "success": False, "failure": f"error: {res.describe()}"}
                samples = res.pop("samples", None)
                if samples is not None:
                    store.append_trajectory(key, samples)
                    run_steps += int(res.get("branch_steps", 0))
                else:
                    failures.append(res)
                log.write(json.dumps(res) + "\n")
                log.flush()
        wall = time.perf_counter() - t0
        rows = len(store)
        k, h = s2.proposals, s2.horizon
        steps = sum(r.n for r in store.records) * k * h
        summary = {"demonstrations": len(records), "branched": store.n_trajectories, "panels": rows,
                   "branches": rows * k, "branch_steps": steps, "failed": failures,
                   "nonconverged_branches": sum(int(r.info.get("nonconverged_branches", 0)) for r in store.records),
                   "counts": store.counts(), "content_hash": store.content_hash(),
                   "wall_s_this_run": round(wall, 1),
                   "branch_steps_per_s_this_run": round(run_steps / wall, 1) if run_steps else None}
        store.set_meta("summary", summary)
    finally:
        store.close()
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "counts"}, indent=1))
    line = errors_line(errored, len(jobs), "demonstrations of this run", "their messages: attempts.jsonl")
    if line:
        print(line)
    return 0 if not failures and not errors_exit_code(errored, len(jobs)) else 1
