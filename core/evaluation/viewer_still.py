"""A still of one time point of an episode recording, drawn with matplotlib from the data the recording holds.

Where the Rerun viewer cannot run (no display), this draws the same data as one picture: the 3-D scene in
the hole frame (rod, gripper, holder, hole, the estimate, the decision's candidate tip paths), both camera
views (labels, depth) and the error and contact-force series with a cursor at the time point.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.viewer import decision_times, tip_xyz
from rodforesight.core.geometry import radial_error, straight_pose, tilt_error
from rodforesight.core.labels import LABEL_COLOURS
from rodforesight.core.rollout.trace import DEPTH_UNIT_MM


def default_time(result: dict) -> int:
    """The time point a still shows unless told: the last Stage 2 decision, else the last step."""
    times = decision_times(result)
    return times[-1] if times else len(result.get("steps") or [])


def write_still(result: dict, trace: dict[str, np.ndarray], path: str | Path, config: dict,
                t: int | None = None) -> Path:
    """Draw time point ``t`` (default :func:`default_time`) of the episode as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = result.get("steps") or []
    n = len(steps) + 1
    t = default_time(result) if t is None else int(t)
    if not 0 <= t < n:
        raise UserError(f"time point {t} is not in the episode (0 to {n - 1})")
    task = config.get("task", {})
    hole = task.get("hole", {})
    length = float(task.get("rod", {}).get("length_mm", 100.0))
    g = np.vstack([trace["g"][:1], np.array([s["true_g"] for s in steps]).reshape(-1, 5)]).astype(float)
    fig = plt.figure(figsize=(17, 8.5))
    grid = fig.add_gridspec(2, 5, height_ratios=[1.5, 1.0])
    ax = fig.add_subplot(grid[0, :2], projection="3d")
    _scene(ax, trace, t, hole, length, result, g)
    _views(fig, grid, trace, t)
    _decision(fig.add_subplot(grid[0, 4]), result, g, t, float(hole.get("clearance_mm", 0.5)))
    _series(fig, grid, g, trace, steps, t)
    stage = 1 if t == 0 or not steps else steps[t - 1]["stage"]
    outcome = "success" if result.get("success") else f"failure: {result.get('failure')}"
    fig.suptitle(f"{result.get('case_id')}: control {t} of {n - 1}, Stage {stage} — episode {outcome}  "
                 f"(drawn from the data of its Rerun recording)", fontsize=11)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _scene(ax, trace, t, hole, length, result, g) -> None:
    c = np.asarray(trace["centreline"][t], dtype=float)
    w, D = float(hole.get("holder_half_width_mm", 20.0)), float(hole.get("holder_depth_mm", 30.0))
    depth = float(hole.get("depth_mm", 20.0))
    bore = float(trace["radius_mm"]) + float(hole.get("clearance_mm", 0.5))
    corners = np.array([[x, y, z] for x in (-w, w) for y in (0, D) for z in (-w, w)])
    for i in range(8):
        for j in range(i + 1, 8):
            if np.sum(corners[i] != corners[j]) == 1:
                ax.plot(*corners[[i, j]].T, color="0.6", lw=0.8)
    a = np.linspace(0, 2 * np.pi, 60)
    for y in (0.0, depth):
        ax.plot(bore * np.cos(a), np.full_like(a, y), bore * np.sin(a), color="royalblue", lw=1.5)
    ax.plot(c[:, 0], c[:, 1], c[:, 2], color="orange", lw=4, label="rod (true)")
    ax.scatter(*c[-1], color="red", s=20)
    gp = trace["gripper_position"][t]
    ax.scatter(*gp, color="magenta", marker="s", s=70, label="gripper")
    est = trace["estimate"][t]
    if not np.isnan(est).any():
        p = straight_pose(est, length).point(np.linspace(length - 30.0, length, 5))
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color="c", lw=1.5, ls="--", label="estimate")
    times = decision_times(result)
    past = [i for i, d in enumerate(times) if d <= t]
    if past:
        d = result["decisions"][past[-1]]
        start = tip_xyz(g[times[past[-1]]])
        for k, cand in enumerate(d.get("candidate_paths") or []):
            p = np.vstack([start, tip_xyz(np.asarray(cand))])
            chosen = k == d.get("chosen")
            ax.plot(*p.T, color="red" if chosen else "0.5", lw=1.5 if chosen else 0.7,
                    label="chosen candidate" if chosen else None)
        if d.get("actual_path"):
            p = np.vstack([start, tip_xyz(np.asarray(d["actual_path"]))])
            ax.plot(*p.T, color="blue", lw=1.5, label="what happened")
    lo = np.minimum(c.min(0), [-w, 0.0, -w]) - 3.0
    hi = np.maximum(c.max(0), [w, D, w]) + 3.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.locator_params(nbins=5)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, into the hole)")
    ax.set_zlabel("z (mm)")
    ax.view_init(elev=22, azim=-58)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("3-D scene, hole frame")


