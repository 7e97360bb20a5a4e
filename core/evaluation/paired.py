"""Paired Stage 2 comparisons: one Stage 1 hand-off per case, every Stage 2 variant from that same state.

Stage 1 runs once per case; its committed physical state (configuration, motion, internal and contact
histories) is kept and each Stage 2 variant starts from a copy of it with a fresh semantic history and
the same sensing and diffusion seeds. Differences between variants are then differences of the Stage 2
controllers alone, which is what a paired test (McNemar) needs. Every failure stays in the denominator.

One-stage (direct) variants, whose policy declares ``full_task = True``, start from the case's initial
pose instead, under the one-stage task (:data:`~rodforesight.core.task.ONE_STAGE_TASK`), with the same
sensing and diffusion seeds; their success is the overall success, whatever Stage 1 did on that case.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.cases import InsertionCase
from rodforesight.core.config import Component, RunConfig, apply_override, build, write_run_manifest
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.statistics import mcnemar
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.inputs import digest, inputs_hash
from rodforesight.core.policy import context_for, is_full_task
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import ComponentRef, check_components, components, create
from rodforesight.core.rollout.executors import is_failure, make_executor
from rodforesight.core.rollout.runner import EpisodeResult, run_full_task, run_stage1, run_stage2_from_handoff
from rodforesight.core.specs import parse_component
from rodforesight.core.task import ONE_STAGE_TASK
from rodforesight.core.weights import controller_weights


@dataclass(frozen=True)
class Stage2Variant:
    """A named Stage 2 controller: policy component and world-model component (plain data)."""

    name: str
    stage2: dict
    world_model: dict = field(default_factory=lambda: {"type": "none", "options": {}})
    selector: dict | None = None  # None: the configuration's selector

    def __post_init__(self) -> None:
        if not self.name:
            raise UserError("a Stage 2 variant needs a name")
        for slot in ("stage2", "world_model", "selector"):
            comp = getattr(self, slot)
            if comp is None and slot == "selector":
                continue
            if not isinstance(comp, dict) or not isinstance(comp.get("type"), str):
                raise UserError(f"variant {self.name!r}: {slot} must be a table with a 'type', got {comp!r}")


@dataclass(frozen=True)
class PairedJob:
    """One case: Stage 1 once, then every variant's Stage 2 from the same hand-off."""

    case: dict
    config: dict
    variants: tuple[Stage2Variant, ...]
    degrade: tuple[float, float] = (0.0, 0.0)  # hand-off moved to this radial offset (mm) and tilt (°)
    stage1: bool = True  # False: only one-stage variants run, the stored row holds Stage 1


def is_one_stage(variant: Stage2Variant, registry: Any = None) -> bool:
    """Whether a variant is a one-stage (direct) controller: its registered policy class declares
    ``full_task = True``. Such a variant takes no world model (there is no hand-off to predict from)."""
    cls = (registry or get_registry()).load("policies", variant.stage2["type"])
    one = is_full_task(cls)
    if one and variant.world_model.get("type", "none") != "none":
        raise UserError(f"variant {variant.name!r}: the one-stage policy {variant.stage2['type']!r} runs without "
                         f"a world model, got world_model {variant.world_model['type']!r}")
    return one


def one_stage_config(cfg: RunConfig) -> RunConfig:
    """``cfg`` under the one-stage task (:data:`~rodforesight.core.task.ONE_STAGE_TASK`: the direct
    baselines' action box and control budget), everything else unchanged."""
    data = cfg.to_dict()
    for assignment in ONE_STAGE_TASK:
        apply_override(data, assignment)
    return build(RunConfig, data)


def overall_success(row: dict[str, Any], variant: str) -> bool:
    """A case's overall success for a variant: a one-stage outcome counts alone; a staged one needs the
    Stage 1 hand-off too (a Stage 1 miss fails every staged variant)."""
    o = row.get("variants", {}).get(variant)
    if o is None:
        return False
    return bool(o.get("success") and (o.get("one_stage") or row.get("stage1_success")))


