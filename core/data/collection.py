"""A resumable, verified collection of expert demonstrations into ``DIR/demos.zarr``.

:func:`collect_set` is the whole collection behind ``rodforesight collect``: the options a store was made
with are checked (a folder collected with other ``diameters`` / ``full_task`` options is refused), the
executor settings of a store are carried over (every executor gives the same data), trajectories made
from other inputs are dropped and collected again, and attempts run in index order on the configured
executor until enough are committed (:mod:`rodforesight.core.data.collect` is one attempt,
:mod:`rodforesight.core.data.resume` what a resume keeps). ``full_task``: the one-stage baselines' set,
the privileged ``full-task-expert`` from the initial pose all the way in, with the one-stage spec set in
the config (:data:`FULL_TASK_OVERRIDES`); both options are kept in the store's meta.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from rodforesight.core.config import EXPERT_STAGE2, RunConfig, versions, write_run_manifest
from rodforesight.core.data.collect import CollectJob, collect_job, demo_case, val_cells
from rodforesight.core.data.jobs import commit_results
from rodforesight.core.data.resume import (
    check_store,
    collect_inputs_hash,
    load_attempts,
    next_indices,
    stale_trajectories,
    trajectory_key,
)
from rodforesight.core.data.store import DemoStore, DemoStoreError, drop_trajectories
from rodforesight.core.errors import UserError
from rodforesight.core.rollout.components import check_components
from rodforesight.core.rollout.executors import make_executor
from rodforesight.core.task import ONE_STAGE_TASK

PAPER_SAMPLES = 6654
#: the one-stage spec of a full-task collection (before the user's --set overrides)
FULL_TASK_OVERRIDES = ('stage2.type="full-task-expert"', *ONE_STAGE_TASK)


def collect_options(diameters: list[float] | None, full_task: bool) -> dict[str, Any] | None:
    """The collection options kept in the store's meta (``meta["collect"]``); ``None`` for the default
    collection, whose meta has never had the key."""
    if diameters is None and not full_task:
        return None
    return {"diameters": diameters, "full_task": bool(full_task)}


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
            f"{describe_options(opts)}: resume it with the same options, or collect into a new folder"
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


def demonstrator_overrides(overrides: list[str] | None, full_task: bool, noise: float | None) -> list[str]:
    """The ``--set`` list a collection runs with: the demonstrator is named here, whatever the configured
    Stage 2 (the privileged expert without a world model; the full-task expert and the one-stage spec with
    ``full_task``; the noisy expert with ``noise``), then the user's ``overrides`` (which may change the
    one-stage spec), then the noise."""
    if noise is not None and full_task:
        raise UserError("DART noise and the full-task set cannot be combined: noise is injected into the "
                         "Stage 2 expert, the full-task set is recorded with the full-task expert")
    ours = [*EXPERT_STAGE2, *(FULL_TASK_OVERRIDES if full_task else ())]
    out = [*ours, *(overrides or [])]
    if noise is not None:
        out += ['stage2.type="noisy-expert"', f"stage2.options.noise={noise}"]
    return out


def collect_set(cfg: RunConfig, out: Path, wanted: int, *, max_attempts: int | None = None,
                diameters: list[float] | None = None, full_task: bool = False,
                command: str = "collect") -> tuple[dict[str, Any], int, int]:
    """Collect into ``out`` until ``wanted`` successes are committed; an interrupted collection resumes
    where it stopped, after verifying the stored trajectories (:mod:`rodforesight.core.data.resume`):
    options and components checked first, the executor settings of a store carried over, trajectories made
    from other inputs dropped. Returns ``(summary, attempts made, attempts that ended in an error)``; the
    summary is also written to ``out/summary.json`` and the store's meta."""
    opts = collect_options(diameters, full_task)
    check_options(out / "demos.zarr", opts)
    check_components(cfg, diameters[0] if diameters else None)
    summary_path = out / "summary.json"
    if summary_path.exists():
        summary_path.unlink()  # outdated from here on; rewritten when this run completes
    frame = (cfg.perception.policy_resolution, cfg.perception.policy_resolution)
    meta: dict[str, Any] = {"config": cfg.to_dict(), "versions": versions(), "kind": "expert demonstrations"}
    if opts is not None:
        meta["collect"] = opts
    if full_task:
        meta.update(kind="full-task expert demonstrations", full_task=True, one_stage=one_stage(cfg))
    store_opts = {"history": cfg.task.stage2.history, "horizon": cfg.task.stage2.horizon}
    keep_recorded_executor(out / "demos.zarr", meta)
    store = DemoStore.open_or_create(out / "demos.zarr", meta, frame, match=("config", "collect"), **store_opts)
    limit = max_attempts or int(1.5 * wanted) + 5
    try:
        check_store(store)  # verify what is kept before appending to it
        expected = {trajectory_key(i): _inputs(i, cfg, diameters) for i in range(limit)}
        stale = stale_trajectories(store, expected)
        if stale:  # made from other inputs: collected again
            store.close()
            drop_trajectories(out / "demos.zarr", stale)
            store = DemoStore.open_or_create(out / "demos.zarr", meta, frame, **store_opts)
    except BaseException:
        store.close()
        raise
    write_run_manifest(out, cfg, command)
    attempts_path = out / "attempts.jsonl"
    held = val_cells(cfg.cases, cfg.seed)
    t0 = time.perf_counter()
    try:
        attempted = load_attempts(attempts_path, store)
        tried, errored = _collect(store, cfg, wanted, limit, held, attempted, attempts_path, diameters)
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
    return summary, tried, errored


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
            for res, _, failed in commit_results(
                    ex, collect_job, jobs, store, log, index=todo.__getitem__,
                    key=lambda r: trajectory_key(r["index"]), inputs=lambda r: _inputs(r["index"], cfg, diameters),
                    desc=f"collect ({store.n_trajectories}/{wanted})"):
                tried += 1
                errored += failed
                attempted[res["index"]] = res
    return tried, errored
