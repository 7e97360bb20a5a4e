"""Evaluation reports: run cases through an executor, resume from per-case files, write tables and plots."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .cases import InsertionCase
from .config import RunConfig, write_run_manifest
from .evaluation import EpisodeJob, episode_job
from .executors import is_failure, make_executor
from .runner import EpisodeResult, StepRecord, summarise


def _load_result(path: Path) -> EpisodeResult:
    d = json.loads(path.read_text())
    steps = [StepRecord(**s) for s in d.pop("steps", [])]
    for k in ("success", "handoff_radial_mm", "handoff_tilt_deg"):
        d.pop(k, None)
    return EpisodeResult(**d, steps=steps)


def _physics(config: dict) -> dict:
    """The parts of a config that determine results (where jobs ran and where outputs go do not)."""
    return {k: v for k, v in config.items() if k not in ("executor", "output_dir")}


def evaluate(cases: Sequence[InsertionCase], cfg: RunConfig, out: Path, command: str,
             snapshots: bool = False, progress: bool = True) -> tuple[list[EpisodeResult], dict[str, Any]]:
    """Run every case (skipping those whose result file exists), write per-case JSON and the summary."""
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "config.json"
    if manifest.exists() and _physics(json.loads(manifest.read_text()).get("config", {})) != _physics(cfg.to_dict()):
        raise ValueError(f"{str(out)!r} holds results of a different configuration; resume only with the same "
                         f"config, or pass a new --out")
    write_run_manifest(out, cfg, command, cases=[c.id for c in cases])
    per_case = out / "cases"
    per_case.mkdir(exist_ok=True)
    done = {c.id: _load_result(per_case / f"{c.id}.json") for c in cases if (per_case / f"{c.id}.json").exists()}
    todo = [c for c in cases if c.id not in done]
    jobs = [EpisodeJob(c.to_dict(), cfg.to_dict(), True, snapshots) for c in todo]
    errors: dict[str, str] = {}
    with make_executor(cfg.executor) as ex:
        for i, res in ex.imap_unordered(episode_job, jobs, desc="cases", progress=progress):
            case = todo[i]
            if is_failure(res):
                errors[case.id] = res.describe()
                res = EpisodeResult(case.id, case.material, failure=f"error: {res.error_type}: {res.message}")
            (per_case / f"{case.id}.json").write_text(json.dumps(res.to_dict(), indent=1) + "\n")
            if res.snapshots:
                write_snapshots(res, out / "frames", cfg)
            done[case.id] = res
    results = [done[c.id] for c in cases]
    summary = summarise(results)
    summary["errors"] = errors
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "results.md").write_text(table(results, summary))
    plot_errors(results, out / "errors.png")
    return results, summary


def table(results: Sequence[EpisodeResult], summary: dict[str, Any]) -> str:
    """Markdown: one row per case, then the rates."""
    def f(v: float | None, nd: int = 2) -> str:
        return "–" if v is None else f"{v:.{nd}f}"

    lines = ["| case | material | stage 1 | hand-off r (mm) | hand-off φ (°) | stage 2 | depth (mm) | "
             "r (mm) | φ (°) | steps | failure |", "|" + " --- |" * 11]
    for r in results:
        g = r.final_g or [float("nan")] * 5
        lines.append(
            f"| {r.case_id} | {r.material} | {'ok' if r.stage1_success else 'fail'} | {f(r.handoff_radial_mm)} "
            f"| {f(r.handoff_tilt_deg)} | {'ok' if r.stage2_success else ('fail' if r.stage1_success else '–')} "
            f"| {f(g[2], 1)} | {f(float(np.hypot(g[0], g[1])))} | {f(float(np.hypot(g[3], g[4])))} "
            f"| {r.stage1_steps}+{r.stage2_steps} | {r.failure or ''} |")
    s = summary
    lines += ["", f"Stage 1: {s['stage1_success']}/{s['cases']} ({100 * s['stage1_rate']:.1f} %), "
              f"Stage 2: {s['stage2_success']}/{s['stage1_success']} ({100 * s['stage2_rate']:.1f} %), "
              f"overall {100 * s['overall_rate']:.1f} %; median hand-off error "
              f"{f(s['median_handoff_radial_mm'])} mm, {f(s['median_handoff_tilt_deg'])}°", ""]
    return "\n".join(lines)


def plot_errors(results: Sequence[EpisodeResult], path: Path) -> None:
    """Radial and tilt error (true geometry) over controls, one line per case, Stage 2 shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for r in results:
        if not r.steps:
            continue
        g = np.array([s.true_g for s in r.steps])
        stage = np.array([s.stage for s in r.steps])
        t = np.arange(len(g)) * 0.05
        colour = "tab:green" if r.success else "tab:red"
        for ax, y in zip(axes, (np.hypot(g[:, 0], g[:, 1]), np.hypot(g[:, 3], g[:, 4]), g[:, 2]), strict=True):
            ax.plot(t, y, color=colour, alpha=0.6, lw=1)
            if np.any(stage == 2):
                ax.axvline(t[np.argmax(stage == 2)], color=colour, alpha=0.2, lw=0.8, ls=":")
    for ax, name, tol in zip(axes, ("radial error r (mm)", "tilt error φ (°)", "depth d (mm)"),
                             (0.5, 2.0, 15.0), strict=True):
        ax.set_xlabel("time (s)")
        ax.set_ylabel(name)
        ax.axhline(tol, color="k", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
    axes[0].set_yscale("symlog", linthresh=1.0)
    fig.suptitle("true geometry over both stages (green: success, red: failure; dotted: hand-off; "
                 "dashed: Stage 2 tolerance)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_snapshots(result: EpisodeResult, out: Path, cfg: RunConfig) -> None:
    """PNG panels of both views (labels in colour, depth) at hand-off and at the end of a case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .registry import get_registry

    renderer = get_registry().load("perception", cfg.perception.renderer)
    colours = getattr(renderer, "label_colours", None)
    if colours is None:
        colours = [(0, 0, 0), (230, 120, 30), (40, 90, 220), (150, 150, 150), (60, 180, 75)]
    colours = np.asarray(colours)
    out.mkdir(parents=True, exist_ok=True)
    for moment, obs in result.snapshots.items():
        if obs is None:
            continue
        fig, axes = plt.subplots(2, 2, figsize=(7, 7))
        for row, view in enumerate(("side", "wrist")):
            axes[row, 0].imshow(colours[np.asarray(obs[view], dtype=int)], interpolation="nearest")
            axes[row, 0].set_title(f"{view}: labels")
            depth = np.where(obs[f"{view}_depth"] > 0, obs[f"{view}_depth"], np.nan)
            axes[row, 1].imshow(depth, cmap="viridis", interpolation="nearest")
            axes[row, 1].set_title(f"{view}: depth (mm)")
            for a in axes[row]:
                a.set_xticks([])
                a.set_yticks([])
        fig.suptitle(f"{result.case_id} at {moment}")
        fig.tight_layout()
        fig.savefig(out / f"{result.case_id}_{moment}.png", dpi=80)
        plt.close(fig)
