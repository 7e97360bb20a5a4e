"""``check_policy`` and ``check_world_model``: decision makers on real rendered observations.

The frames come from :class:`~rodforesight.core.rollout.env.InsertionEnv` (registered backend, ``raycast``
renderer, ``oracle`` segmenter) through the runner's :class:`~rodforesight.core.rollout.plant.EnvPlant`,
with the perception estimate, and pass through :func:`~rodforesight.core.policy.frames_for` exactly as the
runner hands them over: a component that is not privileged sees no truth and no case.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from rodforesight.core.cases import InsertionCase
from rodforesight.core.policy import (
    ChunkPolicy,
    Frame,
    Stage1Controller,
    WorldModel,
    context_for,
    frames_for,
    is_full_task,
)
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.env import InsertionEnv
from rodforesight.core.rollout.plant import EnvPlant
from rodforesight.core.task import TaskSpec, one_stage
from rodforesight.testing.common import FAR, NEAR, require


class _Scene:
    """A case rendered through the env: frames as the runner makes them."""

    def __init__(self, task: TaskSpec, case: InsertionCase, stage: int, backend: str, resolution: int,
                 registry: Any) -> None:
        env = InsertionEnv(task, backend=backend, segmenter="oracle", renderer="raycast", resolution=resolution,
                           stage=stage, registry=registry)
        self.plant = EnvPlant(env, "geometry", registry=registry)
        self.case, self.stage = case, stage
        self.context = {"task": task, "diameter_mm": case.diameter_mm, "case": case,
                        "lever_mm": task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)}

    def frames(self, n: int) -> list[Frame]:
        """``n`` frames from the case's initial pose: the reset frame, then zero-motion holds."""
        frames = [self.plant.reset(self.case, seed=0)]
        if self.stage == 2:
            self.plant.new_semantic_history()
        while len(frames) < n:
            frames.append(self.plant.hold())
        return frames


def _public_view_check(component: Any, frames: list[Frame], context: dict[str, Any]) -> None:
    privileged = getattr(component, "privileged", False)
    require(isinstance(privileged, bool), f"privileged must be a bool, got {privileged!r}")
    if not privileged:
        require(all(not f.info for f in frames_for(component, frames)) and "case" not in context_for(
            component, context), "a non-privileged component must get frames without info and no case")


def _check_stage1(policy: Stage1Controller, scene: _Scene, steps: int) -> None:
    bounds = scene.context["task"].stage1.bounds
    policy.reset(context_for(policy, scene.context))
    frame = scene.frames(1)[0]
    for _ in range(steps):
        a = np.asarray(policy.act(frames_for(policy, [frame])[0]), dtype=float)
        require(a.shape == (6,) and np.all(np.isfinite(a)), f"act() must return 6 finite values, got {a}")
        require(np.all(a >= bounds.low_array - 1e-9) and np.all(a <= bounds.high_array + 1e-9),
                f"act() left the Stage 1 bounds: {a}")
        require(isinstance(policy.handed_off, bool), "handed_off must be a bool")
        frame, _ = scene.plant.apply(a)
    require(not policy.handed_off, "a controller 57 mm from the hole must not declare the hand-off")


def _check_stage2(policy: ChunkPolicy, scene: _Scene, k: int) -> None:
    task: TaskSpec = scene.context["task"]
    spec = task.stage2
    policy.reset(context_for(policy, scene.context))
    frames = scene.frames(spec.history)
    history = frames_for(policy, frames)
    a = np.asarray(policy.propose(history, k, np.random.default_rng(0)), dtype=float)
    b = np.asarray(policy.propose(history, k, np.random.default_rng(0)), dtype=float)
    require(a.shape == (k, spec.horizon, 6), f"propose() must return [{k}, {spec.horizon}, 6], got {a.shape}")
    require(np.all(np.isfinite(a)), "propose() returned non-finite actions")
    require(np.array_equal(a, b), "the same history and rng seed must give the same proposals")
    lo, hi = spec.bounds.low_array, spec.bounds.high_array
    require(np.all(a >= lo - 1e-9) and np.all(a <= hi + 1e-9), "proposals leave the Stage 2 bounds")
    # one executed prefix and a second decision on the grown history, as in the runner
    for action in a[0, : spec.execute]:
        frame, _ = scene.plant.apply(action)
    history = frames_for(policy, [*frames, frame][-spec.history:])
    c = np.asarray(policy.propose(history, k, np.random.default_rng(1)), dtype=float)
    require(c.shape == a.shape and np.all(np.isfinite(c)), "a second decision failed")


