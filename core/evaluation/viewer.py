"""A Rerun recording of one episode on the control timeline, to scrub in Rerun's 3-D viewer.

Built from what a run writes: the per-case result (every step's true and estimated g, contact force, every
Stage 2 decision) and the episode's trace (:mod:`rodforesight.core.rollout.trace`: the rod's centreline,
the gripper pose and both camera views per step). Time point ``t`` of the ``control`` timeline is the state
after step ``t``; ``t = 0`` is the initial configuration. Entities (all 3-D ones in the hole frame, mm):

- ``world/holder``, ``world/hole`` (static): the holder block, the entry and bottom circles, the hole axis;
- ``world/rod`` (centreline, rod radius), ``world/rod/tip``, ``world/gripper``: the true scene;
- ``world/estimate``: the straight rod of the Stage 1 / Stage 2 estimate of g, cleared where a step has no
  estimate;
- ``world/decision/candidates``, ``…/chosen``, ``…/actual``: per Stage 2 decision every candidate's
  predicted tip path, the chosen one's, and the tip path that followed;
- ``cameras/side|wrist/labels`` (segmentation, the label colours) and ``…/depth``: what the cameras gave;
- ``errors/*``, ``contact/force_n``: radial and tilt error (true and estimated), depth, contact force;
- ``status``: the stage, the hand-off, every decision and the outcome with any failure reason, as text.

Rerun is an optional dependency (``pip install 'rodforesight[viz]'``); :func:`require_rerun` says so.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, straight_pose, tilt_error
from rodforesight.core.labels import LABEL_COLOURS, LABELS
from rodforesight.core.rollout.trace import DEPTH_UNIT_MM, VIEWS

TIMELINE = "control"
INSTALL_HINT = "pip install 'rodforesight[viz]'"


class ViewerUnavailable(ValueError):
    """The Rerun SDK is not installed; the message names the install command."""


def require_rerun() -> Any:
    """The ``rerun`` module, or :class:`ViewerUnavailable` naming ``pip install 'rodforesight[viz]'``."""
    try:
        import rerun
    except ImportError:
        raise ViewerUnavailable(f"the episode viewer needs the Rerun SDK: {INSTALL_HINT}") from None
    return rerun


def tip_xyz(g: np.ndarray) -> np.ndarray:
    """Tip positions ``[..., 3]`` in the hole frame (x, y = depth, z) from g ``[..., 5]``."""
    g = np.asarray(g, dtype=float)
    return np.stack([g[..., 0], g[..., 2], g[..., 1]], axis=-1)


def _scene(rr: Any, rec: Any, task: dict, radius_mm: float) -> None:
    """The static hole-frame scene: holder block, entry and bottom circles, hole axis, label classes."""
    hole = task.get("hole", {})
    w, depth_h = float(hole.get("holder_half_width_mm", 20.0)), float(hole.get("holder_depth_mm", 30.0))
    bore = radius_mm + float(hole.get("clearance_mm", 0.5))
    depth = float(hole.get("depth_mm", 20.0))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/holder", rr.Boxes3D(centers=[[0.0, depth_h / 2, 0.0]], half_sizes=[[w, depth_h / 2, w]],
                                       colors=[[150, 150, 150]], fill_mode="MajorWireframe"), static=True)
    a = np.linspace(0.0, 2 * np.pi, 64)
    circle = np.stack([bore * np.cos(a), np.zeros_like(a), bore * np.sin(a)], -1)
    rec.log("world/hole", rr.LineStrips3D([circle, circle + [0.0, depth, 0.0], [[0, -60.0, 0], [0, depth, 0]]],
                                          colors=[[40, 110, 230], [40, 110, 230], [120, 160, 240]],
                                          radii=[0.15, 0.1, 0.05]), static=True)
    classes = [rr.AnnotationInfo(id=i, label=name, color=tuple(int(c) for c in LABEL_COLOURS[i]))
               for name, i in LABELS.items()]
    rec.log("cameras", rr.AnnotationContext(classes), static=True)


def _series_styles(rr: Any, rec: Any) -> None:
    styles = {"errors/radial_mm/true": ([230, 160, 30], "radial error r, true (mm)"),
              "errors/radial_mm/estimate": ([60, 200, 220], "radial error r, estimate (mm)"),
              "errors/tilt_deg/true": ([230, 160, 30], "tilt error φ, true (°)"),
              "errors/tilt_deg/estimate": ([60, 200, 220], "tilt error φ, estimate (°)"),
              "errors/depth_mm/true": ([230, 160, 30], "depth d, true (mm)"),
              "contact/force_n": ([220, 60, 60], "contact force (N)")}
    for path, (colour, name) in styles.items():
        rec.log(path, rr.SeriesLines(colors=[colour], names=[name]), static=True)


def _steps(result: dict) -> list[dict]:
    return [s if isinstance(s, dict) else vars(s) for s in result.get("steps") or []]


def decision_times(result: dict) -> list[int]:
    """The time point of each Stage 2 decision: the state it was made from (Stage 1 steps + its control)."""
    n1 = sum(1 for s in _steps(result) if s.get("stage") == 1)
    return [n1 + int(d.get("control", 0)) for d in result.get("decisions") or []]


def write_recording(result: dict, trace: dict[str, np.ndarray] | None, path: str | Path, config: dict,
                    application_id: str = "rodforesight") -> Path:
    """Write the episode of ``result`` (a per-case result as plain data) as a Rerun ``.rrd`` at ``path``.

    ``trace`` (:func:`~rodforesight.core.rollout.trace.trace_arrays`) adds the 3-D rod, the gripper and
    the camera views; without it the recording holds the estimates, decisions, series and text only.
    ``config``: the run's resolved configuration (plain data) for the task's dimensions.
    """
    rr = require_rerun()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    steps = _steps(result)
    task = config.get("task", {})
    length = float(task.get("rod", {}).get("length_mm", 100.0))
    n_points = len(steps) + 1
    if trace is not None and len(trace["g"]) != n_points:
        raise UserError(f"the trace of {result.get('case_id')!r} has {len(trace['g'])} time points, the result "
                         f"{n_points}: they are not of the same episode")
    radius = float(trace["radius_mm"]) if trace is not None else 0.5 * float(task.get("rod", {}).get("diameter_mm", 4))
    rec = rr.RecordingStream(application_id, recording_id=f"{result.get('case_id', 'case')}")
    tmp = path.with_name(f".{path.name}.tmp")
    rec.save(tmp)
    _scene(rr, rec, task, radius)
    _series_styles(rr, rec)
    rec.log("summary", rr.TextDocument(_summary(result, config), media_type="text/markdown"), static=True)

    true_g = np.array([s["true_g"] for s in steps], dtype=float).reshape(-1, 5)
    handoff = result.get("handoff_true_g")
    initial_g = np.asarray(trace["g"][0] if trace is not None else (true_g[0] if len(true_g) else handoff or
                                                                     np.zeros(5)), dtype=float)
    all_g = np.vstack([initial_g[None], true_g])
    estimates = [None if trace is None or np.isnan(trace["estimate"][0]).any() else trace["estimate"][0]]
    estimates += [s.get("estimate") for s in steps]
    stage = [1 if not steps else int(steps[0]["stage"])] + [int(s["stage"]) for s in steps]
    force = [0.0] + [float(s.get("contact_force_n", 0.0)) for s in steps]
    for t in range(n_points):
        rec.set_time(TIMELINE, sequence=t)
        g = all_g[t]
        rec.log("errors/radial_mm/true", rr.Scalars(float(radial_error(g))))
        rec.log("errors/tilt_deg/true", rr.Scalars(float(tilt_error(g))))
        rec.log("errors/depth_mm/true", rr.Scalars(float(g[2])))
        rec.log("contact/force_n", rr.Scalars(force[t]))
        rec.log("stage", rr.Scalars(float(stage[t])))
        est = estimates[t]
        if est is not None:
            e = np.asarray(est, dtype=float)
            rec.log("errors/radial_mm/estimate", rr.Scalars(float(radial_error(e))))
            rec.log("errors/tilt_deg/estimate", rr.Scalars(float(tilt_error(e))))
            pose = straight_pose(e, length)
            s = np.linspace(length - 30.0, length, 7)
            rec.log("world/estimate", rr.LineStrips3D([pose.point(s)], colors=[[60, 200, 220]], radii=[0.2]))
            rec.log("world/estimate/tip", rr.Points3D([tip_xyz(e)], colors=[[60, 200, 220]], radii=[0.35]))
        else:
            rec.log("world/estimate", rr.Clear(recursive=True))
        if trace is not None:
            _log_scene_frame(rr, rec, trace, t, radius)
        else:
            rec.log("world/rod/tip", rr.Points3D([tip_xyz(g)], colors=[[230, 60, 30]], radii=[0.4]))
    _log_status(rr, rec, result, steps)
    _log_decisions(rr, rec, result, all_g)
    rec.flush()
    del rec  # closes the file sink
    tmp.replace(path)
    return path


def _log_scene_frame(rr: Any, rec: Any, trace: dict[str, np.ndarray], t: int, radius: float) -> None:
    c = np.asarray(trace["centreline"][t], dtype=float)
    rec.log("world/rod", rr.LineStrips3D([c], colors=[[230, 160, 30]], radii=[radius]))
    rec.log("world/rod/tip", rr.Points3D([c[-1]], colors=[[230, 60, 30]], radii=[0.4]))
    rec.log("world/gripper", rr.Boxes3D(centers=[trace["gripper_position"][t]], half_sizes=[[6.0, 5.0, 6.0]],
                                        rotation_axis_angles=[_axis_angle(rr, trace["gripper_rotation"][t])],
                                        colors=[[200, 60, 170]], fill_mode="MajorWireframe"))
    k = int(trace["image_index"][t])
    if k < 0:
        return
    for v, view in enumerate(VIEWS):
        rec.log(f"cameras/{view}/labels", rr.SegmentationImage(np.asarray(trace["labels"][k, v], dtype=np.uint8)))
        rec.log(f"cameras/{view}/depth", rr.DepthImage(np.asarray(trace["depth"][k, v], dtype=np.uint16),
                                                       meter=1000.0 / DEPTH_UNIT_MM))


def _axis_angle(rr: Any, rotation: np.ndarray) -> Any:
    """A rotation matrix as Rerun's axis-angle (robust near 0 and π)."""
    from scipy.spatial.transform import Rotation

    vec = Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_rotvec()
    angle = float(np.linalg.norm(vec))
    axis = vec / angle if angle > 1e-12 else np.array([1.0, 0.0, 0.0])
    return rr.RotationAxisAngle(axis=axis, radians=angle)


