"""``rodforesight reproduce``: the paper's results table on our simulator, one resumable row at a time.

Each row is a paired run (:mod:`rodforesight.core.evaluation.paired`) of fixed controllers on a fixed case
set: Stage 1 once per case, every staged controller from the same committed hand-off with the same seeds,
the trivial Stage 2 reference (``straight``) and the privileged expert always beside the learned ones.
The rows, their controllers and the paper's numbers are declared here, before anything runs; nothing is
chosen from the outcomes. The report puts ours beside the paper's, with exact McNemar p-values between
controllers on the same cases, per-material rates, failure reasons and a plot.

The one-stage (direct) baselines, the diffusion policy and the Transformer behaviour cloning trained on the
full-task demonstrations, start from each case's initial pose with the same seeds; their success is the
overall success. Controllers that need parts this project does not hold (weights of a profile that was not
trained, a plugin that is not installed) are reported as not run, with the reason, never as numbers.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rodforesight.core.cases import InsertionCase, load_cases
from rodforesight.core.config import RunConfig, apply_override, build, versions
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.paired import (
    Stage2Variant,
    overall_success,
    paired_markdown,
    paired_report,
    run_paired,
    variant_components,
)
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import check_components

# The learned controllers: the diffusion policy alone, with the GRU world model, with the GRU replicas
# and the disagreement selector, with the GRU and the margin selector (leave the first proposal only for
# a predicted gain beyond the model's error), with the Transformer world-model plugin when it is
# installed, with the rigid-lever kinematics (the default world model: rigid-rod kinematics from the
# perception estimate), and with the anchored world model (a learned residual on that kinematics).
LEARNED = ("no-wm", "gru", "gru-ensemble", "gru-margin", "transformer", "rigid-lever", "anchored")
REFERENCES = ("straight", "expert")
# The paper's direct baselines: one policy from the initial pose all the way in (full-task demonstrations).
ONE_STAGE = ("one-stage-diffusion", "one-stage-bc")
CONTROLLERS = (*REFERENCES, *ONE_STAGE, *LEARNED)
# Every staged row runs at least these: the references, the first proposal, the paper's GRU and the default.
BASE = (*REFERENCES, "no-wm", "gru", "rigid-lever")


@dataclass(frozen=True)
class Row:
    """One row of the results table: a case set, overrides, the controllers and the paper's overall rates."""

    name: str
    title: str
    cases: str  # a case file under the committed case sets
    variants: tuple[str, ...]
    paper: dict[str, float] = field(default_factory=dict)  # controller -> the paper's overall success (%)
    target: dict[str, float] = field(default_factory=dict)  # controller -> our target overall success (%)
    overrides: tuple[str, ...] = ()
    limit: int | None = None
    degrade: tuple[float, float] = (0.0, 0.0)
    note: str = ""
    weight_set: str = ""  # a shipped weight set of the learned controllers (compact-SET.safetensors); "": compact


ROWS: tuple[Row, ...] = (
    Row("id90", "90 in-distribution (flat rod end, realistic sensing)", "in_distribution.json",
        (*REFERENCES, *ONE_STAGE, *LEARNED),
        paper={"one-stage-bc": 0.0, "one-stage-diffusion": 1.1, "no-wm": 88.9, "gru": 96.7, "transformer": 93.3},
        target={"gru": 97.0}),
    Row("id90-hemisphere", "90 in-distribution, hemispherical rod end", "in_distribution.json",
        (*BASE, "gru-margin"), paper={"no-wm": 88.9, "gru": 96.7},
        overrides=('task.rod.end.shape="hemisphere"',),
        note="the paper's contact model is not stated; this row shows how much the conclusions depend on it"),
    Row("id90-degraded", "90 in-distribution, hand-off moved to 1.2 mm / 1.5° (beyond the paper)",
        "in_distribution.json", (*BASE, "gru-ensemble"), degrade=(1.2, 1.5),
        note="every hand-off is moved to a harder but legal one (Stage 1 tolerances 1.5 mm, 3°)"),
    Row("generalisation", "256 generalisation", "generalisation.json", BASE,
        paper={"gru": 87.5}, target={"gru": 90.0}),
    Row("diameter-3", "3 mm rods (controller trained on 2, 4 and 6 mm)", "diameter_3mm.json",
        BASE, paper={"gru": 68.9}, target={"gru": 80.0}, weight_set="diameters",
        note="policy and GRU trained on the 2/4/6 mm demonstrations; 3 mm is never seen in training"),
    Row("diameter-5", "5 mm rods (controller trained on 2, 4 and 6 mm)", "diameter_5mm.json",
        BASE, paper={"gru": 86.7}, target={"gru": 92.0}, weight_set="diameters",
        note="policy and GRU trained on the 2/4/6 mm demonstrations; 5 mm is never seen in training"),
    Row("al6061", "6061-T6 rods, frozen controller", "material_al6061_t6.json", BASE,
        paper={"gru": 93.3}, target={"gru": 95.0}),
    Row("pa66", "PA66 rods, frozen controller", "material_pa66.json", BASE,
        paper={"gru": 93.3}, target={"gru": 95.0}),
    Row("cross-mujoco", "30 in-distribution on the MuJoCo backend (trained on native physics)",
        "in_distribution.json", BASE, overrides=('backend.type="mujoco"',), limit=30,
        note="compare with the first 30 cases of id90 (native Cosserat)"),
    Row("cross-exudyn", "30 in-distribution on the Exudyn backend (trained on native physics)",
        "in_distribution.json", BASE, overrides=('backend.type="exudyn"',), limit=30,
        note="compare with the first 30 cases of id90 (native Cosserat)"),
)