def check_policy(policy: Any, task: TaskSpec | None = None, backend: str = "cosserat", resolution: int = 64,
                 k: int | None = None, registry: Any = None) -> None:
    """Check a Stage 1 controller or a Stage 2 chunk policy on real rendered observations.

    A Stage 1 controller acts for a few controls from a far start: 6 finite values inside the Stage 1 bounds,
    a boolean ``handed_off`` that stays false. A chunk policy proposes ``k`` (default: the task's K) chunks
    from a near-hand-off pose: shape ``[k, H, 6]``, finite, inside the Stage 2 bounds, reproducible for the
    same history and seed, and a second decision after an executed prefix. ``privileged`` must be a bool; a
    policy that is not privileged gets no truth (reading ``Frame.info`` or the case fails the check). A
    one-stage policy (``full_task = True``) is checked under the one-stage task unless ``task`` is given.
    """
    if task is None:  # a one-stage policy acts under the one-stage task's box and budget
        task = replace(TaskSpec(), stage2=one_stage()) if is_full_task(policy) else TaskSpec()
    registry = registry or get_registry()
    stage1 = isinstance(policy, Stage1Controller)
    require(stage1 or isinstance(policy, ChunkPolicy),
            f"{type(policy).__name__} implements neither Stage1Controller (reset, act, handed_off) "
            "nor ChunkPolicy (privileged, reset, propose)")
    scene = _Scene(task, FAR if stage1 else NEAR, 1 if stage1 else 2, backend, resolution, registry)
    _public_view_check(policy, scene.frames(1), scene.context)
    if stage1:
        _check_stage1(policy, scene, steps=5)
    else:
        _check_stage2(policy, scene, k or task.stage2.proposals)


def check_world_model(model: Any, task: TaskSpec | None = None, backend: str = "cosserat",
                      resolution: int = 64, k: int | None = None, registry: Any = None) -> None:
    """Check a world model on real rendered observations near the hand-off.

    ``reset(context)`` then ``predict(history, chunks)`` for ``k`` random chunks inside the Stage 2 bounds:
    ``[k, H + 1, 5]``, finite, index 0 (the current geometry) the same for every chunk, reproducible, and
    the chunks left unchanged. A model that is not privileged gets no truth.
    """
    task = task or TaskSpec()
    registry = registry or get_registry()
    spec = task.stage2
    k = k or spec.proposals
    require(isinstance(model, WorldModel), f"{type(model).__name__} does not implement WorldModel (reset, predict)")
    scene = _Scene(task, NEAR, 2, backend, resolution, registry)
    frames = scene.frames(spec.history)
    _public_view_check(model, frames, scene.context)
    model.reset(context_for(model, scene.context))
    rng = np.random.default_rng(0)
    chunks = spec.bounds.low_array + rng.uniform(size=(k, spec.horizon, 6)) * (
        spec.bounds.high_array - spec.bounds.low_array)
    kept = chunks.copy()
    history = frames_for(model, frames)
    g = np.asarray(model.predict(history, chunks), dtype=float)
    require(g.shape == (k, spec.horizon + 1, 5), f"predict() must return [{k}, {spec.horizon + 1}, 5], got {g.shape}")
    require(np.all(np.isfinite(g)), "predict() returned non-finite geometry")
    require(np.allclose(g[:, 0], g[0, 0]), "index 0 (the current geometry) must not depend on the chunk")
    require(np.array_equal(chunks, kept), "predict() modified the candidate chunks")
    again = np.asarray(model.predict(frames_for(model, frames), chunks), dtype=float)
    require(np.array_equal(g, again), "the same history and chunks must give the same prediction")