def _log_status(rr: Any, rec: Any, result: dict, steps: Sequence[dict]) -> None:
    rec.set_time(TIMELINE, sequence=0)
    rec.log("status", rr.TextLog("stage 1: visual servo from the initial pose", level="INFO"))
    n1 = sum(1 for s in steps if s["stage"] == 1)
    if result.get("stage1_success"):
        rec.set_time(TIMELINE, sequence=n1)
        r, phi = result.get("handoff_radial_mm"), result.get("handoff_tilt_deg")
        text = "stage 2: hand-off" + (f" (true r {r:.2f} mm, φ {phi:.2f}°)" if r is not None else "")
        rec.log("status", rr.TextLog(text, level="INFO"))
    rec.set_time(TIMELINE, sequence=len(steps))
    if result.get("success"):
        rec.log("status", rr.TextLog("success: inserted", level="INFO"))
    else:
        rec.log("status", rr.TextLog(f"failure: {result.get('failure') or 'not inserted'}", level="ERROR"))


def _log_decisions(rr: Any, rec: Any, result: dict, all_g: np.ndarray) -> None:
    decisions = result.get("decisions") or []
    for d, t in zip(decisions, decision_times(result), strict=True):
        rec.set_time(TIMELINE, sequence=t)
        start = tip_xyz(all_g[min(t, len(all_g) - 1)])
        paths = d.get("candidate_paths")
        chosen = int(d.get("chosen", 0))
        if paths:
            strips = [np.vstack([start, tip_xyz(np.asarray(p, dtype=float))]) for p in paths]
            colours = [[240, 80, 80] if i == chosen else [170, 170, 170] for i in range(len(strips))]
            rec.log("world/decision/candidates", rr.LineStrips3D(strips, colors=colours, radii=[0.03]))
        else:
            rec.log("world/decision/candidates", rr.Clear(recursive=False))
        if d.get("predicted_path"):
            pred = np.vstack([start, tip_xyz(np.asarray(d["predicted_path"], dtype=float))])
            rec.log("world/decision/chosen", rr.LineStrips3D([pred], colors=[[240, 80, 80]], radii=[0.05]))
        else:
            rec.log("world/decision/chosen", rr.Clear(recursive=False))
        if d.get("actual_path"):
            act = np.vstack([start, tip_xyz(np.asarray(d["actual_path"], dtype=float))])
            rec.log("world/decision/actual", rr.LineStrips3D([act], colors=[[60, 120, 240]], radii=[0.05]))
        rec.log("status", rr.TextLog(_decision_text(d), level="DEBUG"))


