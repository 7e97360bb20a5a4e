"""``rodforesight collect``: expert demonstrations into a resumable, content-hashed zarr data set.

``--diameters 2,4,6``: the diameter-study set (each trajectory's diameter from the list, see
:mod:`rodforesight.core.data.collect`). ``--full-task``: the one-stage baselines' set, the privileged
``full-task-expert`` from the initial pose all the way in, with the one-stage spec set in the config:
``task.stage2.bounds`` = translations ±1 mm (axial [0, 1] mm, into the hole only), rotations ±1°, and
``task.stage2.budget`` = 260 controls (the Stage 1 budget of 100 plus the Stage 2 budget of 160); any
``--set`` overrides these. Both options are kept in the store's meta (``meta["collect"]``, and
``meta["full_task"]``), and a folder collected with other options is refused. Without either option the
collection is exactly what it always was.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from rodforesight.core.cli.arguments import (
    add_config_args,
    add_executor_args,
    config_from_args,
    nonneg_float,
    out_dir,
    positive_int,
)
from rodforesight.core.config import EXPERT_STAGE2, versions, write_run_manifest
from rodforesight.core.data.collect import CollectJob, collect_job, demo_case, val_cells
from rodforesight.core.data.resume import (
    check_store,
    collect_inputs_hash,
    load_attempts,
    next_indices,
    stale_trajectories,
    trajectory_key,
)
from rodforesight.core.data.store import DemoStore, DemoStoreError, drop_trajectories
from rodforesight.core.evaluation.summary import errors_exit_code, errors_line
from rodforesight.core.rollout.components import check_components
from rodforesight.core.rollout.executors import is_failure, make_executor
from rodforesight.core.task import ONE_STAGE_TASK

PAPER_SAMPLES = 6654
#: the one-stage spec of a full-task collection (before the user's --set overrides)
FULL_TASK_OVERRIDES = ('stage2.type="full-task-expert"', *ONE_STAGE_TASK)


def diameter_list(text: str) -> list[float]:
    """argparse type: comma-separated rod diameters in mm, each in (0, 20), no repeats (e.g. ``2,4,6``)."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be comma-separated diameters in mm, e.g. 2,4,6") from None
    if not values:
        raise argparse.ArgumentTypeError("name at least one diameter, e.g. 2,4,6")
    bad = [v for v in values if not 0 < v < 20]
    if bad:
        raise argparse.ArgumentTypeError(f"diameter {bad[0]:g} mm is not allowed; each must lie in (0, 20) mm")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r} names a diameter twice")
    return values


def register(sub) -> None:
    """Add the subcommand."""
    p = sub.add_parser("collect", help="expert Stage 2 demonstrations from Stage 1 hand-offs -> zarr samples")
    add_config_args(p)
    add_executor_args(p)
    p.add_argument("--trajectories", type=positive_int, default=300,
                   help="successful trajectories wanted (paper: 300, both for Stage 2 and for --full-task)")
    p.add_argument("--out", required=True, help="output folder (demos.zarr, config.json, attempts.jsonl)")
    p.add_argument("--max-attempts", type=positive_int,
                   help="give up after this many attempts (default 1.5 × wanted)")
    p.add_argument("--noise", type=nonneg_float, default=None,
                   help="DART noise injection: Stage 2 executes the noisy-expert at this level (a fraction of "
                        "each bound's half-range) and samples keep the clean expert chunk as their label")
    p.add_argument("--diameters", type=diameter_list, default=None, metavar="D1,D2,...",
                   help="diameter study: each trajectory's rod diameter (mm) from this list, balanced over the "
                        "case cycle (paper: 2,4,6); default: 4 mm rods")
    p.add_argument("--full-task", action="store_true",
                   help="one-stage baselines' set: the privileged full-task expert drives the rod from the "
                        "initial pose all the way in (no Stage 1 hand-off); samples along the whole trajectory")
    p.set_defaults(func=run)


def collect_options(args) -> dict[str, Any] | None:
    """The collection options kept in the store's meta (``meta["collect"]``); ``None`` for the default
    collection, whose meta has never had the key."""
    if args.diameters is None and not args.full_task:
        return None
    return {"diameters": args.diameters, "full_task": bool(args.full_task)}


