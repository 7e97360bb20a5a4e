"""Running cases as independent, seeded jobs: the same job gives the same result on any executor.

A job carries plain data (the case and the resolved config as dicts), so it can be pickled to a
spawned process or a Ray worker; each worker builds its env, estimator and policies once per
configuration through the registry and reuses them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from .cases import InsertionCase
from .config import RunConfig, build
from .registry import get_registry
from .runner import EpisodeResult, run_episode

_CACHE: dict[str, Any] = {}


@dataclass(frozen=True)
class EpisodeJob:
    """One case under one configuration."""

    case: dict
    config: dict
    keep_steps: bool = True
    keep_snapshots: bool = False


def components(cfg: RunConfig, diameter_mm: float) -> dict[str, Any]:
    """Env-backed plant, Stage 1 controller, Stage 2 policy and world model for a configuration."""
    from .env import InsertionEnv
    from .plant import EnvPlant

    key = json.dumps([cfg.to_dict(), diameter_mm], sort_keys=True)
    if key in _CACHE:
        return _CACHE[key]
    reg = get_registry()
    task = cfg.task if diameter_mm == cfg.task.rod.diameter_mm else cfg.task.with_diameter(diameter_mm)
    env = InsertionEnv.from_config(cfg, task=task, registry=reg)
    built = {
        "task": task,
        "plant": EnvPlant(env, cfg.perception.estimator, registry=reg),
        "stage1": reg.create("policies", cfg.stage1.type, **cfg.stage1.options),
        "stage2": reg.create("policies", cfg.stage2.type, **cfg.stage2.options),
        "world_model": None if cfg.world_model.type == "none"
        else reg.create("world_models", cfg.world_model.type, **cfg.world_model.options),
    }
    _CACHE.clear()  # one configuration per worker at a time keeps memory bounded
    _CACHE[key] = built
    return built


def run_case(case: InsertionCase, cfg: RunConfig) -> EpisodeResult:
    """Both stages on one case with the case's own seed (offset by the run seed)."""
    c = components(cfg, case.diameter_mm)
    task = c["task"]
    lever = task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)
    return run_episode(c["plant"], case, task, c["stage1"], c["stage2"], c["world_model"],
                       seed=cfg.seed * 100003 + case.seed, lever_mm=lever)


def episode_job(job: EpisodeJob) -> EpisodeResult:
    """Executor entry point: rebuild case and config from plain data and run the episode."""
    case = InsertionCase.from_dict(job.case)
    cfg = build(RunConfig, job.config)
    result = run_case(case, cfg)
    if not job.keep_steps:
        result.steps = []
    if not job.keep_snapshots:
        result.snapshots = {}
    return result
