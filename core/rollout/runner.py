"""The two-stage episode: Stage 1 servo to the hand-off, then Stage 2 chunked predictive insertion.

Written against a :class:`Plant` (physics + perception behind two calls), so the same loop runs any
backend, any perception stack and any Stage 1 / Stage 2 / world-model / selector plugin. What ends each
stage, and why, comes from the rulebook (:mod:`rodforesight.core.rules`), which the env applies too.

The runner itself sees the truth (it records it); it hands a decision maker that is not privileged only
public frames and the public reset context (:func:`~rodforesight.core.policy.frames_for`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from rodforesight.core.backend import StepInfo
from rodforesight.core.cases import InsertionCase
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.policy import (
    ChunkPolicy,
    ChunkSelector,
    EnsembleWorldModel,
    Frame,
    PaperSelector,
    Stage1Controller,
    WorldModel,
    context_for,
    frames_for,
)
from rodforesight.core.rules import Stage1Rules, Stage2Rules, inserted
from rodforesight.core.task import TaskSpec


class Plant(Protocol):
    """Physics and perception: apply a motion, observe the result."""

    def reset(self, case: InsertionCase, seed: int) -> Frame:
        """Start from the case's initial configuration; the first frame."""

    def apply(self, action: np.ndarray, observe: bool | None = None) -> tuple[Frame, StepInfo]:
        """Execute one control interval; observe after it where the rulebook says (``observe``: the
        control ends an executed prefix)."""

    def hold(self) -> Frame:
        """Re-acquire an observation without moving (physics still settles for one interval)."""

    def new_semantic_history(self) -> None:
        """Forget tracking state (Stage 2 starts with a fresh semantic history)."""


@dataclass
class StepRecord:
    """One control of an episode, for reports and data sets.

    ``action`` is the commanded control; ``executed_fraction`` the share of it the gripper made (below 1
    where the force-limited robot stopped at the limit named by ``limited``; the executed motion is
    ``executed_fraction × action``).
    """

    stage: int
    action: list[float]
    true_g: list[float]
    estimate: list[float] | None
    valid: bool
    converged: bool
    contact_force_n: float
    observed: bool = True
    limited: str | None = None
    executed_fraction: float = 1.0


@dataclass
class EpisodeResult:
    """Outcome of one case: per-stage results, failure reason and the full step log."""

    case_id: str
    material: str
    stage1_success: bool = False
    stage1_steps: int = 0
    handoff_true_g: list[float] | None = None
    handoff_estimate: list[float] | None = None
    stage2_success: bool = False
    stage2_steps: int = 0
    final_g: list[float] | None = None
    failure: str | None = None
    steps: list[StepRecord] = field(default_factory=list)
    decisions: list[dict[str, Any]] = field(default_factory=list)  # Stage 2: one entry per chunk decision
    wall_s: float = 0.0
    snapshots: dict[str, Any] = field(default_factory=dict, repr=False)  # observations at hand-off and end

    @property
    def success(self) -> bool:
        """Overall success counts from the original initial condition."""
        return self.stage1_success and self.stage2_success

    @property
    def handoff_radial_mm(self) -> float | None:
        """True radial error at hand-off."""
        return None if self.handoff_true_g is None else float(radial_error(self.handoff_true_g))

    @property
    def handoff_tilt_deg(self) -> float | None:
        """True tilt error at hand-off."""
        return None if self.handoff_true_g is None else float(tilt_error(self.handoff_true_g))

    def to_dict(self, with_steps: bool = True) -> dict[str, Any]:
        """JSON-ready view."""
        d = asdict(self)
        d.pop("snapshots")
        d.update(success=self.success, handoff_radial_mm=self.handoff_radial_mm,
                 handoff_tilt_deg=self.handoff_tilt_deg)
        if not with_steps:
            d.pop("steps")
        return d


def _record(result: EpisodeResult, stage: int, action: np.ndarray, frame: Frame, info: StepInfo | None):
    g = frame.info["geometry"].g
    result.steps.append(StepRecord(
        stage, [float(v) for v in action], [float(v) for v in g],
        None if frame.estimate is None else [float(v) for v in frame.estimate], bool(frame.valid),
        True if info is None else bool(info.converged),
        0.0 if info is None else float(np.linalg.norm(info.contact_force_n)),
        bool(frame.observed),
        None if info is None else info.limited,
        1.0 if info is None else float(info.executed_fraction),
    ))


def _true_g(frame: Frame) -> np.ndarray:
    return np.asarray(frame.info["geometry"].g, dtype=float)