def describe_options(opts: dict[str, Any] | None) -> str:
    """The options as the command line says them."""
    if not opts:
        return "the default options (4 mm rods, Stage 2 from Stage 1 hand-offs)"
    parts = []
    if opts.get("diameters"):
        parts.append("--diameters " + ",".join(f"{d:g}" for d in opts["diameters"]))
    if opts.get("full_task"):
        parts.append("--full-task")
    return " ".join(parts) or "the default options"


def check_options(path: Path, opts: dict[str, Any] | None) -> None:
    """Refuse to resume a store collected with other ``--diameters`` / ``--full-task`` options."""
    if not path.exists():
        return
    with DemoStore.open(path) as store:
        stored = store.meta.get("collect")
    if stored != opts:
        raise DemoStoreError(
            f"{str(path.parent)!r} was collected with {describe_options(stored)}; this run asks for "
            f"{describe_options(opts)}: resume it with the same options, or use a new --out"
        )


def keep_recorded_executor(path: Path, meta: dict[str, Any]) -> None:
    """Where the jobs run does not change the data (every executor gives identical results), so a store may
    be resumed on another executor or worker count: the stored executor settings are kept in ``meta``."""
    if not path.exists():
        return
    try:
        old = DemoStore.open(path)
    except Exception:  # an unreadable store is reported by open_or_create
        return
    try:
        stored = dict(old.meta.get("config") or {})
    finally:
        old.close()
    mine = meta["config"]
    if {k: v for k, v in stored.items() if k != "executor"} == {k: v for k, v in mine.items() if k != "executor"}:
        mine["executor"] = stored.get("executor", mine.get("executor"))


def demonstrator_overrides(args) -> list[str]:
    """The ``--set`` list a collection runs with: the demonstrator is named here, whatever the configured
    Stage 2 (the privileged expert without a world model; the full-task expert and the one-stage spec with
    ``--full-task``; the noisy expert with ``--noise``), then the user's ``--set`` (which may change the
    one-stage spec), then the noise."""
    ours = [*EXPERT_STAGE2, *(FULL_TASK_OVERRIDES if args.full_task else ())]
    out = [*ours, *(args.overrides or [])]
    if args.noise is not None:
        out += ['stage2.type="noisy-expert"', f"stage2.options.noise={args.noise}"]
    return out


def run(args) -> int:
    """Collect until the wanted number of successes; an interrupted run resumes where it stopped, after
    verifying the stored trajectories (see :mod:`rodforesight.core.data.resume`)."""
    if args.noise is not None and args.full_task:
        raise ValueError("--noise and --full-task cannot be combined: DART noise is injected into the Stage 2 "
                         "expert, the full-task set is recorded with the full-task expert")
    args.overrides = demonstrator_overrides(args)
    cfg = config_from_args(args)
    opts = collect_options(args)
    out = out_dir(args.out)
    check_options(out / "demos.zarr", opts)
    check_components(cfg, args.diameters[0] if args.diameters else None)
    summary_path = out / "summary.json"
    if summary_path.exists():
        summary_path.unlink()  # outdated from here on; rewritten when this run completes
    frame = (cfg.perception.policy_resolution, cfg.perception.policy_resolution)
    meta: dict[str, Any] = {"config": cfg.to_dict(), "versions": versions(), "kind": "expert demonstrations"}
    if opts is not None:
        meta["collect"] = opts
    if args.full_task:
        meta.update(kind="full-task expert demonstrations", full_task=True, one_stage=one_stage(cfg))
    store_opts = {"history": cfg.task.stage2.history, "horizon": cfg.task.stage2.horizon}
    keep_recorded_executor(out / "demos.zarr", meta)
    store = DemoStore.open_or_create(out / "demos.zarr", meta, frame, match=("config", "collect"), **store_opts)
    wanted = args.trajectories
    limit = args.max_attempts or int(1.5 * wanted) + 5
    try:
        check_store(store)  # verify what is kept before appending to it
        expected = {trajectory_key(i): _inputs(i, cfg, args.diameters) for i in range(limit)}
        stale = stale_trajectories(store, expected)
        if stale:  # made from other inputs: collected again
            store.close()
            drop_trajectories(out / "demos.zarr", stale)
            store = DemoStore.open_or_create(out / "demos.zarr", meta, frame, **store_opts)
    except BaseException:
        store.close()
        raise
    write_run_manifest(out, cfg, "collect " + " ".join(sys.argv[2:]))
    attempts_path = out / "attempts.jsonl"
    held = val_cells(cfg.cases, cfg.seed)
    t0 = time.perf_counter()
    try:
        attempted = load_attempts(attempts_path, store)
        tried, errored = _collect(store, cfg, wanted, limit, held, attempted, attempts_path, args.diameters)
        summary = {
            "trajectories": store.n_trajectories, "wanted": wanted, "attempts": len(attempted),
            "failed_attempts": sum(not r["success"] for r in attempted.values()),
            "samples": len(store), "paper_samples": PAPER_SAMPLES, "counts": store.counts(),
            "noise": cfg.stage2.options.get("noise", 0.0) if cfg.stage2.type == "noisy-expert" else 0.0,
            "contact_samples": sum(int(r.info.get("contact_samples", 0)) for r in store.records),
            "off_nominal_samples": sum(int(r.info.get("off_nominal_samples", 0)) for r in store.records),
            "val_cells": list(held), "content_hash": store.content_hash(),
            "wall_s_this_run": round(time.perf_counter() - t0, 1),
        }
        if opts is not None:  # the default summary keeps its keys
            summary.update(_study_summary(store, opts))
        store.set_meta("summary", summary)
    finally:
        store.close()
    summary_path.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    line = errors_line(errored, tried, "attempts of this run", "their messages: attempts.jsonl")
    if line:
        print(line)
    return 0 if summary["trajectories"] >= wanted and not errors_exit_code(errored, tried) else 1