def degrade_handoff(plant: Any, frame: Any, radial_mm: float, tilt_deg: float, rng: np.random.Generator,
                    tries: int = 12) -> Any:
    """Move the rod from its hand-off to ``radial_mm`` off the hole axis and ``tilt_deg`` of tilt, each in a
    seeded random direction, with Stage 1-bounded motions (closed on the true geometry: this is the
    evaluation harness, not a controller), then settle one control. A harder but still legal hand-off:
    the Stage 1 tolerances are 1.5 mm and 3°."""
    a, b = rng.uniform(0.0, 2.0 * np.pi, 2)
    want = np.array([radial_mm * np.cos(a), radial_mm * np.sin(a), tilt_deg * np.cos(b), tilt_deg * np.sin(b)])
    for _ in range(tries):
        geom = frame.info["geometry"]
        g = np.asarray(geom.g, dtype=float)
        err = want - g[[0, 1, 3, 4]]
        if np.all(np.abs(err) < [0.02, 0.02, 0.02, 0.02]):
            break
        d_rot = np.clip(np.array([err[2], 0.0, err[3]]), -1.0, 1.0)
        tip = np.array([g[0], g[2], g[1]])
        lever = tip - np.asarray(geom.gripper_position, dtype=float)
        d_tip = np.array([err[0], 0.0, err[1]])
        d_pos = d_tip - np.cross(np.radians(d_rot), lever)
        d_pos = d_pos * min(1.0, 1.0 / max(1e-12, float(np.max(np.abs(d_pos)))))
        frame, info = plant.apply(np.concatenate([d_pos, d_rot]))
        if not info.converged:
            break
    return plant.hold()