def run_stage1(plant: Plant, servo: Stage1Controller, task: TaskSpec, frame: Frame,
               result: EpisodeResult) -> Frame:
    """Servo until the controller's hand-off, or the rulebook ends the stage; returns the last frame.

    The hand-off is the controller's own declaration (it sees estimates only); the budgets (motions, the
    control cap) and nonconvergence come from :class:`~rodforesight.core.rules.Stage1Rules`.
    """
    rules = Stage1Rules(task.stage1)
    while True:
        action = servo.act(frames_for(servo, [frame])[0])
        if servo.handed_off:
            result.stage1_success = True
            result.handoff_true_g = [float(v) for v in _true_g(frame)]
            result.handoff_estimate = None if frame.estimate is None else [float(v) for v in frame.estimate]
            break
        refused = rules.refuse(action)
        if refused is not None:
            result.failure = refused.message(1)
            break
        frame, info = plant.apply(np.asarray(action) if np.any(action != 0) else np.zeros(6))
        _record(result, 1, action, frame, info)
        verdict = rules.after(action, bool(info.converged), info.reason)
        if verdict.done:
            result.failure = verdict.message(1)
            break
    result.stage1_steps = rules.controls
    return frame


def run_stage2(plant: Plant, policy: ChunkPolicy, world_model: WorldModel | None, task: TaskSpec,
               frame: Frame, rng: np.random.Generator, result: EpisodeResult,
               selector: ChunkSelector | None = None) -> Frame:
    """Propose K chunks, predict, select, execute H_e actions, re-observe; until the rulebook ends the stage.

    Observations follow the rulebook: one after each executed prefix and after each hold, none inside a
    prefix (those controls carry the true geometry only).

    The controller holds position to reacquire whenever the latest observation is invalid or fewer than
    ``history`` valid frames have been seen; success, the control and recovery budgets and nonconvergence
    come from :class:`~rodforesight.core.rules.Stage2Rules`. ``selector`` defaults to the paper's rule.
    """
    spec = task.stage2
    selector = selector or PaperSelector()
    rules = Stage2Rules(spec)
    history: list[Frame] = [frame] if frame.valid else []
    verdict = None
    if inserted(spec, _true_g(frame)):
        result.stage2_success = True
    while not result.stage2_success:
        if not frame.valid or len(history) < spec.history:
            frame = plant.hold()  # hold position and reacquire
            _record(result, 2, np.zeros(6), frame, None)
            if frame.valid:
                history.append(frame)
            verdict = rules.after(_true_g(frame), frame.valid)
            if verdict.done:
                break
            continue
        if frame.observation is not None and "side" in frame.observation:
            result.snapshots.setdefault("film", []).append(
                {v: np.asarray(frame.observation[v], dtype=np.uint8) for v in ("side", "wrist")})
        chunks = policy.propose(frames_for(policy, history[-spec.history:]), spec.proposals, rng)
        chunks, _ = spec.bounds.clip(chunks)
        index, predicted, spread = 0, None, None
        if world_model is not None and len(chunks) > 1:
            index, predicted, spread = choose_chunk(world_model, selector, frames_for(world_model,
                                                    history[-spec.history:]), chunks, spec.execute)
        start = rules.controls
        prefix = chunks[index, : spec.execute]
        for i, action in enumerate(prefix):
            frame, info = plant.apply(action, observe=rules.observes(False, prefix_end=i == len(prefix) - 1))
            _record(result, 2, action, frame, info)
            verdict = rules.after(_true_g(frame), frame.valid, bool(info.converged), info.reason,
                                  observed=frame.observed)
            if verdict.done:
                break
        result.decisions.append(decision_record(start, index, chunks, predicted, spread, result.steps,
                                                rules.controls - start, spec.execute))
        if verdict.done:
            break
        if frame.valid:
            history.append(frame)
    if verdict is not None:
        result.stage2_success = result.stage2_success or verdict.success
        result.failure = verdict.message(2)
    result.stage2_steps = rules.controls
    return frame


def choose_chunk(world_model: WorldModel, selector: ChunkSelector, history: list[Frame], chunks: np.ndarray,
                 execute: int) -> tuple[int, np.ndarray, np.ndarray | None]:
    """The selector's pick among ``chunks``, the (member-mean) prediction and the member spread.

    A selector that declares ``uses_members = True`` gets every member's prediction ``[M, k, H + 1, 5]``
    from an :class:`~rodforesight.core.policy.EnsembleWorldModel`; others get the mean prediction. A
    selector that does not declare ``uses_members`` breaks the contract: a TypeError that says so.
    """
    wants = getattr(selector, "uses_members", None)
    if not isinstance(wants, bool):
        raise TypeError(f"selector {type(selector).__name__} must declare uses_members = True or False "
                        "(the ChunkSelector contract)")
    spread = None
    if wants and isinstance(world_model, EnsembleWorldModel):
        members = np.asarray(world_model.predict_members(history, chunks), dtype=float)
        predicted, spread = members.mean(axis=0), members.std(axis=0)
        index = selector.select(predicted, chunks, execute, members=members)
    else:
        predicted = np.asarray(world_model.predict(history, chunks), dtype=float)
        index = selector.select(predicted, chunks, execute)
    index = int(index)
    if not 0 <= index < len(chunks):
        raise UserError(f"selector {type(selector).__name__} chose chunk {index} of {len(chunks)}")
    return index, predicted, spread