def _decision(ax, result, g, t, clearance_mm) -> None:
    """The latest decision up to ``t``: tip x–z of every candidate's predicted path, the chosen one and what
    followed, around the hole axis (the circle: the radial clearance)."""
    from matplotlib.patches import Circle

    times = decision_times(result)
    past = [i for i, d in enumerate(times) if d <= t]
    ax.add_patch(Circle((0, 0), clearance_mm, fill=False, color="k", ls=":"))
    n1 = sum(1 for s in result.get("steps") or [] if s.get("stage") == 1)
    ax.plot(g[n1: t + 1, 0], g[n1: t + 1, 1], color="0.75", lw=0.8, label="tip so far (Stage 2)")
    if past:
        d = result["decisions"][past[-1]]
        start = g[times[past[-1]], :2]
        for k, cand in enumerate(d.get("candidate_paths") or []):
            p = np.vstack([start, np.asarray(cand)[:, :2]])
            chosen = k == d.get("chosen")
            ax.plot(p[:, 0], p[:, 1], "-o" if chosen else "-", color="red" if chosen else "0.5", ms=2,
                    lw=1.4 if chosen else 0.7, label="chosen (predicted)" if chosen else None)
        if d.get("actual_path"):
            p = np.vstack([start, np.asarray(d["actual_path"])[:, :2]])
            ax.plot(p[:, 0], p[:, 1], "-o", color="blue", ms=2, lw=1.4, label="what happened")
        k = len(d.get("chunk_first_actions") or d.get("candidate_paths") or [])
        ax.set_title(f"decision {past[-1] + 1}: chunk {d.get('chosen')} of {k}, tip x–z", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    span = max(1.0, 1.3 * float(np.abs(g[max(0, t - 20): t + 1, :2]).max()))
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_aspect("equal")
    ax.set_xlabel("tip x (mm)")
    ax.set_ylabel("tip z (mm)")


def _views(fig, grid, trace, t) -> None:
    idx = trace["image_index"][: t + 1]
    shown = np.flatnonzero(idx >= 0)
    axes = [fig.add_subplot(grid[0, 2]), fig.add_subplot(grid[0, 3]), fig.add_subplot(grid[1, 4])]
    if not len(shown):
        for ax in axes:
            ax.axis("off")
        return
    k = int(idx[shown[-1]])
    axes[0].imshow(LABEL_COLOURS[trace["labels"][k, 0]], interpolation="nearest")
    axes[0].set_title("side camera: labels", fontsize=9)
    depth = trace["depth"][k, 1].astype(float) * DEPTH_UNIT_MM
    axes[1].imshow(np.where(depth > 0, depth, np.nan), cmap="viridis", interpolation="nearest")
    axes[1].set_title("wrist camera: depth (mm)", fontsize=9)
    axes[2].imshow(LABEL_COLOURS[trace["labels"][k, 1]], interpolation="nearest")
    axes[2].set_title("wrist camera: labels", fontsize=9)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])


def _series(fig, grid, g, trace, steps, t) -> None:
    est = trace["estimate"].astype(float)
    x = np.arange(len(g))
    force = np.array([0.0] + [s.get("contact_force_n", 0.0) for s in steps])
    for col, (name, true, guess, tol) in enumerate((
            ("radial error r (mm)", radial_error(g), radial_error(est), 0.5),
            ("tilt error φ (°)", tilt_error(g), tilt_error(est), 2.0))):
        ax = fig.add_subplot(grid[1, col])
        ax.plot(x, true, color="orange", label="true")
        ax.plot(x, guess, color="c", lw=0.8, label="estimate")
        ax.axhline(tol, color="k", lw=0.6, ls=":")
        ax.axvline(t, color="k", lw=0.8)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("control")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7)
    ax = fig.add_subplot(grid[1, 2])
    ax.plot(x, g[:, 2], color="orange")
    ax.axvline(t, color="k", lw=0.8)
    ax.set_title("depth d (mm)", fontsize=9)
    ax.set_xlabel("control")
    ax = fig.add_subplot(grid[1, 3])
    ax.plot(x, force, color="tab:red")
    ax.axvline(t, color="k", lw=0.8)
    ax.set_title("contact force (N)", fontsize=9)
    ax.set_xlabel("control")