def executed_prediction_errors(decisions: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per decision with a prediction: the chosen chunk's predicted vs true geometry after its executed
    actions, as radial (mm) and tilt (°) error of the prediction (the executed-branch diagnostic)."""
    radial, tilt, steps = [], [], []
    for d in decisions:
        if not d.get("predicted_path") or not d.get("actual_path"):
            continue
        diff = np.asarray(d["predicted_path"][-1], dtype=float) - np.asarray(d["actual_path"][-1], dtype=float)
        radial.append(round(float(np.hypot(diff[0], diff[1])), 6))
        tilt.append(round(float(np.hypot(diff[3], diff[4])), 6))
        steps.append(int(d["executed"]))
    return {"radial_mm": radial, "tilt_deg": tilt, "executed": steps}


def _stage2_outcome(result: EpisodeResult, wall_s: float) -> dict[str, Any]:
    steps = [s for s in result.steps if s.stage == 2]
    g = result.final_g
    chosen = [d["chosen"] for d in result.decisions]
    return {
        "decisions": len(chosen),
        "chosen_first_share": round(float(np.mean([c == 0 for c in chosen])), 4) if chosen else None,
        "prediction_errors": executed_prediction_errors(result.decisions),
        "success": bool(result.stage2_success),
        "failure": result.failure,
        "controls": result.stage2_steps,
        "final_g": g,
        "final_radial_mm": None if g is None else float(radial_error(g)),
        "final_tilt_deg": None if g is None else float(tilt_error(g)),
        "nonconverged_steps": int(sum(not s.converged for s in steps)),
        "steps": len(steps),
        "contact_steps": int(sum(s.contact_force_n > 0 for s in steps)),
        "wall_s": round(wall_s, 3),
    }


def _build(kind: str, comp: dict, registry: Any, slot: str) -> Any:
    c = build(Component, comp, slot)
    if c.type == "none":
        return None
    return create(kind, c, slot, registry)


def variant_components(variants: Sequence[Stage2Variant]) -> list[ComponentRef]:
    """The components a paired job builds for ``variants``: each one's policy, world model and selector."""
    out: list[ComponentRef] = []
    for v in variants:
        out.append(("policies", v.stage2, "stage2"))
        out.append(("world_models", v.world_model, "world_model"))
        if v.selector is not None:
            out.append(("selectors", v.selector, "selector"))
    return out


def check_paired(cfg: RunConfig, variants: Sequence[Stage2Variant], diameter_mm: float | None = None) -> None:
    """Build, once and here, everything the jobs of a paired run build (:func:`check_components`): the
    configuration's parts, the one-stage task's parts when a variant is one-stage, every variant's own
    components. A part that cannot be built stops the run before any case starts."""
    check_components(cfg, diameter_mm, variant_components(variants))
    if any(is_one_stage(v) for v in variants):
        check_components(one_stage_config(cfg), diameter_mm)


def paired_job(job: PairedJob) -> dict[str, Any]:
    """Executor entry point: Stage 1 once, then each staged variant's Stage 2 from the committed hand-off;
    each one-stage variant from the case's initial pose (whatever Stage 1 did)."""
    cfg = build(RunConfig, job.config)
    case = InsertionCase.from_dict(job.case, materials=cfg.task.material_names())
    registry = get_registry()
    direct = [v for v in job.variants if is_one_stage(v, registry)]
    staged = [v for v in job.variants if v not in direct]
    parts = components(cfg, case.diameter_mm)
    task, plant, servo = parts["task"], parts["plant"], parts["stage1"]
    seed = cfg.seed * 100003 + case.seed
    lever = task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)
    context = {"task": task, "lever_mm": lever, "diameter_mm": case.diameter_mm, "case": case}
    out: dict[str, Any] = {"case_id": case.id, "material": case.material, "variants": {}}
    if direct:
        one = components(one_stage_config(cfg), case.diameter_mm)
        for variant in direct:
            t1 = time.perf_counter()
            policy = _build("policies", variant.stage2, registry, "stage2")
            result = run_full_task(one["plant"], case, one["task"], policy, seed, lever)
            out["variants"][variant.name] = {**_stage2_outcome(result, time.perf_counter() - t1), "one_stage": True}
    if not job.stage1:
        return out
    t0 = time.perf_counter()
    stage1 = EpisodeResult(case.id, case.material)
    frame = plant.reset(case, seed)
    servo.reset(context_for(servo, context))
    frame = run_stage1(plant, servo, task, frame, stage1)
    out.update({
        "stage1_success": bool(stage1.stage1_success),
        "stage1_steps": stage1.stage1_steps,
        "stage1_failure": stage1.failure,
        "handoff_true_g": stage1.handoff_true_g,
        "handoff_radial_mm": stage1.handoff_radial_mm,
        "handoff_tilt_deg": stage1.handoff_tilt_deg,
        "stage1_wall_s": round(time.perf_counter() - t0, 3),
    })
    if not stage1.stage1_success or not staged:
        return out
    if any(job.degrade):
        frame = degrade_handoff(plant, frame, *job.degrade, np.random.default_rng([seed, 7]))
        out["degraded_true_g"] = [float(v) for v in frame.info["geometry"].g]
    handoff = plant.env.state.copy()
    for variant in staged:
        t1 = time.perf_counter()
        policy = _build("policies", variant.stage2, registry, "stage2")
        world_model = _build("world_models", variant.world_model, registry, "world_model")
        selector = parts["selector"] if variant.selector is None else _build("selectors", variant.selector,
                                                                            registry, "selector")
        result = EpisodeResult(case.id, case.material, stage1_success=True)
        plant.env.state = handoff.copy()
        frame = run_stage2_from_handoff(plant, policy, world_model, task, context, seed, result, selector)
        result.final_g = [float(v) for v in frame.info["geometry"].g]
        out["variants"][variant.name] = _stage2_outcome(result, time.perf_counter() - t1)
    return out


