"""Evaluation reports: the per-case Markdown table, the error plot and the view snapshots."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.config import RunConfig
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.rollout.runner import EpisodeResult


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
            f"| {f(g[2], 1)} | {f(float(radial_error(g)))} | {f(float(tilt_error(g)))} "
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
        for ax, y in zip(axes, (radial_error(g), tilt_error(g), g[:, 2]), strict=True):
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


def write_film(result: EpisodeResult, path: Path, colours: np.ndarray, fps: float = 4.0,
               radial_tol_mm: float = 0.5) -> Path | None:
    """An animated GIF of Stage 2: per decision the side and wrist labels the controller saw, and the tip's
    lateral path so far with the chosen chunk's predicted (dashed) against its actual path (solid); the
    dotted circle is the Stage 2 radial success tolerance."""
    film = result.snapshots.get("film") or []
    if not film or not result.decisions:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    paths = [np.array(d["actual_path"])[:, :2] if d.get("actual_path") else np.zeros((0, 2)) for d in result.decisions]
    start = np.array(result.handoff_true_g[:2]) if result.handoff_true_g else np.zeros(2)
    tip = np.concatenate([start[None], *paths])
    span = max(0.6, float(np.abs(tip).max()) * 1.2)
    images = []
    for i, (frame, d) in enumerate(zip(film, result.decisions, strict=False)):
        fig, axes = plt.subplots(1, 3, figsize=(9, 3.1))
        for ax, view in zip(axes[:2], ("side", "wrist"), strict=True):
            ax.imshow(colours[np.asarray(frame[view], dtype=int) % len(colours)], interpolation="nearest")
            ax.set_title(view, fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
        ax = axes[2]
        done = np.concatenate([start[None], *paths[:i]])
        ax.plot(done[:, 0], done[:, 1], color="0.6", lw=1)
        if d.get("predicted_path"):
            pred = np.array([done[-1], *np.array(d["predicted_path"])[:, :2]])
            ax.plot(pred[:, 0], pred[:, 1], "r--o", ms=2, lw=1.2, label="predicted")
        if d.get("actual_path"):
            act = np.array([done[-1], *np.array(d["actual_path"])[:, :2]])
            ax.plot(act[:, 0], act[:, 1], "b-o", ms=2, lw=1.2, label="actual")
        ax.add_patch(plt.Circle((0, 0), radial_tol_mm, fill=False, color="k", ls=":"))
        ax.set_xlim(-span, span)
        ax.set_ylim(-span, span)
        ax.set_aspect("equal")
        ax.set_title(f"tip x-y (mm), decision {i + 1}: chunk {d['chosen']}", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        fig.suptitle(f"{result.case_id} Stage 2 ({'success' if result.stage2_success else 'failure'})", fontsize=10)
        fig.tight_layout()
        fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3]))
        plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


def write_snapshots(result: EpisodeResult, out: Path, cfg: RunConfig) -> None:
    """PNG panels of both views (labels in colour, depth) at hand-off and at the end of a case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rodforesight.core.registry import get_registry

    renderer = get_registry().load("perception", cfg.perception.renderer)
    colours = getattr(renderer, "label_colours", None)
    if colours is None:
        colours = [(0, 0, 0), (230, 120, 30), (40, 90, 220), (150, 150, 150), (60, 180, 75)]
    colours = np.asarray(colours)
    out.mkdir(parents=True, exist_ok=True)
    write_film(result, out / f"{result.case_id}_stage2.gif", colours,
               radial_tol_mm=cfg.task.stage2.success_radial_mm)
    for moment, obs in result.snapshots.items():
        if obs is None or moment == "film":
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