def decision_record(control: int, index: int, chunks: np.ndarray, predicted: np.ndarray | None,
                    spread: np.ndarray | None, steps: list[StepRecord], executed: int, execute: int) -> dict[str, Any]:
    """One Stage 2 decision for the log: what was proposed, predicted and chosen, and what then happened.

    ``predicted_errors``: per candidate the predicted [radial mm, tilt deg] after ``execute`` actions;
    ``candidate_paths``: per candidate the predicted geometry after each of its first ``execute`` actions;
    ``predicted_path`` / ``actual_path``: the chosen chunk's predicted and true geometry over the actions
    actually executed (``executed`` may be short of ``execute`` when the stage ended inside the chunk).
    """
    rec: dict[str, Any] = {"control": int(control), "chosen": int(index), "executed": int(executed),
                           "chunk_first_actions": np.round(chunks[:, 0], 6).tolist(),
                           "actual_path": [s.true_g for s in steps[len(steps) - executed:]] if executed else []}
    if predicted is not None:
        at = predicted[:, min(execute, predicted.shape[1] - 1)]
        rec["predicted_errors"] = np.round(np.stack([radial_error(at), tilt_error(at)], -1), 6).tolist()
        rec["candidate_paths"] = np.round(predicted[:, 1: execute + 1], 4).tolist()
        rec["predicted_path"] = np.round(predicted[index, 1: executed + 1], 6).tolist()
    if spread is not None:
        rec["member_spread"] = np.round(spread[:, min(execute, spread.shape[1] - 1)], 6).tolist()
    return rec


def run_stage2_from_handoff(plant: Plant, policy: ChunkPolicy, world_model: WorldModel | None, task: TaskSpec,
                            context: dict[str, Any], seed: int, result: EpisodeResult,
                            selector: ChunkSelector | None = None) -> Frame:
    """Stage 2 from the plant's committed state: a fresh semantic history, the decision makers reset with
    the context each may see, one settling hold, then :func:`run_stage2` with the episode's seed."""
    plant.new_semantic_history()
    policy.reset(context_for(policy, context))
    if world_model is not None:
        world_model.reset(context_for(world_model, context))
    frame = plant.hold()
    return run_stage2(plant, policy, world_model, task, frame, np.random.default_rng(seed), result,
                      selector=selector)


def run_episode(plant: Plant, case: InsertionCase, task: TaskSpec, servo: Stage1Controller,
                policy: ChunkPolicy, world_model: WorldModel | None, seed: int,
                lever_mm: float, selector: ChunkSelector | None = None) -> EpisodeResult:
    """Both stages from the case's initial configuration.

    Each decision maker is reset with the context it may see: privileged ones get the case too.
    """
    import time

    t0 = time.perf_counter()
    result = EpisodeResult(case.id, case.material)
    frame = plant.reset(case, seed)
    context = {"task": task, "lever_mm": lever_mm, "diameter_mm": case.diameter_mm, "case": case}
    servo.reset(context_for(servo, context))
    frame = run_stage1(plant, servo, task, frame, result)
    if result.stage1_success:
        result.snapshots["handoff"] = frame.observation
        frame = run_stage2_from_handoff(plant, policy, world_model, task, context, seed, result, selector)
    result.final_g = [float(v) for v in frame.info["geometry"].g]
    result.snapshots["end"] = frame.observation
    result.wall_s = time.perf_counter() - t0
    return result


def run_full_task(plant: Plant, case: InsertionCase, task: TaskSpec, policy: ChunkPolicy, seed: int,
                  lever_mm: float) -> EpisodeResult:
    """The one-stage episode: ``policy`` from the case's initial configuration all the way in.

    No Stage 1 runs and nothing is handed off: the plant switches to its Stage 2 rules (the config's
    ``task.stage2``: one-stage action box, control budget, success rule) on the initial state at once,
    so the recording starts with the first control. ``stage1_success`` is set (there is no Stage 1 to
    fail), so ``result.success`` means the rod went in."""
    import time

    t0 = time.perf_counter()
    result = EpisodeResult(case.id, case.material)
    plant.reset(case, seed)
    context = {"task": task, "lever_mm": lever_mm, "diameter_mm": case.diameter_mm, "case": case}
    result.stage1_success = True
    frame = run_stage2_from_handoff(plant, policy, None, task, context, seed, result)
    result.final_g = [float(v) for v in frame.info["geometry"].g]
    result.wall_s = time.perf_counter() - t0
    return result