def success_table(rows: list[dict[str, Any]], variants: list[str]) -> dict[str, dict[str, Any]]:
    """Per variant: Stage 2 successes over the hand-offs (a one-stage variant: over all cases, from the
    initial poses), overall over all cases, solver failure rate."""
    n = len(rows)
    handed = [r for r in rows if r["stage1_success"]]
    out = {}
    for v in variants:
        direct = any(r["variants"].get(v, {}).get("one_stage") for r in rows)
        starts = rows if direct else handed  # a one-stage controller starts on every case
        outcomes = [r["variants"][v] for r in starts if v in r["variants"]]
        steps = sum(o["steps"] for o in outcomes)
        out[v] = {
            "one_stage": direct,
            "handoffs": len(starts),
            "stage2_success": sum(o["success"] for o in outcomes),
            "stage2_rate": sum(o["success"] for o in outcomes) / len(starts) if starts else 0.0,
            "overall_rate": sum(o["success"] for o in outcomes) / n if n else 0.0,
            "solver_failure_rate": sum(o["nonconverged_steps"] for o in outcomes) / steps if steps else 0.0,
            "nonconvergence_endings": sum((o["failure"] or "").startswith("stage2: solver") for o in outcomes),
            "contact_step_share": sum(o["contact_steps"] for o in outcomes) / steps if steps else 0.0,
            "failures": _reasons(outcomes),
        }
    return out


def _reasons(outcomes: list[dict[str, Any]]) -> dict[str, int]:
    reasons: dict[str, int] = {}
    for o in outcomes:
        if o["failure"]:
            key = o["failure"].split(" (")[0]
            reasons[key] = reasons.get(key, 0) + 1
    return reasons


def parse_variant(spec: str) -> Stage2Variant:
    """A variant from ``[LABEL=]POLICY[:k=v,...][+WORLD_MODEL[:k=v,...]][@SELECTOR[:k=v,...]]``.

    E.g. ``gru=diffusion+gru``, ``noisy-expert:noise=0.3``, ``ens=diffusion+gru-ensemble@disagreement:kappa=1``;
    the label defaults to the spec itself; without ``@`` the configuration's selector is used.
    """
    text = spec.strip()
    label, sep, rest = text.partition("=")
    if not sep or ":" in label or "+" in label or "@" in label:
        label, rest = "", text
    body, at, sel = rest.partition("@")
    where = f"variant {spec!r}"
    selector = None
    if at:
        if not sel.partition(":")[0].strip():
            raise UserError(f"{where}: '@' must be followed by a selector name")
        selector = parse_component(sel, where)
    policy, _, wm = body.partition("+")
    if not policy.partition(":")[0].strip():
        raise UserError(f"{where} names no Stage 2 policy; expected [LABEL=]POLICY[:k=v,...][+WORLD_MODEL]")
    return Stage2Variant(label.strip() or rest.strip(), parse_component(policy, where),
                         parse_component(wm, where, default="none"), selector)


#: The configured Stage 2 slots enter a hand-off's key at these fixed values: every variant names its own
#: Stage 2, so the configured one changes no hand-off (and no stored outcome).
STAGE1_KEY_SLOTS = {"stage2": {"type": "expert", "options": {}}, "world_model": {"type": "none", "options": {}}}


def configured_variant(cfg: RunConfig) -> Stage2Variant:
    """The configuration's own Stage 2 controller as a variant (policy, world model; the configured selector),
    named ``POLICY`` or ``POLICY+WORLD_MODEL``."""
    name = cfg.stage2.type + ("" if cfg.world_model.type == "none" else f"+{cfg.world_model.type}")
    return Stage2Variant(name, {"type": cfg.stage2.type, "options": dict(cfg.stage2.options)},
                         {"type": cfg.world_model.type, "options": dict(cfg.world_model.options)})


def default_variants(cfg: RunConfig) -> list[Stage2Variant]:
    """What ``paired`` compares when no variant is named: the configured controller (by default the shipped
    system), the ``straight`` reference and the privileged ``expert``."""
    out = [configured_variant(cfg)]
    for spec in ("straight", "expert"):
        if spec not in [v.name for v in out]:
            out.append(parse_variant(spec))
    return out


