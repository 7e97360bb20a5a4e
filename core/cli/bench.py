"""``rodforesight bench physics|decision|perception``: the wall time of a control's three costs.

``physics`` times one 50 ms control, free and in hole contact, on any backend.

Works through the RodBackend interface alone (reset / step / step_batch), so every registered backend
is measured the same way. Each figure is the median of ``--repeats`` timed runs of the same committed
transition (states are values, so the same transition can be replayed).
"""

from __future__ import annotations

import argparse
import json

from rodforesight.core.cli.arguments import (
    add_case_args,
    add_config_args,
    cases_from_args,
    config_from_args,
    nonneg_int,
    positive_int,
)
from rodforesight.core.errors import UserError
from rodforesight.core.physics.benchmark import (
    bench_backend,
)
from rodforesight.core.specs import parse_assignments


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``bench`` with its ``physics`` action."""
    p = sub.add_parser("bench", help="benchmarks")
    s = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = s.add_parser("physics", help="wall time per 50 ms control, free and with contact; batch vs sequential")
    b.add_argument("--backends", default="cosserat", help="comma-separated registered backend names")
    b.add_argument("--repeats", type=positive_int, default=7, help="timed repeats per figure (median reported)")
    b.add_argument("--batch", type=positive_int, default=8, help="batch size for batch vs sequential")
    b.add_argument(
        "--robustness",
        type=nonneg_int,
        default=0,
        metavar="H",
        help="also roll 8 branches × H controls of random Stage 2 actions from the contact state "
        "and count nonconverged transitions (0: skip)",
    )
    b.add_argument(
        "--near-entry",
        type=nonneg_int,
        default=0,
        metavar="H",
        help="also roll 8 branches × H controls of random Stage 2 actions from each of six near-entry "
        "starts (the rod end at first touch of the entry) and count nonconverged transitions (0: skip)",
    )
    b.add_argument("--rod-end", choices=("flat", "chamfer", "hemisphere"),
                   help="task.rod.end.shape for this run (default: the task's, flat)")
    b.add_argument("--robot-modes", default="limited",
                   help="comma-separated task.robot.mode values, each measured in this run (default limited; "
                   "e.g. limited,displacement)")
    b.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="a backend option (JSON value), e.g. --option timestep=1e-4; repeatable")
    b.add_argument("--json", action="store_true", help="print the same figures as JSON")
    b.set_defaults(func=run)
    d = s.add_parser("decision", help="wall time of one Stage 2 decision (8 proposals x 20 DDIM steps) and "
                     "training samples/s, per profile and thread count")
    d.add_argument("--policy", default="diffusion", help="registered policy with a training hook")
    d.add_argument("--profiles", default="compact,paper", help="comma-separated network profiles")
    d.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    d.add_argument("--repeats", type=positive_int, default=11, help="timed decisions per figure (median reported)")
    d.add_argument("--train-steps", type=nonneg_int, default=5, help="timed training steps per figure (0: skip)")
    d.add_argument("--world-models", default="gru", help="comma-separated registered world models with a "
                   "training hook to time inside the decision (8 chunks x 16 actions; empty: none)")
    d.add_argument("--json", action="store_true", help="print the same figures as JSON")
    d.set_defaults(func=run_decision)
    v = s.add_parser("perception", help="wall time per observation of rendering, sensing, segmentation and "
                     "the geometry estimate, per sensing profile")
    add_config_args(v)
    add_case_args(v)
    v.add_argument("--limit", type=positive_int, default=10, help="first N cases (10); two frames each")
    v.add_argument("--repeats", type=positive_int, default=5, help="consecutive frames per sample (median reported)")
    v.add_argument("--sensing", nargs="+", default=["clean", "realistic"], help="sensing profiles (clean realistic)")
    v.add_argument("--reference", action="store_true", help="also time the reference (pure numpy/scipy) path of "
                   "a source checkout on the same frames, and print the speed-up")
    v.add_argument("--cpu", type=nonneg_int, help="pin the benchmark to this CPU (one core)")
    v.add_argument("--json", action="store_true", help="print the same figures as JSON")
    v.set_defaults(func=run_perception)


def run(args: argparse.Namespace) -> int:
    """Measure each backend; a backend that cannot run gets an error row."""
    if args.repeats < 1 or args.batch < 1:
        raise UserError(f"--repeats={args.repeats} and --batch={args.batch} must be >= 1")
    options = parse_assignments(args.option, "--option")
    from dataclasses import replace

    from rodforesight.core.cli.arguments import robot_tasks
    from rodforesight.core.learning.benchmark import cpu_model, load_average
    from rodforesight.core.task import RodEndSpec, TaskSpec

    t = TaskSpec()
    if args.rod_end:
        t = replace(t, rod=replace(t.rod, end=RodEndSpec(shape=args.rod_end)))
    tasks = robot_tasks(args.robot_modes, "--robot-modes", t)
    rows = []
    for name in [n.strip() for n in args.backends.split(",") if n.strip()]:
        for mode, task in tasks.items():
            try:
                row = bench_backend(name, args.repeats, args.batch, args.robustness, args.near_entry, task,
                                    **options)
            except Exception as exc:  # noqa: BLE001 - one broken backend must not hide the others' figures
                row = {"backend": name, "error": f"{type(exc).__name__}: {exc}"}
            rows.append({**row, "robot_mode": mode})
    cpu, load = cpu_model(), load_average()
    if args.json:
        print(json.dumps({"repeats": args.repeats, "cpu": cpu, "load_average": load, "results": rows}, indent=1))
        return 0 if all("error" not in r for r in rows) else 1
    print(f"median of {args.repeats} runs; one control = 50 ms of simulated time; {cpu}; load average {load}")
    cols = [
        ("free_ms", "free ms"),
        ("contact_ms", "contact ms"),
        ("controls_per_s_contact", "ctrl/s contact"),
        ("real_time_factor_contact", "× real time"),
        ("free_newton_per_step", "Newton free"),
        ("contact_newton_per_step", "Newton contact"),
        ("sequential_ms", f"{args.batch} seq ms"),
        ("batch_ms", f"batch {args.batch} ms"),
        ("batch_speedup", "batch speed-up"),
    ]
    print(f"{'backend':<10}{'robot':<14}" + "".join(f"{h:>16}" for _, h in cols))
    for r in rows:
        if "error" in r:
            print(f"{r['backend']:<10}{r['robot_mode']:<14}  error: {r['error']}")
            continue
        print(f"{r['backend']:<10}{r['robot_mode']:<14}" + "".join(f"{r[k]:>16.3g}" for k, _ in cols))
        if "contact_setup_failed" in r:
            print(f"{'':<10}  note: contact setup stopped early: {r['contact_setup_failed']}")
        print(
            f"{'':<10}  contact points {r['contact_points']}, contact force {r['contact_force_n']:.3g} N, "
            f"batch converged {r['batch_converged']}/{r['batch']}"
        )
        if "robust_transitions" in r:
            print(
                f"{'':<10}  random Stage 2 actions from the contact state: {r['robust_failures']} of "
                f"{r['robust_transitions']} transitions did not converge "
                f"({r['robust_ms_per_batch_step']:.3g} ms per batch step)"
            )
        if "near_entry_transitions" in r:
            print(
                f"{'':<10}  random Stage 2 actions near the entry: {r['near_entry_failures']} of "
                f"{r['near_entry_transitions']} transitions did not converge "
                f"({100 * r['near_entry_failure_rate']:.1f} %, {r['near_entry_ms_per_control']:.3g} ms per control; "
                f"{r['near_entry_limited']} stopped at the robot's limit)"
            )
            for st in r["near_entry_starts"]:
                note = f" (setup: {st['setup']})" if st["setup"] else ""
                print(f"{'':<12}{st['case']}: {st['failures']} of {st['transitions']}, touched after "
                      f"{st['pushes']} pushes{note}")
            for why, n in r["near_entry_reasons"].items():
                print(f"{'':<12}{n} × {why}")
    return 0 if all("error" not in r for r in rows) else 1


def run_decision(args: argparse.Namespace) -> int:
    """Decision latency and training throughput of a learned policy, as a table."""
    from rodforesight.core.learning.benchmark import bench_decision, bench_training, load_average
    from rodforesight.core.registry import get_registry

    if args.repeats < 1 or args.train_steps < 0:
        raise UserError(f"--repeats={args.repeats} must be >= 1 and --train-steps={args.train_steps} >= 0")
    cls = get_registry().load("policies", args.policy)
    if not (hasattr(cls, "build_trainable") and hasattr(cls, "from_model")):
        raise UserError(f"policy {args.policy!r} has no network to benchmark (build_trainable / from_model)")
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    threads = [int(t) for t in args.threads.split(",") if t.strip()]
    rows = []
    for prof in profiles:
        for th in threads:
            row = bench_decision(cls, prof, th, args.repeats)
            if args.train_steps:
                row["train_samples_per_s"] = bench_training(cls, prof, th, args.train_steps)["samples_per_s"]
            rows.append(row)
    from rodforesight.core.learning.benchmark import bench_world_model

    wm_rows = []
    for name in [w.strip() for w in args.world_models.split(",") if w.strip()]:
        wcls = get_registry().load("world_models", name)
        if not (hasattr(wcls, "build_trainable") and hasattr(wcls, "from_net")):
            raise UserError(f"world model {name!r} has no network to benchmark (build_trainable / from_net)")
        for th in threads:
            wm_rows.append({"world_model": name, **bench_world_model(wcls, "compact", th, args.repeats)})
    load = load_average()
    if args.json:
        print(json.dumps({"load_average": load, "results": rows, "world_models": wm_rows}, indent=1))
        return 0
    print(f"one decision = encode 2 x 2 frames + {rows[0]['proposals']} proposals x {rows[0]['steps']} DDIM steps; "
          f"median of {args.repeats}; load average {load}")
    print(f"{'profile':<10}{'params (M)':>12}{'threads':>9}{'decision ms':>13}{'min ms':>9}{'train samples/s':>17}")
    for r in rows:
        tr = f"{r['train_samples_per_s']:.1f}" if "train_samples_per_s" in r else "-"
        print(f"{r['profile']:<10}{r['parameters'] / 1e6:>12.2f}{r['threads']:>9}{r['decision_ms']:>13.1f}"
              f"{r['min_ms']:>9.1f}{tr:>17}")
    if wm_rows:
        print(f"\nworld model inside the decision: {wm_rows[0]['chunks']} chunks x {wm_rows[0]['horizon']} actions")
        print(f"{'world model':<14}{'params (M)':>12}{'threads':>9}{'predict ms':>12}{'min ms':>9}")
        for r in wm_rows:
            print(f"{r['world_model']:<14}{r['parameters'] / 1e6:>12.2f}{r['threads']:>9}{r['predict_ms']:>12.2f}"
                  f"{r['min_ms']:>9.2f}")
    return 0


def _reference_paths() -> dict:
    """The reference observation path of a source checkout (``tests/support/perception_reference``)."""
    import sys
    from pathlib import Path

    support = Path(__file__).resolve().parents[2] / "tests" / "support"
    if not (support / "perception_reference").is_dir():
        raise UserError("--reference needs a source checkout: tests/support/perception_reference is not here")
    sys.path.insert(0, str(support))
    from perception_reference import estimate, render, segment, sensing

    def render_frames(renderer, geometry, offset):
        scene = renderer.scene(geometry, offset)
        side, wrist = (render.render_view(cam, scene) for cam in renderer.cameras(scene))
        return sensing.Frames(side=side, wrist=wrist, time_s=float(geometry.time_s),
                             extras={"gripper_position": scene.gripper_position.copy(),
                                     "gripper_rotation": scene.gripper_rotation.copy()})

    return {"render": render_frames, "sensed": sensing.SensedSegmenter, "segmenter": segment.NoisySegmenter,
            "estimator": estimate.GeometryEstimator}


def run_perception(args: argparse.Namespace) -> int:
    """Per-observation perception cost (render, sensing, segment, estimate, total) per sensing profile."""
    import os

    from rodforesight.core.evaluation.perception import PARTS, bench_perception
    from rodforesight.core.learning.benchmark import cpu_model, load_average

    cfg = config_from_args(args)
    cases = cases_from_args(args, cfg.task.material_names())[: args.limit]
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    reference = _reference_paths() if args.reference else None
    rows = bench_perception(cfg, cases, args.repeats, args.sensing, reference=reference)
    load, cpu = load_average(), cpu_model()
    if args.json:
        print(json.dumps({"cpu": cpu, "pinned_cpu": args.cpu, "load_average": load,
                          "resolution": cfg.perception.resolution, "results": rows}, indent=1))
        return 0
    print(f"one observation = both views at {cfg.perception.resolution} px, segmenter {cfg.segmenter.type!r}; "
          f"median of {rows[0]['frames']} observations; {cpu}"
          f"{'' if args.cpu is None else f', pinned to CPU {args.cpu}'}; load average {load}")
    print(f"{'path':<10}{'sensing':<11}" + "".join(f"{p + ' ms':>13}" for p in PARTS) + f"{'total ms':>10}"
          f"{'cpu ms':>8}{'obs/s':>8}")
    for r in rows:
        print(f"{r['path']:<10}{r['sensing']:<11}" + "".join(f"{r[p + '_ms']:>13.2f}" for p in PARTS)
              + f"{r['total_ms']:>10.2f}{r['cpu_ms']:>8.2f}{r['frames_per_s']:>8.1f}")
    for r in rows:
        if "speedup" in r:
            x = r["speedup"]
            print(f"speed-up over the reference ({r['sensing']}): "
                  + ", ".join(f"{k} {x[k]:.1f}x" for k in (*PARTS, "total", "cpu")))
    return 0