def one_stage(cfg) -> dict[str, Any]:
    """The one-stage spec of a full-task set (meta and summary), and how to train a policy on it: the
    diffusion policy normalises actions by its ``action_low``/``action_high``, the Stage 2 bounds by
    default, so a one-stage policy is trained with the set's box."""
    s2 = cfg.task.stage2
    low, high = list(s2.bounds.low), list(s2.bounds.high)
    return {"bounds": {"low": low, "high": high}, "budget": s2.budget, "expert": cfg.stage2.type,
            "train_set": [f"action_low={json.dumps(low)}", f"action_high={json.dumps(high)}"]}


def _study_summary(store: DemoStore, opts: dict[str, Any]) -> dict[str, Any]:
    """Summary entries of a diameter-study or full-task set."""
    by_diameter: dict[str, dict[str, int]] = {}
    for r in store.records:
        d = by_diameter.setdefault(f"{float(r.info.get('diameter_mm', 4.0)):g}", {"trajectories": 0, "samples": 0})
        d["trajectories"] += 1
        d["samples"] += r.n
    out: dict[str, Any] = {"diameters": opts["diameters"], "full_task": opts["full_task"],
                           "by_diameter": dict(sorted(by_diameter.items(), key=lambda kv: float(kv[0])))}
    if opts["full_task"]:
        out["approach_samples"] = sum(int(r.info.get("approach_samples", 0)) for r in store.records)
        out["one_stage"] = store.meta.get("one_stage")
    return out


def _inputs(index: int, cfg, diameters=None) -> str:
    return collect_inputs_hash(demo_case(index, cfg.cases, cfg.seed, diameters).to_dict(), cfg.to_dict())


def _collect(store, cfg, wanted: int, limit: int, held, attempted: dict, attempts_path: Path,
             diameters=None) -> tuple[int, int]:
    """Submit attempts in index order (the smallest not yet attempted) until enough trajectories are
    committed or the limit is reached; ``(attempts made, attempts that ended in an error)``."""
    tried = errored = 0
    with make_executor(cfg.executor) as ex, attempts_path.open("a") as log:
        while store.n_trajectories < wanted:
            todo = next_indices(attempted, wanted - store.n_trajectories, limit)
            if not todo:
                break
            jobs = [CollectJob(i, demo_case(i, cfg.cases, cfg.seed, diameters).to_dict(), cfg.to_dict(), held)
                    for i in todo]
            for k, res in ex.imap_unordered(collect_job, jobs, desc=f"collect ({store.n_trajectories}/{wanted})"):
                tried += 1
                if is_failure(res):
                    errored += 1
                    res = {"index": todo[k], "success": False, "failure": f"error: {res.describe()}"}
                samples = res.pop("samples", None)
                if samples is not None:
                    store.append_trajectory(trajectory_key(res["index"]), samples,
                                            inputs=_inputs(res["index"], cfg, diameters))
                log.write(json.dumps(res) + "\n")
                log.flush()
                attempted[res["index"]] = res
    return tried, errored
