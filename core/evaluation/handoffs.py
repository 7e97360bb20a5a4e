"""Stage 1 alone over a case set: where the visual servo hands off, and how well it saw it.

The hand-off distribution (true radial and tilt error when Stage 1 declares the hand-off) is what Stage 2
starts from, so it is the statistic a change of perception or of the world is calibrated against. Each
case runs exactly the Stage 1 of ``evaluate``/``paired`` (same plant, servo and seed), without building any
Stage 2 part; per-case records are resumable by the same inputs hash as ``evaluate``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.cases import InsertionCase
from rodforesight.core.config import RunConfig, build, write_run_manifest
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.executors import is_failure, make_executor
from rodforesight.core.rollout.runner import EpisodeResult, run_stage1

_PARTS: dict[str, Any] = {}


@dataclass(frozen=True)
class HandoffJob:
    """Stage 1 of one case under one configuration (plain data, so any executor can carry it)."""

    case: dict
    config: dict


def _stage1_parts(cfg: RunConfig, diameter_mm: float) -> tuple[Any, Any, Any]:
    """Plant and Stage 1 controller for a configuration and rod diameter, built once per worker."""
    from rodforesight.core.rollout.env import InsertionEnv
    from rodforesight.core.rollout.plant import EnvPlant

    key = json.dumps([cfg.to_dict(), diameter_mm], sort_keys=True)
    if key not in _PARTS:
        reg = get_registry()
        task = cfg.task if diameter_mm == cfg.task.rod.diameter_mm else cfg.task.with_diameter(diameter_mm)
        env = InsertionEnv.from_config(cfg, task=task, registry=reg)
        _PARTS.clear()
        _PARTS[key] = (task, EnvPlant(env, cfg.perception.estimator, registry=reg),
                       reg.create_from("policies", cfg.stage1, slot="stage1"))
    return _PARTS[key]


def handoff_job(job: HandoffJob) -> dict[str, Any]:
    """Executor entry point: Stage 1 of one case with the case's episode seed; its hand-off record."""
    cfg = build(RunConfig, job.config)
    case = InsertionCase.from_dict(job.case, materials=cfg.task.material_names())
    task, plant, servo = _stage1_parts(cfg, case.diameter_mm)
    t0 = time.perf_counter()
    result = EpisodeResult(case.id, case.material)
    frame = plant.reset(case, cfg.seed * 100003 + case.seed)
    lever = task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)
    servo.reset({"task": task, "lever_mm": lever, "diameter_mm": case.diameter_mm})
    run_stage1(plant, servo, task, frame, result)
    return handoff_record(result, time.perf_counter() - t0)


def handoff_record(result: EpisodeResult, wall_s: float) -> dict[str, Any]:
    """One case's hand-off: success, failure, controls, true and estimated g, their errors."""
    rec: dict[str, Any] = {"case": result.case_id, "material": result.material, "success": result.stage1_success,
                           "failure": result.failure, "controls": result.stage1_steps, "wall_s": wall_s,
                           "true_g": result.handoff_true_g, "estimate": result.handoff_estimate}
    if result.handoff_true_g is not None:
        g = np.asarray(result.handoff_true_g, dtype=float)
        rec["radial_mm"], rec["tilt_deg"] = float(radial_error(g)), float(tilt_error(g))
        if result.handoff_estimate is not None:
            e = np.asarray(result.handoff_estimate, dtype=float)
            rec["estimate_error"] = {"lateral_mm": float(np.hypot(*(e[:2] - g[:2]))),
                                     "depth_mm": float(abs(e[2] - g[2])),
                                     "tilt_deg": float(np.hypot(*(e[3:] - g[3:])))}
    return rec