def _inputs_hash(case: InsertionCase, cfg: RunConfig, degrade: tuple[float, float] = (0.0, 0.0)) -> str:
    """What Stage 1 and the hand-off of a case depend on: the case, the physics config (with the Stage 2
    slots at :data:`STAGE1_KEY_SLOTS`) and the degradation."""
    return inputs_hash(case.to_dict(), {**cfg.to_dict(), **STAGE1_KEY_SLOTS}, spaced=True,
                       degrade=list(degrade) if any(degrade) else None)


def _variant_hash(stage1: str, variant: Stage2Variant) -> str:
    """What one variant's Stage 2 outcome depends on: the hand-off's inputs, the variant and the content of
    the weight files its policy and world model load (new weights at the same path run again)."""
    v = {k: x for k, x in asdict(variant).items() if not (k == "selector" and x is None)}
    doc = {"stage1": stage1, "variant": v}
    weights = controller_weights(get_registry(), variant.stage2, variant.world_model)
    if weights:  # a controller without weight files keeps the key it always had
        doc["weights"] = weights
    return digest(doc, spaced=True)




def _reusable(path: Path, inputs: str, variants: Sequence[Stage2Variant]) -> tuple[dict | None, list[str]]:
    """A case file's row if its Stage 1 inputs match, and the variants whose outcomes it already holds."""
    if not path.exists():
        return None, []
    try:
        row = json.loads(path.read_text())
    except ValueError:
        return None, []
    if row.get("inputs") != inputs:
        return None, []
    held = row.get("variant_inputs", {})
    done = [v.name for v in variants if v.name in row.get("variants", {}) and
            held.get(v.name) == _variant_hash(inputs, v)]
    return row, done


def run_paired(cases: Sequence[InsertionCase], cfg: RunConfig, variants: Sequence[Stage2Variant], folder: Path,
               desc: str = "paired", progress: bool = True,
               degrade: tuple[float, float] = (0.0, 0.0)) -> list[dict[str, Any]]:
    """Every case's Stage 1 once and each variant's Stage 2 from its hand-off, one JSON per case in ``folder``.

    Re-running resumes per case and per variant: a case file made from the same case and configuration
    keeps the outcomes of the variants it already holds (each checked by its own inputs hash), and only
    the missing variants run, from the same (deterministic, re-run and compared) hand-off; a file made
    from other inputs is run again. ``degrade`` = (radial mm, tilt °) moves every hand-off there first
    (:func:`degrade_handoff`), the same for every variant. Before the first case is dispatched, every part the
    jobs build is built once here (:func:`check_paired`), so a weight file that cannot load starts no case.
    """
    if not cases:
        raise UserError("a paired run needs at least one case")
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise UserError(f"variant labels must be unique, got {names}")
    folder.mkdir(parents=True, exist_ok=True)
    direct = {v.name for v in variants if is_one_stage(v)}
    rows: dict[str, dict] = {}
    todo: list[tuple[InsertionCase, dict | None, tuple[Stage2Variant, ...]]] = []
    for c in cases:
        inputs = _inputs_hash(c, cfg, degrade)
        row, done = _reusable(folder / f"{c.id}.json", inputs, variants)
        missing = tuple(v for v in variants if v.name not in done
                        and (row is None or row["stage1_success"] or v.name in direct))
        if row is not None and not missing:
            rows[c.id] = row
        else:
            todo.append((c, row, missing))
    jobs = [PairedJob(c.to_dict(), cfg.to_dict(), missing, tuple(degrade),
                      stage1=old is None or any(v.name not in direct for v in missing))
            for c, old, missing in todo]
    if todo:
        check_paired(cfg, [v for v in variants if any(v in m for _, _, m in todo)], todo[0][0].diameter_mm)
    with make_executor(cfg.executor) as ex:
        for i, res in ex.imap_unordered(paired_job, jobs, desc=desc, progress=progress):
            case, old, missing = todo[i]
            if is_failure(res):
                raise RuntimeError(f"case {case.id} failed: {res.describe()}")
            inputs = _inputs_hash(case, cfg, degrade)
            if old is not None:
                if "handoff_true_g" in res and old.get("handoff_true_g") != res.get("handoff_true_g"):
                    raise RuntimeError(f"case {case.id}: Stage 1 did not reproduce the stored hand-off; "
                                       f"delete {folder / (case.id + '.json')} to run it afresh")
                res = {**old, "variants": {**old["variants"], **res["variants"]}}
            res["inputs"] = inputs
            res["variant_inputs"] = {**res.get("variant_inputs", {}),
                                     **{v.name: _variant_hash(inputs, v) for v in missing}}
            tmp = folder / f".{case.id}.json.tmp"
            tmp.write_text(json.dumps(res, indent=1) + "\n")
            tmp.replace(folder / f"{case.id}.json")
            rows[case.id] = res
    return [rows[c.id] for c in cases]