# Rows of the paper's table this project cannot run yet, with the reason (reported, never filled in).
MISSING: dict[str, str] = {}


def row_names() -> tuple[str, ...]:
    """The names ``--only`` accepts."""
    return tuple(r.name for r in ROWS)


def weight_set_paths(weight_set: str) -> dict[str, Path]:
    """The shipped checkpoints of a named weight set: ``compact-SET.safetensors`` beside the compact weights
    of the diffusion policy and of the GRU world model (found through the registry)."""
    reg = get_registry()
    return {key: Path(reg.load(group, name).shipped).with_name(f"compact-{weight_set}.safetensors")
            for key, group, name in (("policy", "policies", "diffusion"), ("gru", "world_models", "gru"))}


def resolve_weight_set(weights: dict[str, str], weight_set: str) -> dict[str, str] | str:
    """The weights a row with ``weight_set`` runs on: ``SET_policy`` / ``SET_gru`` from ``weights`` (the
    ``--SET-policy-weights`` flags), else the shipped set; the reason when a checkpoint is missing."""
    if not weight_set:
        return weights
    shipped = weight_set_paths(weight_set)
    out = dict(weights)
    for key, path in shipped.items():
        given = weights.get(f"{weight_set}_{key}")
        if not given and not path.exists():
            return (f"no shipped {weight_set!r} weights ({path.name}): train the controller on its data set "
                    f"(README, Stage 2 learning) and pass --{weight_set}-{key}-weights")
        out[key] = str(given or path)
    return out


def controllers(profile: str, weights: dict[str, str], threads: int = 1,
                weight_set: str = "") -> dict[str, Stage2Variant | str]:
    """The controllers by label: a variant, or the reason it cannot run (a missing plugin or weights).

    ``weight_set`` names the shipped weights of the learned controllers of a row (``""``: the compact ones).
    """
    reg = get_registry()
    resolved = resolve_weight_set(weights, weight_set)
    if isinstance(resolved, str):
        missing = {name: resolved for name in LEARNED}
        return {**controllers(profile, weights, threads), **missing}
    weights = resolved
    if weight_set:  # the set holds a policy and a GRU only: no replicas, no Transformer of its own
        foreign = {name: f"the {weight_set!r} weight set has no weights for {name!r}"
                   for name in ("gru-ensemble", "transformer", "anchored")}
        return {**controllers(profile, weights, threads), **foreign}
    policy = {"type": "diffusion", "options": {"threads": threads, **_ckpt(weights.get("policy"))}}
    gru = {"type": "gru", "options": {"threads": threads, **_ckpt(weights.get("gru"))}}
    out: dict[str, Stage2Variant | str] = {
        "straight": Stage2Variant("straight", {"type": "straight", "options": {}}),
        "expert": Stage2Variant("expert", {"type": "expert", "options": {}}),
        "no-wm": Stage2Variant("no-wm", policy),
        "gru": Stage2Variant("gru", policy, gru),
    }
    out["rigid-lever"] = Stage2Variant("rigid-lever", policy, {"type": "rigid-lever", "options": {}})
    anchored = {"type": "anchored", "options": {"threads": threads, **_ckpt(weights.get("anchored"))}}
    out["anchored"] = Stage2Variant("anchored", policy, anchored)
    members = weights.get("gru_replicas")
    ens = {"type": "gru-ensemble", "options": {"threads": threads, **({"checkpoints": list(members)} if members
                                                                        else {})}}
    out["gru-ensemble"] = Stage2Variant("gru-ensemble", policy, ens, {"type": "disagreement", "options": {}})
    out["gru-margin"] = Stage2Variant("gru-margin", policy, gru, {"type": "margin", "options": {}})
    one = {"type": "diffusion-one-stage", "options": {"threads": threads, **_ckpt(weights.get("one_stage"))}}
    out["one-stage-diffusion"] = Stage2Variant("one-stage-diffusion", one)
    if "transformer-bc" in reg.names("policies"):
        bc = {"type": "transformer-bc", "options": {"threads": threads, **_ckpt(weights.get("bc"))}}
        out["one-stage-bc"] = Stage2Variant("one-stage-bc", bc)
    else:
        out["one-stage-bc"] = ("the Transformer BC plugin is not installed "
                               "(pip install -e plugins/rodforesight-transformer-bc)")
    if "transformer" in reg.names("world_models"):
        tr = {"type": "transformer", "options": {"threads": threads, **_ckpt(weights.get("transformer"))}}
        out["transformer"] = Stage2Variant("transformer", policy, tr)
    else:
        out["transformer"] = "the Transformer world-model plugin is not installed " \
                             "(pip install -e plugins/rodforesight-transformer-wm)"
    if profile != "compact" and not weights.get("policy"):
        for name in LEARNED:
            out[name] = f"profile {profile!r}: pass its trained weights (--policy-weights, --gru-weights)"
    for name, key, flag in (("one-stage-diffusion", "one_stage", "--one-stage-weights"),
                            ("one-stage-bc", "bc", "--bc-weights")):
        variant = out[name]
        if isinstance(variant, str) or weights.get(key):
            continue
        if profile != "compact":
            out[name] = f"profile {profile!r}: pass its trained weights ({flag})"
        elif not _shipped(reg, variant.stage2["type"]):
            out[name] = f"no shipped compact weights for {variant.stage2['type']!r}: train them and pass {flag}"
    return out


