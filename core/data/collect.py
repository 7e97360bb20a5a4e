"""Demonstration data: expert Stage 2 insertions from Stage 1 hand-offs, processed into policy samples.

Each trajectory runs the full pipeline (Stage 1 servo on perception, then the geometry expert) on a
generated training case: 3 materials × 3 grasp locations × the 4 × 2 × 4 hole grid, cycled, with
initial poses drawn from the in-distribution ranges. At every Stage 2 decision point (every
``execute`` controls) one sample is cut: the two most recent valid semantic frame pairs (side +
wrist; observed where the controller observes, after each executed prefix and each hold), the next
``horizon`` executed actions (padded with zero motion past the end, marked invalid),
the true geometry and the geometry after each of those actions. Phases: ``transition`` while the
tip is outside the hole, ``insertion`` inside it, ``terminal`` once the horizon runs past the end.
The split holds out whole hole-position cells.

DART-style noise injection (``rodforesight collect --noise``): Stage 2 runs the ``noisy-expert``, so the
physics executes perturbed chunks and the rod visits off-nominal and contact states, while each sample's
action label is the clean expert chunk planned at that state (the policy's ``label_chunks``). Each
trajectory's record counts its samples from contact states and from off-nominal states.

Diameter study (``collect --diameters 2,4,6``): each trajectory's rod diameter comes from the list by a
Latin square over the case cycle, ``diameters[(material + grasp + hole cell + sweep) % len(diameters)]``
(material 0..2, grasp 0..2, cell 0..31 as cycled above, ``sweep`` = completed passes over the 288
combinations), so diameters are balanced and not confounded with material, grasp or hole cell; the pose
draw is the same as without the flag. Such a case's id is ``demo-NNNNN-<d>mm`` and its ``extras`` hold the
list; the attempts log and each trajectory's record (``info["diameter_mm"]``) carry its diameter.
Without the flag every case is 4 mm and everything is exactly as before the flag existed.

Full task (``collect --full-task``, the one-stage baselines' data): the configured Stage 2 policy is a
full-task one (``full_task = True``, e.g. ``full-task-expert``): it runs from the case's initial pose as
the only stage (:func:`run_full_task`: no Stage 1, no hand-off), logged from its first control, with the
config's ``task.stage2`` as the one-stage spec (action box, control budget). Samples are cut along the
whole trajectory the same way; far-from-hole samples carry the store's phase ``transition`` (the tip is
outside the hole), and the record lists which samples the expert made in its ``approach`` mode
(``info["approach_steps"]``, the samples' ``step`` values; the store has no ``approach`` phase code).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rodforesight.core.cases import CaseSetSpec, InsertionCase, draw_initial
from rodforesight.core.config import RunConfig, build
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.materials import TRAINING_MATERIALS
from rodforesight.core.policy import Frame, is_full_task, policy_frames
from rodforesight.core.rollout.components import components
from rodforesight.core.rollout.runner import run_episode, run_full_task


@dataclass(frozen=True)
class CollectJob:
    """One demonstration attempt: a generated case and the resolved config."""

    index: int
    case: dict
    config: dict
    val_cells: tuple[int, ...]


def val_cells(spec: CaseSetSpec, seed: int, count: int = 3) -> tuple[int, ...]:
    """Hole-grid cells held out for validation (seeded, disjoint from training cells)."""
    rng = np.random.default_rng(seed + 7)
    return tuple(sorted(int(c) for c in rng.choice(len(spec.grid), size=count, replace=False)))


def demo_case(index: int, spec: CaseSetSpec, seed: int,
              diameters: Sequence[float] | None = None) -> InsertionCase:
    """The ``index``-th training case: material, grasp and hole cell cycle; the pose is seeded.

    ``diameters`` (the diameter study): the rod diameter by the Latin square of the module docstring;
    ``None``: 4 mm, the case exactly as it has always been."""
    grid = spec.grid
    material = TRAINING_MATERIALS[index % 3]
    grasp = (index // 3) % 3
    cell = (index // 9) % len(grid)
    rng = np.random.default_rng([seed, index])
    case_id, diameter, extras = f"demo-{index:05d}", 4.0, {"hole_cell": cell}
    if diameters:
        diameter = diameter_of(index, len(grid), diameters)
        case_id = f"{case_id}-{diameter:g}mm"
        extras["diameters"] = [float(d) for d in diameters]
    return InsertionCase(case_id, material, diameter, grasp, tuple(grid[cell]),
                         draw_initial(rng, spec.in_distribution), seed=seed * 10007 + index,
                         extras=extras)


def diameter_of(index: int, cells: int, diameters: Sequence[float]) -> float:
    """The ``index``-th trajectory's diameter: ``diameters[(material + grasp + cell + sweep) % n]`` over the
    case cycle of :func:`demo_case` (``cells`` hole cells), so no factor of the cycle fixes the diameter."""
    if not diameters:
        raise UserError("diameters must name at least one diameter")
    combos = 9 * cells
    k = index % 3 + (index // 3) % 3 + (index // 9) % cells + index // combos
    return float(diameters[k % len(diameters)])


class RecordingPlant:
    """Wraps a plant and keeps every frame of Stage 2 with the action that led to it."""

    def __init__(self, plant: Any) -> None:
        self.plant = plant
        self.stage = 1
        self.log: list[tuple[np.ndarray | None, Frame]] = []  # (action or None for a hold, frame after)
        self.contact_n: list[float] = []  # contact force magnitude after each logged control

    def reset(self, case: InsertionCase, seed: int) -> Frame:
        """Start a new episode and forget the log."""
        self.stage, self.log, self.contact_n = 1, [], []
        return self.plant.reset(case, seed)

    def apply(self, action: np.ndarray, observe: bool | None = None):
        """Apply and, in Stage 2, log the action with the frame it led to (unobserved inside a prefix)."""
        frame, info = self.plant.apply(action, observe=observe)
        if self.stage == 2:
            self.log.append((np.asarray(action, dtype=float).copy(), frame))
            self.contact_n.append(float(np.linalg.norm(info.contact_force_n)))
        return frame, info

    def hold(self) -> Frame:
        """Hold and, in Stage 2, log the frame (no action)."""
        frame, info = self.plant.apply(np.zeros(6), observe=True)
        if self.stage == 2:
            self.log.append((None, frame))
            self.contact_n.append(float(np.linalg.norm(info.contact_force_n)))
        return frame

    def new_semantic_history(self) -> None:
        """Stage 2 begins: logging starts."""
        self.plant.new_semantic_history()
        self.stage = 2


def samples_from_log(log: list[tuple[np.ndarray | None, Frame]], history: int, horizon: int,
                     execute: int, stride: int = 1,
                     labels: list[np.ndarray] | None = None) -> dict[str, np.ndarray] | None:
    """Cut policy samples at the decision points of a Stage 2 log (see module docstring).

    ``labels``: one clean chunk per decision (DART); the executed actions label the samples otherwise.
    """
    moves = [i for i, (a, _) in enumerate(log) if a is not None]
    if not moves:
        return None
    actions = np.array([log[i][0] for i in moves])
    after = np.array([log[i][1].info["geometry"].g for i in moves])
    out: dict[str, list] = {k: [] for k in ("frames", "actions", "action_valid", "g", "future_g", "phase", "step")}
    for j in range(0, len(moves), execute):
        before = [f for _, f in log[: moves[j]] if f.valid]
        if len(before) < history:
            continue
        src = log[moves[j] - 1][1].info["geometry"].g
        chunk = np.zeros((horizon, 6))
        valid = np.zeros(horizon, np.uint8)
        fut = np.full((horizon, 5), np.nan)
        n = min(horizon, len(moves) - j)
        chunk[:n], valid[:n], fut[:n] = actions[j: j + n], 1, after[j: j + n]
        fut[n:] = after[-1]
        if labels is not None:
            chunk, valid = np.asarray(labels[j // execute], dtype=float)[:horizon], np.ones(horizon, np.uint8)
        phase = 2 if n < horizon else (0 if src[2] < 0 else 1)
        out["frames"].append(np.stack([policy_frames(f.observation, stride) for f in before[-history:]]))
        out["actions"].append(chunk)
        out["action_valid"].append(valid)
        out["g"].append(src)
        out["future_g"].append(fut)
        out["phase"].append(phase)
        out["step"].append(j)
        out.setdefault("source", []).append(moves[j] - 1)
    if not out["g"]:
        return None
    return {k: np.asarray(v) for k, v in out.items()}


@dataclass
class Demonstration:
    """One recorded demonstration: the episode result, the recording plant (Stage 2 log, contact forces),
    the components it ran with and, if it succeeded, its samples (``source``: each sample's log index)."""

    result: Any
    plant: RecordingPlant
    parts: dict[str, Any]
    samples: dict[str, Any] | None
    failure: str | None


def record_demo(job: CollectJob, controller: bool = False) -> Demonstration:
    """Run one demonstration episode and cut its samples; deterministic in the job (a replay of the same
    job visits the same committed states, which matched branches rely on).

    ``controller``: the configured Stage 2 runs as a predictive controller (with its world model and
    selector) and the samples of an episode it fails are kept too: the states a controller reaches,
    for training where it is used."""
    cfg = build(RunConfig, job.config)
    case = InsertionCase.from_dict(job.case, materials=cfg.task.material_names())
    c = components(cfg, case.diameter_mm)
    task = c["task"]
    plant = RecordingPlant(c["plant"])
    lever = task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)
    if is_full_task(c["stage2"]):
        result = run_full_task(plant, case, task, c["stage2"], seed=case.seed, lever_mm=lever)
    else:
        result = run_episode(plant, case, task, c["stage1"], c["stage2"], c["world_model"] if controller else None,
                             seed=case.seed, lever_mm=lever, selector=c["selector"])
    if not result.success and not (controller and plant.log):
        return Demonstration(result, plant, c, None, result.failure)
    s2 = task.stage2
    labels = getattr(c["stage2"], "label_chunks", None)
    samples = samples_from_log(plant.log, s2.history, s2.horizon, s2.execute, cfg.perception.stride, labels)
    if samples is None:
        return Demonstration(result, plant, c, None, "no decision point with two valid frames")
    cell = case.extras.get("hole_cell")
    samples.update(split="val" if cell in job.val_cells else "train", case_id=case.id, traj_index=job.index)
    return Demonstration(result, plant, c, samples, None)


