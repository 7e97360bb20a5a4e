"""Matched branches of a frozen policy over a whole demonstration set, resumable (``DIR/branches.zarr``).

Each demonstration is replayed bit-identically (:func:`rodforesight.core.data.branches.branch_job`), and at
each of its samples the policy proposes K chunks rolled out from the committed state the expert had
there. The store is keyed on the demonstrations' content hash, the policy and its weights and the seed, so
a re-run resumes only when all of them are the same; the replay runs under the demonstrations' own config
(only where jobs run may change).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from rodforesight.core.config import RunConfig, apply_override, build, versions, write_run_manifest
from rodforesight.core.data.branches import BranchJob, branch_job, sample_digest
from rodforesight.core.data.collect import demo_case, val_cells
from rodforesight.core.data.jobs import commit_results
from rodforesight.core.data.store import DemoStore
from rodforesight.core.errors import UserError
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import check_components
from rodforesight.core.rollout.executors import make_executor
from rodforesight.core.weights import component_weights


def open_demos(data: str | Path) -> DemoStore:
    """The demonstration store of a collect output folder (``DIR/demos.zarr``) or the store itself."""
    p = Path(data)
    p = p / "demos.zarr" if (p / "demos.zarr").exists() else p
    if not p.exists():
        raise UserError(f"{str(data)!r}: no demonstration store there (expected DIR/demos.zarr)")
    return DemoStore.open(p)


def branch_set(data: str | Path, out: Path, policy_type: str, checkpoint: str, *, limit: int | None = None,
               seed: int = 0, executor: list[str] | tuple[str, ...] = (), world_model: dict | None = None,
               selector: dict | None = None, command: str = "branches") -> tuple[dict[str, Any], int, int]:
    """Branch the first ``limit`` demonstrations of ``data`` (all by default; those already in the store are
    kept) with the frozen ``policy_type`` policy at ``checkpoint``; ``executor`` are ``--set``-style
    assignments of where jobs run. With ``world_model`` (component data; ``selector``: the paper's rule by
    default) the branches start from the states the predictive controller (that policy, that world model)
    reaches from each demonstration's case instead of the demonstration's own states, failed episodes
    included. Returns ``(summary, jobs run, jobs that ended in an error)``; the summary is also written to
    ``out/summary.json`` and the store's meta."""
    demos = open_demos(data)
    meta = demos.meta
    collected = meta.get("collect") or {}
    if collected.get("full_task"):
        raise UserError(f"{str(data)!r} is a full-task set: matched branches replay Stage 2 demonstrations; "
                         "pass a set collected from Stage 1 hand-offs")
    diameters = collected.get("diameters")  # the diameter study: each trajectory's rod, as collected
    config = dict(meta["config"])
    for assignment in executor:
        apply_override(config, assignment)
    cfg = build(RunConfig, config)
    policy = {"type": policy_type, "options": {"checkpoint": str(checkpoint), "threads": 1}}
    controller = None
    checks = [("policies", policy, "stage2")]
    if world_model is not None:
        controller = {"stage2": policy, "world_model": world_model,
                      "selector": selector or {"type": "paper", "options": {}}}
        checks += [("world_models", world_model, "world_model"), ("selectors", controller["selector"], "selector")]
    check_components(cfg, None, checks)  # the replay's parts, the frozen policy, the controller's parts
    write_run_manifest(out, cfg, command, demos=demos.content_hash(), policy=policy, controller=controller)
    s2 = cfg.task.stage2
    reg = get_registry()
    store_meta = {"kind": "matched branches" if controller is None else "matched branches at controller states",
                  "demos": demos.content_hash(), "policy": policy,
                  "policy_weights": component_weights(reg, "policies", policy),
                  "controller": controller,
                  "controller_weights": None if controller is None else component_weights(
                      reg, "world_models", controller["world_model"]),
                  "config": cfg.to_dict(), "versions": versions(), "seed": seed}
    store = DemoStore.open_or_create(out / "branches.zarr", store_meta, tuple(demos.schema["frame_shape"]),
                                     history=s2.history, horizon=s2.horizon, candidates=s2.proposals,
                                     match=("demos", "policy", "policy_weights", "seed", "controller",
                                            "controller_weights"))
    held = val_cells(cfg.cases, cfg.seed)
    records = sorted(demos.records, key=lambda r: r.key)[:limit]
    jobs = []
    for rec in records:
        if store.has(rec.key):
            continue
        t = demos.trajectory(rec.key)
        case = demo_case(rec.traj_index, cfg.cases, cfg.seed, diameters).to_dict()
        jobs.append((rec.key, BranchJob(rec.traj_index, case, cfg.to_dict(), held, policy,
                                        sample_digest(t["frames"], t["actions"]), seed, controller)))
    key_of = {job.index: key for key, job in jobs}
    t0 = time.perf_counter()
    failures, errored, run_steps = [], 0, 0
    try:
        with make_executor(cfg.executor) as ex, (out / "attempts.jsonl").open("a") as log:
            for res, committed, failed in commit_results(
                    ex, branch_job, [j for _, j in jobs], store, log, index=lambda i: jobs[i][1].index,
                    key=lambda r: key_of[r["index"]], desc="branches"):
                errored += failed
                if committed:
                    run_steps += int(res.get("branch_steps", 0))
                else:
                    failures.append(res)
        wall = time.perf_counter() - t0
        rows, k, h = len(store), s2.proposals, s2.horizon
        summary = {"demonstrations": len(records), "branched": store.n_trajectories, "panels": rows,
                   "branches": rows * k, "branch_steps": sum(r.n for r in store.records) * k * h, "failed": failures,
                   "nonconverged_branches": sum(int(r.info.get("nonconverged_branches", 0)) for r in store.records),
                   "counts": store.counts(), "content_hash": store.content_hash(),
                   "wall_s_this_run": round(wall, 1),
                   "branch_steps_per_s_this_run": round(run_steps / wall, 1) if run_steps else None}
        store.set_meta("summary", summary)
    finally:
        store.close()
        demos.close()
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary, len(jobs), errored