def _shipped(reg: Any, policy: str) -> bool:
    """Whether a registered policy carries shipped weights (its class's ``shipped`` file exists)."""
    path = getattr(reg.load("policies", policy), "shipped", None)
    return path is not None and Path(path).exists()


def _ckpt(path: str | None) -> dict[str, str]:
    return {"checkpoint": str(path)} if path else {}


def check_weights(profile: str, weights: dict[str, str]) -> None:
    """Refuse to start when the learned controllers have no weights to run."""
    for key in ("policy", "gru", "one_stage", "bc", "transformer", "diameters_policy", "diameters_gru"):
        path = weights.get(key)
        if path and not Path(path).exists():
            raise UserError(f"--{key.replace('_', '-')}-weights {path!r} does not exist")


def _row_config(base: dict[str, Any], row: Row) -> RunConfig:
    data = json.loads(json.dumps(base))
    for assignment in row.overrides:
        apply_override(data, assignment)
    return build(RunConfig, data)


def _wanted(row: Row, only_variants: Sequence[str]) -> list[str]:
    """The controllers of ``row`` this invocation asks for (all, or those of ``--variant``)."""
    return [v for v in row.variants if not only_variants or v in only_variants]


def check_rows(rows: Sequence[Row], base: dict[str, Any], available: dict[str, dict[str, Stage2Variant | str]],
               only_variants: Sequence[str] = ()) -> None:
    """Build every controller of ``rows`` once, here, with the first row's configuration, before any row
    runs (:func:`check_components`): a weight file of any row's controller that cannot load stops the
    reproduction before its first case, not when its row comes up hours later."""
    if not rows:
        return
    extra = []
    for row in rows:
        variants = available[row.weight_set]
        extra += variant_components([variants[v] for v in _wanted(row, only_variants)
                                     if isinstance(variants[v], Stage2Variant)])
    check_components(_row_config(base, rows[0]), None, extra)


