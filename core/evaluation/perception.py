"""Geometry-estimator accuracy against ground truth: sample regions, error statistics, the full report."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.views import case_task, straight_geometry
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.labels import HOLDER, HOLE, ROD
from rodforesight.core.registry import get_registry


def handoff_sample(rng: np.random.Generator) -> np.ndarray:
    """A straight-rod g uniformly inside the hand-off tolerances (radial 1.5 mm, depth ±1.5, tilt 3°)."""
    r, a = 1.5 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    t, b = 3.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    return np.array([r * np.cos(a), r * np.sin(a), -10.0 + rng.uniform(-1.5, 1.5), t * np.cos(b), t * np.sin(b)])


def insertion_sample(rng: np.random.Generator) -> np.ndarray:
    """A straight rod inside the hole: depth in [0, 18] mm, radial ≤ 0.4 mm, tilt ≤ 1° (tip hidden)."""
    r, a = 0.4 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    t, b = 1.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    return np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.0, 18.0), t * np.cos(b), t * np.sin(b)])


def error_stats(errors: np.ndarray) -> dict:
    """Count, median, p95 and max of radial (mm), depth (mm) and tilt (°) error rows."""
    if len(errors) == 0:
        return {"n": 0}
    out = {"n": int(len(errors))}
    for i, name in enumerate(("radial_mm", "depth_mm", "tilt_deg")):
        out[name] = {
            "median": float(np.median(errors[:, i])),
            "p95": float(np.percentile(errors[:, i], 95)),
            "max": float(np.max(errors[:, i])),
        }
    return out


def _parts(reg: Any, cfg: Any, task: Any, resolution: int) -> tuple[Any, Any]:
    """The configured renderer (at ``resolution``) and geometry estimator for ``task``."""
    return (
        reg.create_from("perception", cfg.perception.renderer, slot="perception.renderer", task=task,
                        resolution=resolution),
        reg.create_from("perception", cfg.perception.estimator, slot="perception.estimator", task=task),
    )


def perception_report(
    cfg: Any,
    cases: list,
    resolutions: list[int],
    segmenters: list[str],
    frames: int = 4,
    sensing: list[str] | None = None,
    registry: Any = None,
) -> dict:
    """Estimator error per (resolution, sensing profile, segmenter, region) over straight-rod samples.

    Regions: each case's initial g, one seeded sample near the Stage 1 hand-off, one inside the hole.
    Each sample is rendered, segmented (``oracle``: one frame; others: ``frames`` stationary frames,
    the estimate taken from the last) inside the sensing profile (reset with the case seed, so a
    profile's calibration bias is the case's) and estimated. Also counts what is in view (oracle, exact
    labels) and times the renderer.
    """
    reg = registry or get_registry()
    if frames < 1:
        raise UserError(f"frames={frames} must be >= 1")
    profiles = list(sensing or [cfg.perception.sensing])
    rng = np.random.default_rng(cfg.seed)
    regions = {
        "initial": [c.initial_g for c in cases],
        "handoff": [handoff_sample(rng) for _ in cases],
        "inserted": [insertion_sample(rng) for _ in cases],
    }
    report = {
        "cases": len(cases),
        "seed": cfg.seed,
        "frames_noisy": frames,
        "sensing": profiles,
        "results": [],
        "visibility": {},
        "render_ms": {},
    }
    t0 = time.perf_counter()
    for res in resolutions:
        renderers: dict = {}
        render_s: list[float] = []
        for profile in profiles:
            for seg_name in segmenters:
                inner = reg.create_from(
                    "perception", cfg.segmenter if seg_name == cfg.segmenter.type else seg_name, slot="segmenter"
                )
                seg = reg.create_from("perception", "sensed", role="wrapper", segmenter=inner, profile=profile,
                                      options=cfg.perception.sensing_options)
                for region, gs in regions.items():
                    errs, invalid = [], 0
                    vis = {"side": np.zeros(4, int), "wrist": np.zeros(4, int)}
                    for case, g in zip(cases, gs, strict=True):
                        task = case_task(cfg.task, case)
                        key = case.diameter_mm
                        if key not in renderers:
                            renderers[key] = _parts(reg, cfg, task, res)
                        renderer, estimator = renderers[key]
                        geometry = straight_geometry(task, case, g)
                        t_render = time.perf_counter()
                        rendered = renderer.render(geometry, case.hole_offset_mm,
                                                   **cfg.task.hole.render_args(case.seed))
                        render_s.append(time.perf_counter() - t_render)
                        seg.reset(case.seed)
                        for _ in range(frames if seg_name != "oracle" else 1):
                            obs = seg.segment(rendered)
                        if seg_name == "oracle" and profile == profiles[0]:
                            for v in (rendered.side, rendered.wrist):
                                tip_in = bool(v.camera.in_view(geometry.tip + np.asarray(case.hole_offset_mm)))
                                vis[v.camera.name] += [
                                    tip_in,
                                    *(bool(np.any(v.labels == k)) for k in (ROD, HOLE, HOLDER)),
                                ]
                        est = estimator.estimate(obs, rod_diameter_mm=case.diameter_mm, grasp=case.grasp)
                        if not est.valid:
                            invalid += 1
                            continue
                        d = est.g - g
                        errs.append([radial_error(d), abs(d[2]), tilt_error(d)])
                    report["results"].append(
                        {
                            "resolution": res,
                            "sensing": profile,
                            "segmenter": seg_name,
                            "region": region,
                            "invalid": invalid,
                            **error_stats(np.asarray(errs)),
                        }
                    )
                    if seg_name == "oracle" and profile == profiles[0]:
                        report["visibility"][f"{res}/{region}"] = {
                            k: dict(zip(("tip_in_view", "rod", "hole", "holder"), map(int, v), strict=True))
                            for k, v in vis.items()
                        }
        # the first render of a process may include loading the compiled kernel
        report["render_ms"][str(res)] = {
            "median": 1e3 * float(np.median(render_s[1:] or render_s)),
            "p95": 1e3 * float(np.percentile(render_s[1:] or render_s, 95)),
        }
    report["wall_s"] = time.perf_counter() - t0
    return report


class _Timed:
    """A callable that adds each call's wall time to a list (to split a wrapped stage's cost)."""

    def __init__(self, fn: Any, times: list[float]) -> None:
        self.fn, self.times = fn, times

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.times.append(time.perf_counter() - t0)
        return out


PARTS = ("render", "sensing", "segment", "estimate")


def bench_perception(
    cfg: Any, cases: list, repeats: int = 5, sensing: list[str] | None = None, registry: Any = None,
    reference: dict[str, Any] | None = None,
) -> list[dict]:
    """Median wall time (ms) of each part of one observation, per sensing profile (and per path).

    Parts as a control runs them: render both views; the sensing profile's error sources (the sensed
    segmenter's time less the wrapped segmenter's); the segmenter; the geometry estimate; and their total.
    Frames: each case's initial pose and one hand-off sample (straight rods), each processed ``repeats``
    times as consecutive frames of one episode; the first pass is a warm-up (compiled kernels load), left
    out of the medians. ``cpu_ms``: the median CPU time of the whole observation (the thread's own time,
    which a loaded machine's pre-emption does not inflate). ``reference``: factories of another
    implementation of the same stages (``render(renderer, geometry, offset)``, ``sensed(inner, profile)``,
    ``segmenter(**options)``, ``estimator(task)``), timed on the same frames as the ``reference`` path,
    with the product's ``speedup`` over it.
    """
    if repeats < 1:
        raise UserError(f"repeats={repeats} must be >= 1")
    if not cases:
        raise UserError("bench_perception needs at least one case")
    reg = registry or get_registry()
    rng = np.random.default_rng(cfg.seed)
    samples = [(c, g) for c in cases for g in (c.initial_g, handoff_sample(rng))]
    paths = {"compiled": None} if reference is None else {"compiled": None, "reference": reference}
    rows = []
    for profile in list(sensing or [cfg.perception.sensing]):
        by_path = {}
        for path, ref in paths.items():
            if ref is None:
                inner = reg.create_from("perception", cfg.segmenter, slot="segmenter")
                seg = reg.create_from("perception", "sensed", role="wrapper", segmenter=inner, profile=profile,
                                      options=cfg.perception.sensing_options)
            else:
                inner = ref["segmenter"](**dict(cfg.segmenter.options))
                seg = ref["sensed"](inner, profile)
            times: dict[str, list[float]] = {k: [] for k in ("render", "sensed", "inner", "estimate", "cpu")}
            inner_times: list[float] = []
            inner.segment = _Timed(inner.segment, inner_times)
            parts: dict[float, tuple] = {}
            for warm in (True, False):
                for case, g in samples:
                    task = case_task(cfg.task, case)
                    if case.diameter_mm not in parts:
                        renderer, estimator = _parts(reg, cfg, task, cfg.perception.resolution)
                        if ref is not None:
                            estimator = ref["estimator"](task)
                        parts[case.diameter_mm] = renderer, estimator
                    renderer, estimator = parts[case.diameter_mm]
                    geometry = straight_geometry(task, case, g)
                    workpiece = task.hole.render_args(case.seed)  # what the env renders (the reference has no face)
                    seg.reset(case.seed)
                    for _ in range(1 if warm else repeats):
                        del inner_times[:]
                        c0 = time.thread_time()
                        t0 = time.perf_counter()
                        frames = renderer.render(geometry, case.hole_offset_mm, **workpiece) if ref is None else \
                            ref["render"](renderer, geometry, case.hole_offset_mm)
                        t1 = time.perf_counter()
                        obs = seg.segment(frames)
                        t2 = time.perf_counter()
                        estimator.estimate(obs, rod_diameter_mm=case.diameter_mm, grasp=case.grasp)
                        t3 = time.perf_counter()
                        c3 = time.thread_time()
                        if not warm:
                            times["cpu"].append(c3 - c0)
                            times["render"].append(t1 - t0)
                            times["sensed"].append(t2 - t1)
                            times["inner"].append(sum(inner_times))
                            times["estimate"].append(t3 - t2)
            per = {"render": np.array(times["render"]), "segment": np.array(times["inner"]),
                   "estimate": np.array(times["estimate"])}
            per["sensing"] = np.array(times["sensed"]) - per["segment"]
            total = sum(per.values())
            row = {"path": path, "sensing": profile, "frames": len(total),
                   **{f"{k}_ms": 1e3 * float(np.median(per[k])) for k in PARTS},
                   "total_ms": 1e3 * float(np.median(total)), "frames_per_s": 1.0 / float(np.median(total)),
                   "cpu_ms": 1e3 * float(np.median(times["cpu"]))}
            by_path[path] = row
            rows.append(row)
        if "reference" in by_path:
            fast, slow = by_path["compiled"], by_path["reference"]
            fast["speedup"] = {k: slow[f"{k}_ms"] / max(fast[f"{k}_ms"], 1e-9) for k in (*PARTS, "total", "cpu")}
    return rows