def _decision_text(d: dict) -> str:
    k = len(d.get("chunk_first_actions") or [])
    parts = [f"decision at control {d.get('control')}: chunk {d.get('chosen')} of {k}"]
    errs = d.get("predicted_errors")
    if errs:
        e = errs[int(d.get("chosen", 0))]
        parts.append(f"predicted r {e[0]:.3f} mm, φ {e[1]:.2f}°")
    if d.get("actual_path"):
        a = np.asarray(d["actual_path"][-1], dtype=float)
        parts.append(f"then r {radial_error(a):.3f} mm, φ {tilt_error(a):.2f}° after {d.get('executed')} actions")
    return "; ".join(parts)


def _summary(result: dict, config: dict) -> str:
    outcome = "success" if result.get("success") else f"failure: {result.get('failure') or 'not inserted'}"
    lines = [f"# {result.get('case_id')} ({result.get('material')})", "",
             f"- outcome: **{outcome}**",
             f"- Stage 1: {'handed off' if result.get('stage1_success') else 'no hand-off'} after "
             f"{result.get('stage1_steps')} controls",
             f"- Stage 2: {result.get('stage2_steps')} controls, {len(result.get('decisions') or [])} decisions"]
    for slot in ("backend", "stage1", "stage2", "world_model", "selector"):
        comp = config.get(slot)
        if isinstance(comp, dict):
            lines.append(f"- {slot}: `{comp.get('type')}`")
    return "\n".join(lines) + "\n"


def recording_entities(path: str | Path) -> dict[str, int]:
    """Every entity of a ``.rrd`` with its number of distinct time points on the control timeline (0 for
    static ones), read back with Rerun's own reader."""
    rr = require_rerun()
    counts: dict[str, set[int]] = {}
    store = rr.chunk.RrdReader(str(path)).store()
    for chunk in store.stream().collect().stream():
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__"):  # Rerun's own (recording properties)
            continue
        points = counts.setdefault(entity, set())
        if TIMELINE in chunk.timeline_names:
            points.update(int(v) for v in chunk.to_record_batch().column(TIMELINE).to_pylist() if v is not None)
    return {entity: len(points) for entity, points in sorted(counts.items())}


def has_display() -> bool:
    """Whether a graphical viewer can open here (an X11 or Wayland display, or macOS / Windows)."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def spawn_viewer(path: str | Path) -> bool:
    """Open ``path`` in the Rerun viewer (detached) where there is a display; False where there is none."""
    require_rerun()
    if not has_display():
        return False
    exe = shutil.which("rerun")
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True)
    return True
