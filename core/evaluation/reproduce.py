"""``rodforesight reproduce``: the paper's results table on our simulator, one resumable row at a time.

Each row is a paired run (:mod:`rodforesight.core.evaluation.paired`) of fixed controllers on a fixed case
set: Stage 1 once per case, every staged controller from the same committed hand-off with the same seeds,
the trivial Stage 2 reference (``straight``) and the privileged expert always beside the learned ones.
The rows, their controllers and the paper's numbers are declared in an experiment file
(:mod:`rodforesight.core.evaluation.experiment`; the paper's is ``experiments/paper.toml``) before anything
runs; nothing is chosen from the outcomes. The report puts ours beside the paper's, with exact McNemar p-values between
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
from pathlib import Path
from typing import Any

from rodforesight.core.cases import InsertionCase, load_cases
from rodforesight.core.config import RunConfig, apply_override, build, versions
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.experiment import Experiment, Row, available, load_experiment
from rodforesight.core.evaluation.paired import (
    Stage2Variant,
    overall_success,
    paired_markdown,
    paired_report,
    run_paired,
    variant_components,
)
from rodforesight.core.rollout.components import check_components


def check_weights(weights: dict[str, Any]) -> None:
    """Refuse to start when a given checkpoint does not exist (the error names its component)."""
    for key, given in weights.items():
        for path in [given] if isinstance(given, str) else list(given):
            if not Path(path).exists():
                raise UserError(f"weights for {key!r}: {str(path)!r} does not exist")


def _row_config(base: dict[str, Any], row: Row) -> RunConfig:
    data = json.loads(json.dumps(base))
    for assignment in row.overrides:
        apply_override(data, assignment)
    return build(RunConfig, data)


def _wanted(row: Row, only_variants: Sequence[str]) -> list[str]:
    """The controllers of ``row`` this invocation asks for (all, or those of ``--variant``)."""
    return [v for v in row.controllers if not only_variants or v in only_variants]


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
            cases_file: Path, limit: int | None = None, only_variants: Sequence[str] = (),
            progress: bool = True) -> dict[str, Any]:
    """One row's paired run (resumable per case and per controller) and its report files."""
    cfg = _row_config(base, row)
    cases: list[InsertionCase] = load_cases(cases_file, cfg.task.material_names())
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
                     "checkpoints": {v.name: _checkpoints(v) for v in variants}}
    (folder / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (folder / "report.md").write_text(f"# {row.title}\n\n" + paired_markdown(report))
    return report


def _checkpoints(variant: Stage2Variant) -> dict[str, Any]:
    """The weights each learned component of a variant ran on ("shipped": its compact weights)."""
    out = {}
    for comp in (variant.stage2, variant.world_model):
        opts = comp.get("options", {})
        if "threads" in opts or "checkpoint" in opts or "checkpoints" in opts:
            out[comp["type"]] = opts.get("checkpoint", opts.get("checkpoints", "shipped"))
    return out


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


def reproduce(base: dict[str, Any], out: Path, *, experiment: str | Path | Experiment = "paper",
              profile: str = "compact", weights: dict[str, Any] | None = None, only: Sequence[str] = (),
              limit: int | None = None, only_variants: Sequence[str] = (), cases_dir: Path, progress: bool = True,
              log=print) -> dict[str, Any]:
    """Run an experiment's rows (all, or ``only``) and write ``out/report.md`` / ``report.json`` and a plot;
    every row's controllers are built once first (:func:`check_rows`), so a weight file that cannot load
    runs no row. ``weights`` maps a component (``SET/NAME`` for a weight set's) to its checkpoint."""
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    weights = dict(weights or {})
    check_weights(weights)
    unknown = [r for r in only if r not in exp.row_names()]
    if unknown:
        raise UserError(f"row {unknown[0]!r} is not in experiment {exp.source.name}; "
                        f"rows: {', '.join(exp.row_names())}")
    bad = [v for v in only_variants if v not in exp.controllers]
    if bad:
        raise UserError(f"controller {bad[0]!r} is not in experiment {exp.source.name}; "
                        f"controllers: {', '.join(exp.controllers)}")
    out.mkdir(parents=True, exist_ok=True)
    reports: dict[str, Any] = {}
    previous = out / "report.json"
    if previous.exists():
        try:
            reports = json.loads(previous.read_text()).get("rows", {})
        except ValueError:
            reports = {}
    selected = [row for row in exp.rows if not only or row.name in only]
    resolved = {ws: available(exp, profile=profile, weights=weights, weight_set=ws) for ws in
                {r.weight_set for r in selected}}
    check_rows(selected, base, resolved, only_variants)
    t0 = time.perf_counter()
    for row in selected:
        log(f"row {row.name}: {row.title}")
        reports[row.name] = run_row(row, base, resolved[row.weight_set], out, cases_file=exp.case_file(row, cases_dir),
                                    limit=limit, only_variants=only_variants, progress=progress)
    doc = {"experiment": str(exp.source), "controllers": list(exp.controllers), "profile": profile,
           "weights": weights, "rows": reports, "wall_s_this_run": round(time.perf_counter() - t0, 1),
           "versions": versions()}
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
    order = doc.get("controllers") or list(dict.fromkeys(v for _, r in rows for v in r["variants"]))
    names = [v for v in order if any(v in r["variants"] for _, r in rows)]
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
