"""Running cases as independent, seeded jobs: the same job gives the same result on any executor.

A job carries plain data (the case and the resolved config as dicts), so it can be pickled to a
spawned process or a Ray worker; each worker builds its env, estimator and policies once per
configuration through the registry and reuses them.
"""

from __future__ import annotations

from dataclasses import dataclass

from rodforesight.core.cases import InsertionCase
from rodforesight.core.config import RunConfig, build
from rodforesight.core.rollout.components import components
from rodforesight.core.rollout.runner import EpisodeResult, run_episode
from rodforesight.core.rollout.trace import TracingPlant, trace_arrays


@dataclass(frozen=True)
class EpisodeJob:
    """One case under one configuration."""

    case: dict
    config: dict
    keep_steps: bool = True
    keep_snapshots: bool = False
    keep_trace: bool = False  # the viewer's trace (rodforesight.core.rollout.trace) in snapshots["trace"]


def run_case(case: InsertionCase, cfg: RunConfig, trace: bool = False) -> EpisodeResult:
    """Both stages on one case with the case's own seed (offset by the run seed).

    ``trace``: also keep the viewer's trace of the episode (3-D geometry and camera images per step) as
    ``result.snapshots["trace"]`` (:func:`~rodforesight.core.rollout.trace.trace_arrays`); the result is
    the same either way.
    """
    c = components(cfg, case.diameter_mm)
    task = c["task"]
    lever = task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)
    plant = TracingPlant(c["plant"]) if trace else c["plant"]
    result = run_episode(plant, case, task, c["stage1"], c["stage2"], c["world_model"],
                         seed=cfg.seed * 100003 + case.seed, lever_mm=lever, selector=c["selector"])
    if trace:
        result.snapshots["trace"] = trace_arrays(plant.frames, result.steps)
    return result


def episode_job(job: EpisodeJob) -> EpisodeResult:
    """Executor entry point: rebuild case and config from plain data and run the episode."""
    cfg = build(RunConfig, job.config)
    case = InsertionCase.from_dict(job.case, materials=cfg.task.material_names())
    result = run_case(case, cfg, trace=job.keep_trace)
    if not job.keep_steps:
        result.steps = []
    if not job.keep_snapshots:
        result.snapshots = {k: v for k, v in result.snapshots.items() if k == "trace"}
    return result
