"""Replaying an action sequence through the env: loading actions, per-step rows and the trajectory plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import G_NAMES


def load_actions(path: str | Path) -> np.ndarray:
    """Actions ``[N, 6]`` from a JSON list of 6-vectors or an .npy file (loaded without pickle)."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"actions file {str(path)!r} does not exist")
    if path.suffix == ".npy":
        a = np.load(path, allow_pickle=False)
    else:
        try:
            a = np.asarray(json.loads(path.read_text()), dtype=float)
        except (json.JSONDecodeError, ValueError, TypeError) as exc:
            raise UserError(f"actions file {str(path)!r} must be a JSON list of 6-vectors: {exc}") from None
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 6:
        raise UserError(f"actions file {str(path)!r} must hold [N, 6] actions, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise UserError(f"actions file {str(path)!r} contains non-finite values")
    return a


def step_row(step: int, info: dict, action, reward: float) -> dict:
    """One env step as a JSON-ready row of ``trajectory.json``."""
    return {
        "step": step,
        "time_s": info["time_s"],
        "g": [float(v) for v in info["g"]],
        "action_given": None if action is None else [float(v) for v in action],
        "action_applied": [float(v) for v in info["action"]],
        "clipped": info["clipped"],
        "converged": info["converged"],
        "valid": info["valid"],
        "contact_count": info["contacts"]["count"],
        "reward": float(reward),
        "success": info["success"],
        "failure": info["failure"],
    }


def plot_trajectory(doc: dict, path: Path) -> None:
    """Tip offset, depth and tilt over the replayed controls."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = np.array([s["g"] for s in doc["steps"]])
    k = np.array([s["step"] for s in doc["steps"]])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, name in enumerate(G_NAMES[:3]):
        axes[0].plot(k, g[:, i], label=name)
    for i, name in enumerate(G_NAMES[3:], start=3):
        axes[1].plot(k, g[:, i], label=name)
    axes[0].set_ylabel("mm")
    axes[1].set_ylabel("degrees")
    for a in axes:
        a.set_xlabel("step")
        a.grid(alpha=0.3)
        a.legend()
    fig.suptitle(
        f"{doc['case']} stage {doc['stage']} ({doc['backend']}): success={doc['success']}, "
        f"failure={doc['failure']}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
