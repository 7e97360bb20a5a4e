"""Matched branches: from one committed physical state, every candidate chunk rolled out on the physics.

At each demonstration decision point the frozen policy proposes K chunks of H actions from the sample's
frames; each chunk is stepped from exactly the committed state the expert had there (the backend's
batched stepping, states are values), recording the true geometry after every action, convergence and
the contact force. A branch whose transition does not converge stops there: its remaining steps repeat
the last committed geometry and are marked invalid, so a world model is never trained on them.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from rodforesight.core.config import Component, build
from rodforesight.core.data.collect import CollectJob, record_demo
from rodforesight.core.policy import Frame, public_context
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import create


@dataclass
class BranchRollout:
    """The outcome of K matched branches: geometry ``[K, H + 1, 5]``, validity and contact ``[K, H]``."""

    g: np.ndarray
    valid: np.ndarray
    contact_n: np.ndarray

    @property
    def nonconverged(self) -> int:
        """Branches that stopped on a transition that did not converge."""
        return int(np.sum(~self.valid.all(axis=1)))


def rollout_chunks(backend: Any, state: Any, chunks: np.ndarray, dt: float) -> BranchRollout:
    """Step every chunk from a copy of ``state`` (one ``step_batch`` per action index over live branches)."""
    chunks = np.asarray(chunks, dtype=float)
    k, h = chunks.shape[:2]
    g = np.empty((k, h + 1, 5))
    valid = np.zeros((k, h), dtype=bool)
    contact = np.zeros((k, h))
    g[:, 0] = np.asarray(backend.geometry(state).g, dtype=float)
    states = [state.copy() for _ in range(k)]
    alive = list(range(k))
    for j in range(h):
        if alive:
            results = backend.step_batch([states[i] for i in alive], chunks[alive, j], dt)
            still = []
            for i, (new, info) in zip(alive, results, strict=True):
                if info.converged:
                    states[i] = new
                    g[i, j + 1] = np.asarray(backend.geometry(new).g, dtype=float)
                    valid[i, j] = True
                    contact[i, j] = float(np.linalg.norm(info.contact_force_n))
                    still.append(i)
                else:
                    g[i, j + 1] = g[i, j]
            alive = still
        dead = [i for i in range(k) if i not in alive]
        for i in dead:
            if not valid[i, j]:
                g[i, j + 1] = g[i, j]
    return BranchRollout(g, valid, contact)


@dataclass(frozen=True)
class BranchJob:
    """Matched branches of one demonstration: replay it, branch the frozen policy at every sample."""

    index: int
    case: dict
    config: dict  # the collection's resolved config (from the demonstration store's meta)
    val_cells: tuple[int, ...]
    policy: dict  # the frozen policy as component data: {"type": ..., "options": {...}}
    expected: str  # sha256 of the stored trajectory's frames and actions: the replay must reproduce it
    seed: int = 0
    #: a predictive controller ({"stage2", "world_model", "selector"} component data): run it from the
    #: demonstration's case and branch at the states it reaches, instead of replaying the demonstration
    controller: dict | None = None


def sample_digest(frames: np.ndarray, actions: np.ndarray) -> str:
    """sha256 of a trajectory's sample frames and action labels (uint8 and float32, C order)."""
    h = hashlib.sha256(np.ascontiguousarray(frames, dtype=np.uint8).tobytes())
    h.update(np.ascontiguousarray(actions, dtype=np.float32).tobytes())
    return h.hexdigest()


_POLICIES: dict[str, Any] = {}


def _policy(component: dict) -> Any:
    key = json.dumps(component, sort_keys=True)
    if key not in _POLICIES:
        _POLICIES.clear()
        _POLICIES[key] = create("policies", build(Component, component, "policy"), "stage2", get_registry())
    return _POLICIES[key]


def branch_job(job: BranchJob) -> dict[str, Any]:
    """Replay the demonstration (bit-identical states), or run the job's controller from its case, then at
    each sample roll out K policy chunks."""
    t0 = time.perf_counter()
    base = {"index": job.index, "case_id": job.case["id"]}
    if job.controller is not None:
        demo = record_demo(CollectJob(job.index, job.case, {**job.config, **job.controller}, job.val_cells),
                           controller=True)
        if demo.samples is None:
            return {**base, "success": False, "failure": f"the controller reached no decision: {demo.failure}"}
    else:
        demo = record_demo(CollectJob(job.index, job.case, job.config, job.val_cells))
        if demo.samples is None:
            return {**base, "success": False, "failure": f"replay did not succeed: {demo.failure}"}
        if sample_digest(demo.samples["frames"], demo.samples["actions"]) != job.expected:
            return {**base, "success": False, "failure": "replay differs from the stored demonstration"}
    samples = demo.samples
    task = demo.parts["task"]
    s2 = task.stage2
    backend = demo.parts["plant"].env.backend
    policy = _policy(job.policy)
    policy.reset(public_context({"task": task, "diameter_mm": job.case["diameter_mm"]}))
    n = len(samples["g"])
    k, h = s2.proposals, s2.horizon
    out = {"actions": np.zeros((n, k, h, 6)), "future_g": np.zeros((n, k, h, 5)),
           "action_valid": np.zeros((n, k, h), np.uint8), "contact_n": np.zeros((n, k, h)), "g": np.zeros((n, 5)),
           "estimate": np.full((n, 5), np.nan), "lever_mm": np.full(n, task.rod.length_mm - task.grasp.centre(
               job.case["grasp"], task.rod))}
    nonconverged = 0
    for i, src in enumerate(samples["source"]):
        state = demo.plant.log[src][1].info["state"]
        frames = [Frame({"side": f[0], "wrist": f[1]}, True) for f in samples["frames"][i]]
        chunks, _ = s2.bounds.clip(policy.propose(frames, k, np.random.default_rng([job.seed, job.index, i])))
        roll = rollout_chunks(backend, state, chunks, s2.dt_s)
        out["actions"][i], out["future_g"][i] = chunks, roll.g[:, 1:]
        out["action_valid"][i], out["contact_n"][i], out["g"][i] = roll.valid, roll.contact_n, roll.g[0, 0]
        nonconverged += roll.nonconverged
        seen = [f for _, f in demo.plant.log[: src + 1] if f.valid and f.estimate is not None]
        if seen:  # what the controller's perception estimated at the latest frame it saw
            out["estimate"][i] = seen[-1].estimate
    panels = {"frames": samples["frames"], **out, "phase": samples["phase"], "split": samples["split"],
              "step": samples["step"], "case_id": samples["case_id"], "traj_index": job.index,
              "info": {"nonconverged_branches": int(nonconverged),
                       **({} if job.controller is None else {"controller_success": bool(demo.result.success),
                                                            "controller_failure": demo.result.failure})}}
    return {**base, "success": True, "samples": panels, "branches": n * k, "branch_steps": n * k * h,
            "nonconverged_branches": int(nonconverged), "wall_s": round(time.perf_counter() - t0, 3)}