def run_row(row: Row, base: dict[str, Any], available: dict[str, Stage2Variant | str], out: Path, *,
            cases_dir: Path, limit: int | None = None, only_variants: Sequence[str] = (),
            progress: bool = True) -> dict[str, Any]:
    """One row's paired run (resumable per case and per controller) and its report files."""
    cfg = _row_config(base, row)
    cases: list[InsertionCase] = load_cases(cases_dir / row.cases)
    n = min(x for x in (row.limit, limit, len(cases)) if x is not None)
    cases = cases[:n]
    wanted = _wanted(row, only_variants)
    variants = [available[v] for v in wanted if isinstance(available[v], Stage2Variant)]
    skipped = {v: available[v] for v in wanted if not isinstance(available[v], Stage2Variant)}
    folder = out / row.name
    t0 = time.perf_counter()
    rows = run_paired(cases, cfg, variants, folder / "cases", desc=row.name, progress=progress,
                      degrade=row.degrade)
    report = paired_report(rows, [v.name for v in variants])
    report["by_material"] = per_material(rows, [v.name for v in variants])
    report["executed_predictions"] = executed_predictions(rows, [v.name for v in variants])
    report["wall_s_this_run"] = round(time.perf_counter() - t0, 1)
    report["row"] = {"name": row.name, "title": row.title, "cases": row.cases, "n": n, "overrides": row.overrides,
                     "degrade": row.degrade, "paper": row.paper, "target": row.target, "note": row.note,
                     "not_run": skipped, "weight_set": row.weight_set or "compact",
                     "policy_checkpoint": available["no-wm"].stage2["options"].get("checkpoint", "shipped")
                     if isinstance(available["no-wm"], Stage2Variant) else None}
    (folder / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (folder / "report.md").write_text(f"# {row.title}\n\n" + paired_markdown(report))
    return report


def executed_predictions(rows: list[dict[str, Any]], names: list[str]) -> dict[str, dict[str, Any]]:
    """Per controller with a world model: its prediction error on the chunks it executed (policy states),
    radial (mm) and tilt (°) MAE and RMSE after the executed actions, over every decision of every case."""
    import numpy as np

    out: dict[str, dict[str, Any]] = {}
    for v in names:
        radial, tilt = [], []
        for r in rows:
            pe = r.get("variants", {}).get(v, {}).get("prediction_errors") or {}
            radial += pe.get("radial_mm", [])
            tilt += pe.get("tilt_deg", [])
        if radial:
            a, b = np.asarray(radial), np.asarray(tilt)
            out[v] = {"decisions": len(a), "radial_mae": float(a.mean()),
                      "radial_rmse": float(np.sqrt((a ** 2).mean())), "tilt_mae": float(b.mean()),
                      "tilt_rmse": float(np.sqrt((b ** 2).mean()))}
    return out


def per_material(rows: list[dict[str, Any]], names: list[str]) -> dict[str, dict[str, list[int]]]:
    """Per material and controller: [overall successes, cases]."""
    out: dict[str, dict[str, list[int]]] = {}
    for r in rows:
        m = out.setdefault(r["material"], {v: [0, 0] for v in names})
        for v in names:
            m[v][1] += 1
            m[v][0] += int(overall_success(r, v))
    return out


def reproduce(base: dict[str, Any], out: Path, *, profile: str = "compact", weights: dict[str, str] | None = None,
              only: Sequence[str] = (), limit: int | None = None, only_variants: Sequence[str] = (),
              cases_dir: Path, progress: bool = True, log=print) -> dict[str, Any]:
    """Run the rows (all, or ``only``) and write ``out/report.md`` / ``report.json`` and a plot; every row's
    controllers are built once first (:func:`check_rows`), so a weight file that cannot load runs no row."""
    weights = dict(weights or {})
    check_weights(profile, weights)
    unknown = [r for r in only if r not in row_names()]
    if unknown:
        raise UserError(f"--only {unknown[0]!r} is not a row; rows: {', '.join(row_names())}")
    bad = [v for v in only_variants if v not in CONTROLLERS]
    if bad:
        raise UserError(f"--variant {bad[0]!r} is not a controller; controllers: {', '.join(CONTROLLERS)}")
    available = {ws: controllers(profile, weights, weight_set=ws) for ws in {r.weight_set for r in ROWS}}
    out.mkdir(parents=True, exist_ok=True)
    reports: dict[str, Any] = {}
    previous = out / "report.json"
    if previous.exists():
        try:
            reports = json.loads(previous.read_text()).get("rows", {})
        except ValueError:
            reports = {}
    selected = [row for row in ROWS if not only or row.name in only]
    check_rows(selected, base, available, only_variants)
    t0 = time.perf_counter()
    for row in selected:
        log(f"row {row.name}: {row.title}")
        reports[row.name] = run_row(row, base, available[row.weight_set], out, cases_dir=cases_dir, limit=limit,
                                    only_variants=only_variants, progress=progress)
    doc = {"profile": profile, "weights": weights, "rows": reports, "missing_rows": MISSING,
           "wall_s_this_run": round(time.perf_counter() - t0, 1), "versions": versions()}
    (out / "report.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out / "report.md").write_text(reproduce_markdown(doc))
    plot_rows(doc, out / "success.png")
    return doc


def _rate(v: dict[str, Any]) -> str:
    return f"{100 * v['overall_rate']:.1f}"


def reproduce_markdown(doc: dict[str, Any]) -> str:
    """The results table (ours beside the paper's), McNemar tests, per material, failures, not-run rows."""
    lines = [f"# RodForesight results on our simulator ({doc['profile']} profile)", "",
             "Overall success counts every case from its initial pose (a Stage 1 miss fails every staged controller). "
             "Staged controllers share each case's Stage 1 hand-off and seeds; one-stage controllers start from "
             "the initial pose with the same seeds; McNemar is exact and two-sided.", "",
             "| row | cases | Stage 1 | controller | Stage 2 | overall % | paper % | target % |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, rep in doc["rows"].items():
        row = rep["row"]
        for v, s in rep["variants"].items():
            stage1 = "– (one stage)" if s.get("one_stage") else f"{rep['stage1_success']}/{rep['cases']}"
            stage2 = "–" if s.get("one_stage") else f"{s['stage2_success']}/{s['handoffs']}"
            lines.append(f"| {name} | {rep['cases']} | {stage1} | {v} | {stage2} | {_rate(s)} | "
                         f"{row['paper'].get(v, '–')} | {row['target'].get(v, '–')} |")
        for v, why in row.get("not_run", {}).items():
            lines.append(f"| {name} | {rep['cases']} | – | {v} | not run: {why} | – | {row['paper'].get(v, '–')} | – |")
    for what, why in doc.get("missing_rows", {}).items():
        lines.append(f"| {what} | – | – | – | not run: {why} | – | – | – |")
    lines += ["", "## McNemar between controllers on the same cases", "",
              "| row | pair | only the first | only the second | p |", "| --- | --- | --- | --- | --- |"]
    for name, rep in doc["rows"].items():
        for pair, m in rep["mcnemar"].items():
            lines.append(f"| {name} | {pair} | {m['a_only']} | {m['b_only']} | {m['p_value']:.4g} |")
    lines += ["", "## Per material (overall successes / cases)", ""]
    for name, rep in doc["rows"].items():
        names = list(rep["variants"])
        lines += [f"**{name}**", "", "| material | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for mat, per in sorted(rep.get("by_material", {}).items()):
            lines.append(f"| {mat} | " + " | ".join(f"{per[v][0]}/{per[v][1]}" for v in names) + " |")
        lines.append("")
    lines += ["## World-model error on the executed chunks (policy states, after the executed actions)", "",
              "| row | controller | decisions | radial MAE (mm) | radial RMSE | tilt MAE (°) | tilt RMSE |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, rep in doc["rows"].items():
        for v, e in rep.get("executed_predictions", {}).items():
            lines.append(f"| {name} | {v} | {e['decisions']} | {e['radial_mae']:.3f} | {e['radial_rmse']:.3f} | "
                         f"{e['tilt_mae']:.3f} | {e['tilt_rmse']:.3f} |")
    lines += ["", "## Failure reasons", "", "| row | controller | reasons |", "| --- | --- | --- |"]
    for name, rep in doc["rows"].items():
        for v, s in rep["variants"].items():
            reasons = ", ".join(f"{k}: {c}" for k, c in sorted(s["failures"].items())) or "–"
            lines.append(f"| {name} | {v} | {reasons} |")
    notes = [(n, r["row"]["note"]) for n, r in doc["rows"].items() if r["row"].get("note")]
    if notes:
        lines += ["", "## Notes", ""] + [f"- **{n}**: {t}" for n, t in notes]
    lines += ["", f"Wall time of this invocation: {doc['wall_s_this_run']:.0f} s."]
    return "\n".join(lines) + "\n"


def plot_rows(doc: dict[str, Any], path: Path) -> None:
    """Grouped bars of overall success per row and controller, the paper's rates as markers."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    rows = list(doc["rows"].items())
    if not rows:
        return
    names = [v for v in CONTROLLERS if any(v in r["variants"] for _, r in rows)]
    fig, ax = plt.subplots(figsize=(3.2 + 1.4 * len(rows), 3.6))
    width = 0.8 / max(1, len(names))
    for j, v in enumerate(names):
        xs = [i + (j - (len(names) - 1) / 2) * width for i in range(len(rows))]
        ys = [100 * r["variants"][v]["overall_rate"] if v in r["variants"] else 0.0 for _, r in rows]
        ax.bar(xs, ys, width, label=v)
        for x, (_, r) in zip(xs, rows, strict=True):
            if v in r["row"]["paper"]:
                ax.plot(x, r["row"]["paper"][v], "k_", markersize=12, mew=2)
    ax.set_xticks(range(len(rows)), [n for n, _ in rows], rotation=20, ha="right")
    ax.set_ylabel("overall success (%)")
    ax.set_ylim(0, 105)
    ax.set_title("ours (bars) and the paper (black marks)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the bars
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