def paired_report(rows: list[dict[str, Any]], names: list[str]) -> dict[str, Any]:
    """Rates per variant and the exact McNemar test of every pair on the shared hand-offs.

    Overall success counts every case (a Stage 1 miss is a failure of every staged variant)."""
    table = success_table(rows, names)
    outcome = {v: [overall_success(r, v) for r in rows] for v in names}
    tests = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            m = mcnemar(outcome[a], outcome[b])
            tests[f"{a} vs {b}"] = {"a_only": m.a_only, "b_only": m.b_only, "p_value": m.p_value}
    handed = sum(r["stage1_success"] for r in rows)
    return {"cases": len(rows), "stage1_success": handed, "variants": table, "mcnemar": tests,
            "outcomes": {r["case_id"]: {v: outcome[v][k] for v in names} for k, r in enumerate(rows)}}


def paired_study(cases: Sequence[InsertionCase], cfg: RunConfig, variants: Sequence[Stage2Variant], out: Path, *,
                 command: str = "paired", progress: bool = True,
                 degrade: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """A whole paired run into ``out``: the run manifest, the per-case outcomes (``out/cases``, resumable,
    :func:`run_paired`) and the report (``report.json``, ``report.md``); returns the report."""
    write_run_manifest(out, cfg, command, cases=[c.id for c in cases], variants=[v.name for v in variants])
    rows = run_paired(cases, cfg, variants, out / "cases", progress=progress, degrade=degrade)
    report = paired_report(rows, [v.name for v in variants])
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "report.md").write_text(paired_markdown(report))
    return report


def paired_markdown(report: dict[str, Any]) -> str:
    """The rates table and the McNemar table."""
    n, s1 = report["cases"], report["stage1_success"]
    lines = [f"Stage 1 hand-offs: {s1}/{n}; every variant's Stage 2 starts from the same committed hand-off.", "",
             "| Stage 2 | Stage 2 success | overall | solver failures | contact steps | failure reasons |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, v in report["variants"].items():
        reasons = ", ".join(f"{k}: {c}" for k, c in sorted(v["failures"].items())) or "–"
        lines.append(f"| {name} | {v['stage2_success']}/{v['handoffs']} ({100 * v['stage2_rate']:.1f} %) | "
                     f"{100 * v['overall_rate']:.1f} % | {100 * v['solver_failure_rate']:.2f} % | "
                     f"{100 * v['contact_step_share']:.1f} % | {reasons} |")
    lines += ["", "| pair | only the first | only the second | exact McNemar p |", "| --- | --- | --- | --- |"]
    for pair, m in report["mcnemar"].items():
        lines.append(f"| {pair} | {m['a_only']} | {m['b_only']} | {m['p_value']:.4g} |")
    return "\n".join(lines) + "\n"