def handoff_summary(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stage 1 success and the hand-off distribution (median, p90) of the successful cases."""
    ok = [r for r in records if r.get("success")]
    out: dict[str, Any] = {"cases": len(records), "stage1_success": len(ok),
                           "stage1_rate": len(ok) / len(records) if records else float("nan"),
                           "failures": sorted({r["failure"] for r in records if r.get("failure")})}

    def stats(values: list[float]) -> dict[str, float]:
        v = np.asarray(values, dtype=float)
        return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "mean": float(v.mean())} \
            if len(v) else {}

    out["radial_mm"] = stats([r["radial_mm"] for r in ok])
    out["tilt_deg"] = stats([r["tilt_deg"] for r in ok])
    est = [r["estimate_error"] for r in ok if "estimate_error" in r]
    out["estimate_error"] = {k: stats([e[k] for e in est]) for k in ("lateral_mm", "depth_mm", "tilt_deg")}
    out["controls"] = stats([r["controls"] for r in ok])
    out["wall_s_per_case"] = stats([r["wall_s"] for r in records if "wall_s" in r])
    return out


def run_handoffs(cases: Sequence[InsertionCase], cfg: RunConfig, out: Path, command: str,
                 progress: bool = True) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Stage 1 on every case; ``out/cases/ID.json`` per case (kept on resume when made from the same
    inputs), ``out/summary.json``. A case whose job failed is recorded as an error and run again on resume."""
    from rodforesight.core.evaluation.campaign import case_inputs_hash

    if not cases:
        raise UserError("no cases to run (the case set is empty)")
    out.mkdir(parents=True, exist_ok=True)
    per_case = out / "cases"
    per_case.mkdir(exist_ok=True)
    config = cfg.to_dict()
    inputs = {c.id: case_inputs_hash(c, {k: v for k, v in config.items() if k not in ("stage2", "world_model",
                                                                                     "selector")})
              for c in cases}
    done: dict[str, dict[str, Any]] = {}
    for c in cases:
        path = per_case / f"{c.id}.json"
        if path.exists():
            rec = json.loads(path.read_text())
            if rec.get("inputs") == inputs[c.id] and not str(rec.get("failure") or "").startswith("error:"):
                done[c.id] = rec
    write_run_manifest(out, cfg, command, cases=[c.id for c in cases])
    todo = [c for c in cases if c.id not in done]
    jobs = [HandoffJob(c.to_dict(), config) for c in todo]
    with make_executor(cfg.executor) as ex:
        for i, rec in ex.imap_unordered(handoff_job, jobs, desc="stage 1", progress=progress):
            case = todo[i]
            if is_failure(rec):
                rec = {"case": case.id, "material": case.material, "success": False,
                       "failure": f"error: {rec.error_type}: {rec.message}"}
            rec["inputs"] = inputs[case.id]
            tmp = per_case / f".{case.id}.json.tmp"
            tmp.write_text(json.dumps(rec, indent=1) + "\n")
            tmp.replace(per_case / f"{case.id}.json")
            done[case.id] = rec
    records = [done[c.id] for c in cases]
    summary = handoff_summary(records)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return records, summary


def handoff_table(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (median / p90 of the true hand-off and of the estimate's error)."""
    def mp(d: dict, k: str, unit: str) -> str:
        s = d.get(k) or {}
        return f"{s['median']:.3f} / {s['p90']:.3f} {unit}" if s else "–"

    e = summary["estimate_error"]
    rows = [("Stage 1 success", f"{summary['stage1_success']}/{summary['cases']} "
             f"({100 * summary['stage1_rate']:.1f} %)"),
            ("true radial at hand-off (median / p90)", mp(summary, "radial_mm", "mm")),
            ("true tilt at hand-off (median / p90)", mp(summary, "tilt_deg", "°")),
            ("estimate lateral error (median / p90)", mp(e, "lateral_mm", "mm")),
            ("estimate tilt error (median / p90)", mp(e, "tilt_deg", "°")),
            ("controls to hand-off (median / p90)", mp(summary, "controls", "")),
            ("wall time per case (median / p90)", mp(summary, "wall_s_per_case", "s"))]
    lines = ["| statistic | value |", "| --- | --- |"] + [f"| {a} | {b} |" for a, b in rows]
    if summary["failures"]:
        lines.append(f"\nStage 1 failures: {', '.join(summary['failures'])}")
    return "\n".join(lines) + "\n"