def collect_job(job: CollectJob) -> dict[str, Any]:
    """Run one demonstration; the samples if the expert succeeded, else the failure reason."""
    demo = record_demo(job)
    result, case = demo.result, InsertionCase.from_dict(job.case, materials=demo.parts["task"].material_names())
    base = {"index": job.index, "case_id": case.id, "success": result.success, "failure": result.failure,
            "stage1_steps": result.stage1_steps, "stage2_steps": result.stage2_steps}
    full = is_full_task(demo.parts["stage2"])
    study = "diameters" in case.extras
    if study or full:  # the default attempt record stays as it always was
        base["diameter_mm"] = case.diameter_mm
    if full:
        base["full_task"] = True
    if demo.samples is None:
        return {**base, "success": False, "failure": demo.failure} if result.success else base
    samples = demo.samples
    task, plant = demo.parts["task"], demo.plant
    source = samples.pop("source")
    contact = int(sum(plant.contact_n[i] > 0 for i in source))
    off = int(sum(off_nominal(task, g, plant.contact_n[i]) for g, i in zip(samples["g"], source, strict=True)))
    info = {"material": case.material, "grasp": case.grasp, "hole_cell": case.extras.get("hole_cell"),
            "initial": list(case.initial), "handoff_g": result.handoff_true_g,
            "contact_samples": contact, "off_nominal_samples": off}
    if study or full:  # keys only these sets have: a default trajectory's record (and hash) is unchanged
        info["diameter_mm"] = case.diameter_mm
    if full:
        policy = demo.parts["stage2"]
        approach = [int(st) for g, st in zip(samples["g"], samples["step"], strict=True)
                    if getattr(policy, "mode", lambda _: None)(g) == "approach"]
        del info["handoff_g"]
        info.update(full_task=True, controls=result.stage2_steps, approach_samples=len(approach),
                    approach_steps=approach, final_g=result.final_g)
    samples["info"] = info
    return {**base, "samples": samples}


def off_nominal(task: Any, g: np.ndarray, contact_n: float) -> bool:
    """A state the clean expert does not visit: rod in contact, or off the hole axis beyond the clearance
    (radial) or the Stage 2 tilt tolerance."""
    return bool(contact_n > 0 or radial_error(g) > task.hole.clearance_mm
                or tilt_error(g) > task.stage2.success_tilt_deg)
