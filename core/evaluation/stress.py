"""Fault injection over every backend and the job/data machinery: ``rodforesight stress``.

Each fault is tried many times and every try lands in exactly one outcome:

- **clear error**: refused with one clear message (a ``ValueError``-family error or exit status 2);
- **recorded failure**: the run went on and the fault is on record (a step with ``converged=False`` and a
  reason, a job recorded as ``WorkerDied``, a damaged trajectory named by ``verify``);
- **ok**: nothing to record (a finite action that stepped, a retried job that completed exactly);
- **crash**: any other exception, a traceback or an exit status other than the expected one;
- **NaN state**: a converged step whose state holds NaN or inf;
- **data lost**: a damaged file accepted silently, or a job result missing or different.

Faults: actions (NaN, inf, huge, alternating extremes, random in-bound) stepped on each backend from
near the holder face and in contact, clipped to the Stage 2 bounds as the env does for the finite ones
(NaN and inf go through unclipped: the env passes them to the backend to record); invalid frames (a
segmenter that loses track every frame) through the env; forced solver failures (the band driven 80 mm
into the holder at once: a recorded failure, or, under a force-limited robot, a recorded stop at its limit);
killed workers on the process pool; corrupted case files, per-case result files and data-set chunks. Also the
rate of non-converged in-bound steps per backend.
"""

from __future__ import annotations

import io
import json
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.cases import InsertionCase
from rodforesight.core.errors import UserError
from rodforesight.core.task import TaskSpec

__all__ = ["ACTION_FAULTS", "FaultRow", "StressReport", "run_stress", "table"]

ACTION_FAULTS = ("nan", "inf", "huge", "alternating", "random in-bound")
_SHARE = {"nan": 0.02, "inf": 0.02, "huge": 0.08, "alternating": 0.13, "random in-bound": 0.75}
#: tip 2 mm in front of the holder face, centred, small tilt: every push ends in contact within a few steps
NEAR_FACE = InsertionCase("stress-face", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (0.2, -0.1, -2.0, 0.5, -0.3), 11)
WALL = InsertionCase("stress-wall", "aisi304", 4.0, 2, (0.0, 0.0, 0.0), (10.0, 0.0, -1.0, 0.0, 0.0), 1)
EPISODE = 40  # steps before a fresh reset at the face


@dataclass
class FaultRow:
    """Outcome counts of one fault on one target (a backend, the executor, a file kind)."""

    fault: str
    target: str
    tries: int = 0
    ok: int = 0
    clear_errors: int = 0
    recorded_failures: int = 0
    crashes: int = 0
    nan_states: int = 0
    data_lost: int = 0
    notes: list[str] = field(default_factory=list)

    def note(self, text: str) -> None:
        """Keep the first few crash / loss descriptions."""
        if len(self.notes) < 3:
            self.notes.append(text)


@dataclass
class StressReport:
    """Every row, totals, and the per-backend non-converged rate of in-bound steps."""

    rows: list[FaultRow]
    nonconverged_in_bound: dict[str, dict[str, float]]
    wall_s: float

    def totals(self) -> dict[str, int]:
        """Sums over all rows."""
        keys = ("tries", "ok", "clear_errors", "recorded_failures", "crashes", "nan_states", "data_lost")
        return {k: sum(getattr(r, k) for r in self.rows) for k in keys}

    def steps(self) -> int:
        """Physics steps tried (action faults, invalid frames and forced failures)."""
        return sum(r.tries for r in self.rows if r.target not in ("executor", "files", "store"))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        return {"rows": [asdict(r) for r in self.rows], "totals": self.totals(), "steps": self.steps(),
                "nonconverged_in_bound": self.nonconverged_in_bound, "wall_s": self.wall_s}


def _finite(backend: Any, state: Any) -> bool:
    g = backend.geometry(state)
    return bool(np.all(np.isfinite(g.g)) and np.all(np.isfinite(g.centreline)))


def _action(fault: str, rng: np.random.Generator, k: int, task: TaskSpec) -> np.ndarray:
    lo, hi = task.stage2.bounds.low_array, task.stage2.bounds.high_array
    if fault == "nan":
        a = rng.uniform(lo, hi)
        a[rng.integers(6)] = np.nan
        return a
    if fault == "inf":
        a = rng.uniform(lo, hi)
        a[rng.integers(6)] = np.inf if rng.random() < 0.5 else -np.inf
        return a
    if fault == "huge":
        return task.stage2.bounds.clip(rng.choice([-1.0, 1.0], 6) * 10.0 ** rng.uniform(3, 300, 6))[0]
    if fault == "alternating":
        return np.where(np.arange(6) % 2 == k % 2, hi, lo)
    return rng.uniform(lo, hi)


def stress_backend(name: str, steps: int, seed: int = 0, registry: Any = None,
                   task: TaskSpec | None = None) -> list[FaultRow]:
    """``steps`` action-fault steps on one backend (shares as in ``_SHARE``), then forced solver failures;
    ``task`` (default: the default task, its force-limited robot included) goes to the backend."""
    from rodforesight.core.registry import get_registry

    reg = registry or get_registry()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        backend = reg.create_from("backends", name, slot="backend", task=task)
    task = backend.task
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    rows = {f: FaultRow(f, name) for f in ACTION_FAULTS}
    counts = {f: max(1, int(round(steps * s))) for f, s in _SHARE.items()}
    plan = [f for f, n in counts.items() for _ in range(n)]
    rng.shuffle(plan)
    start = backend.reset(NEAR_FACE)
    state, age = start, 0
    for k, fault in enumerate(plan):
        row = rows[fault]
        row.tries += 1
        a = _action(fault, rng, k, task)
        try:
            new, info = backend.step(state, a, task.stage2.dt_s)
        except Exception as exc:  # noqa: BLE001 - the contract says never; count it
            row.crashes += 1
            row.note(f"{type(exc).__name__}: {exc}"[:200])
            state, age = start, 0
            continue
        if not info.converged:
            row.recorded_failures += int(bool(info.reason))
            row.crashes += int(not info.reason)
            if not info.reason:
                row.note("non-converged step without a reason")
        elif not _finite(backend, new):
            row.nan_states += 1
            row.note(f"NaN state after {a.tolist()}")
            state, age = start, 0
            continue
        else:
            row.ok += 1
            state = new
        age += 1
        if age >= EPISODE or backend.geometry(state).g[2] > 15.0:
            state, age = start, 0
    forced = FaultRow("forced solver failure", name)
    wall = backend.reset(WALL)
    for _ in range(3):
        forced.tries += 1
        try:
            out, info = backend.step(wall, np.array([0.0, 80.0, 0.0, 0.0, 0.0, 0.0]))
        except Exception as exc:  # noqa: BLE001
            forced.crashes += 1
            forced.note(f"{type(exc).__name__}: {exc}"[:200])
            continue
        if info.converged and info.limited and info.reason and info.executed_fraction < 1.0:
            forced.ok += 1  # a force-limited arm stops where the rod meets the holder: a recorded stop
        elif info.converged or not info.reason:
            forced.crashes += 1
            forced.note("an impossible step was not reported as a failure")
        elif not np.array_equal(backend.geometry(out).centreline, backend.geometry(wall).centreline):
            forced.data_lost += 1
            forced.note("a failed step did not return the committed state")
        else:
            forced.recorded_failures += 1
    return [*rows.values(), forced]


def stress_invalid_frames(steps: int, seed: int = 0) -> FaultRow:
    """Env steps with a segmenter that loses track on every frame: the recovery budget, never a crash."""
    from rodforesight.core.rollout.env import InsertionEnv

    row = FaultRow("invalid frames", "env (cosserat)")
    env = InsertionEnv(segmenter="noisy", segmenter_options={"lose_prob": 1.0, "max_lost_frames": 1},
                       resolution=16, stage=2)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed, options={"case": NEAR_FACE})
    for _ in range(steps):
        row.tries += 1
        try:
            obs, reward, term, trunc, info = env.step(rng.uniform(env.stage_spec.bounds.low_array,
                                                                  env.stage_spec.bounds.high_array))
        except Exception as exc:  # noqa: BLE001
            row.crashes += 1
            row.note(f"{type(exc).__name__}: {exc}"[:200])
            env.reset(seed=seed, options={"case": NEAR_FACE})
            continue
        if not np.all(np.isfinite(info["g"])):
            row.nan_states += 1
        elif term or trunc:
            row.recorded_failures += int(bool(info["failure"]) or bool(info["success"]))
            row.crashes += int(not (info["failure"] or info["success"]))
            env.reset(seed=seed, options={"case": NEAR_FACE})
        else:
            row.ok += 1
    return row


def stress_workers(tries: int = 2) -> list[FaultRow]:
    """Process-pool runs with a worker that dies once (retried: exact results) and one that always dies
    (recorded as ``WorkerDied``); any other result missing or different is data lost."""
    from rodforesight.core.rollout.executors import ProcessExecutor, SerialExecutor, probe_job

    once, always = FaultRow("killed worker (once)", "executor"), FaultRow("killed worker (always)", "executor")
    with tempfile.TemporaryDirectory() as tmp, ProcessExecutor(workers=2) as ex:
        for t in range(tries):
            marker = os.path.join(tmp, f"crashed-{t}")
            jobs = [{"seed": i, "crash_once": marker if i == 1 else None, "crash": i == 3} for i in range(5)]
            want = SerialExecutor().map(probe_job, [{"seed": i} for i in range(5)], progress=False)
            try:
                got = ex.map(probe_job, jobs, progress=False)
            except Exception as exc:  # noqa: BLE001
                for row in (once, always):
                    row.tries += 1
                    row.crashes += 1
                    row.note(f"{type(exc).__name__}: {exc}"[:200])
                continue
            for row, i in ((once, 1), (always, 3)):
                row.tries += 1
                r = got[i]
                if i == 3:
                    if getattr(r, "error_type", None) == "WorkerDied":
                        row.recorded_failures += 1
                    else:
                        row.crashes += 1
                        row.note(f"job {i}: {r!r}"[:200])
                elif isinstance(r, dict) and r["sum"] == want[i]["sum"]:
                    row.ok += 1
                else:
                    row.data_lost += 1
                    row.note(f"job {i}: {r!r}"[:200])
            bystanders = [i for i in (0, 2, 4) if not (isinstance(got[i], dict) and got[i]["sum"] == want[i]["sum"])]
            if bystanders:
                once.data_lost += len(bystanders)
                once.note(f"bystander jobs {bystanders} lost")
    return [once, always]


Cli = Callable[[list[str]], int]


def _run_cli(cli: Cli, argv: Sequence[str]) -> tuple[int, str]:
    """``cli(argv)`` (the ``rodforesight`` entry point, given by the command layer) with stdout dropped
    and stderr captured; argparse's ``SystemExit`` becomes its exit status."""
    err = io.StringIO()
    with redirect_stdout(io.StringIO()), redirect_stderr(err):
        try:
            rc = cli(list(argv))
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 2
    return rc, err.getvalue()


def _library_cli(argv: Sequence[str]) -> int:
    """Without the command layer: the same file checks as ``cases validate FILE`` (exit 2 on a clear error)."""
    from rodforesight.core.cases import cases_from_obj
    from rodforesight.core.files import load_json_checked

    path = argv[-1] if argv[0] == "cases" else argv[argv.index("--cases") + 1]
    try:
        if not cases_from_obj(load_json_checked(path, "case file"), source=path):
            raise UserError(f"case file {path!r} holds no cases")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _expect_clear(row: FaultRow, argv: Sequence[str], cli: Cli) -> None:
    row.tries += 1
    try:
        rc, err = _run_cli(cli, argv)
    except Exception as exc:  # noqa: BLE001
        row.crashes += 1
        row.note(f"{' '.join(argv)}: {type(exc).__name__}: {exc}"[:200])
        return
    lines = [x for x in err.splitlines() if x.strip()]
    if rc == 2 and len(lines) == 1 and "Traceback" not in err:
        row.clear_errors += 1
    elif rc == 0:
        row.data_lost += 1
        row.note(f"{' '.join(argv)}: accepted silently")
    else:
        row.crashes += 1
        row.note(f"{' '.join(argv)}: exit {rc}: {err[-200:]}")


def stress_files(seed: int = 0, cli: Cli | None = None) -> list[FaultRow]:
    """Corrupted case files (through ``cli``, the ``rodforesight`` entry point, when given), per-case
    result files (evaluate's resume) and data-set chunks."""
    from rodforesight.core.evaluation import campaign
    from rodforesight.core.rollout.runner import EpisodeResult

    rng = np.random.default_rng(seed)
    cases_row, results_row, store_row = (FaultRow("corrupted case file", "files"),
                                         FaultRow("edited result file", "files"), FaultRow("damaged chunk", "store"))
    good = (Path(__file__).resolve().parents[1] / "resources" / "cases" / "in_distribution.json").read_text()
    run = cli or _library_cli
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        variants: dict[str, Callable[[Path], None]] = {
            "random": lambda p: p.write_bytes(rng.bytes(2048)),
            "deep": lambda p: p.write_text("[" * 100_000 + "]" * 100_000),
            "truncated": lambda p: p.write_text(good[: len(good) // 2]),
            "empty": lambda p: p.write_text('{"meta": {}, "cases": []}'),
            "directory": lambda p: p.mkdir(),
            "bad field": lambda p: p.write_text(good.replace('"seed": ', '"seed": -', 1)),
        }
        for name, make in variants.items():
            path = d / f"cases-{name.replace(' ', '_')}"
            make(path)
            for argv in (["cases", "validate", str(path)], ["evaluate", "--cases", str(path), "--out", str(d / "o")]):
                _expect_clear(cases_row, argv, run)
        # per-case result files: edit, extra key, mislabel, garbage -> refused naming the file
        case = InsertionCase.from_dict(json.loads(good)["cases"][0])
        inputs = campaign.case_inputs_hash(case, {})
        record = campaign.result_record(EpisodeResult(case.id, case.material, stage1_success=True), inputs)
        edits: dict[str, Callable[[dict], Any]] = {
            "flipped": lambda r: r.update(stage1_success=False),
            "extra key": lambda r: r.update(bogus=1),
            "mislabelled": lambda r: r.update(case_id="other"),
        }
        for name, edit in edits.items():
            r = json.loads(json.dumps(record))
            edit(r)
            path = d / f"result-{name.replace(' ', '_')}.json"
            path.write_text(json.dumps(r))
            results_row.tries += 1
            try:
                campaign.load_result_record(path, case.id)
                results_row.data_lost += 1
                results_row.note(f"{name} result accepted")
            except campaign.ResultFileError as exc:
                results_row.clear_errors += int(str(path) in str(exc))
                results_row.crashes += int(str(path) not in str(exc))
            except Exception as exc:  # noqa: BLE001
                results_row.crashes += 1
                results_row.note(f"{type(exc).__name__}: {exc}"[:200])
        _stress_store(d, rng, store_row, cli)
    return [cases_row, results_row, store_row]


def _stress_store(d: Path, rng: np.random.Generator, row: FaultRow, cli: Cli | None, tries: int = 6) -> None:
    from rodforesight.core.data.store import DemoStore

    for t in range(tries):
        path = d / f"store-{t}.zarr"
        with DemoStore.create(path, {}, frame_shape=(8, 8), horizon=4, chunk_rows=4) as store:
            for k in range(5):
                n = 3
                store.append_trajectory(f"traj-{k}", {
                    "frames": rng.integers(0, 4, (n, 2, 2, 8, 8)), "actions": rng.uniform(-1, 1, (n, 4, 6)),
                    "g": rng.normal(size=(n, 5)), "phase": 0, "split": "train", "case_id": f"c{k}", "traj_index": k})
        chunks = sorted(p for p in (path / ("frames", "actions", "g")[t % 3] / "c").rglob("*") if p.is_file())
        victim = chunks[int(rng.integers(len(chunks)))]
        if t % 2:
            victim.unlink()
        else:
            victim.write_bytes(rng.bytes(64))
        row.tries += 1
        try:
            with DemoStore.open(path) as store:
                damaged = store.damaged()
        except Exception as exc:  # noqa: BLE001
            row.crashes += 1
            row.note(f"{type(exc).__name__}: {exc}"[:200])
            continue
        if damaged:
            row.recorded_failures += 1
            rc, err = _run_cli(cli, ["data", "verify", str(path)]) if cli else (1, "")
            if rc != 1:
                row.crashes += 1
                row.note(f"data verify exit {rc}: {err[-200:]}")
        else:
            row.data_lost += 1
            row.note(f"damage to {victim.relative_to(path)} went unnoticed")


def run_stress(steps: int = 10_000, backends: Sequence[str] | None = None, seed: int = 0,
               shares: dict[str, float] | None = None, workers: bool = True,
               progress: Callable[[str], None] | None = None, cli: Cli | None = None,
               task: TaskSpec | None = None) -> StressReport:
    """Everything above; the backends get ``task`` (default: the default task). ``steps`` physics steps in
    all, split over ``backends`` by ``shares`` (default: the native backend 90 %, the others the rest
    equally; MuJoCo and Exudyn run 10-100 ms a step). ``cli`` is the ``rodforesight`` entry point
    (``main``) for the file faults that go through commands; without it they go through the same library
    checks."""
    from rodforesight.core.registry import get_registry

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        names = list(backends or get_registry().names("backends"))
    if not names:
        raise UserError("no backends to stress")
    if shares is None:
        others = [n for n in names if n != "cosserat"]
        shares = {n: (0.9 if n == "cosserat" else 0.1 / len(others)) if "cosserat" in names and others
                  else 1.0 / len(names) for n in names}
    say = progress or (lambda text: None)
    rows: list[FaultRow] = []
    frames = max(10, steps // 100)
    for name in names:
        n = max(len(ACTION_FAULTS), int(round((steps - frames) * shares.get(name, 0.0))))
        say(f"{name}: {n} steps")
        rows += stress_backend(name, n, seed, task=task)
    say(f"invalid frames: {frames} env steps")
    rows.append(stress_invalid_frames(frames, seed))
    if workers:
        say("killed workers")
        rows += stress_workers()
    say("corrupted files")
    rows += stress_files(seed, cli)
    rate = {}
    for r in rows:
        if r.fault == "random in-bound":
            rate[r.target] = {"steps": r.tries, "nonconverged": r.recorded_failures,
                              "rate": r.recorded_failures / max(1, r.tries)}
    return StressReport(rows, rate, time.perf_counter() - t0)


def table(report: StressReport) -> str:
    """The Markdown table, the totals and the in-bound non-converged rates."""
    head = ("fault", "target", "tries", "clear errors", "recorded failures", "ok", "crashes", "NaN states",
            "data lost")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in report.rows:
        lines.append(f"| {r.fault} | {r.target} | {r.tries} | {r.clear_errors} | {r.recorded_failures} | {r.ok} | "
                     f"{r.crashes} | {r.nan_states} | {r.data_lost} |")
    t = report.totals()
    lines.append(f"| **all** | | {t['tries']} | {t['clear_errors']} | {t['recorded_failures']} | {t['ok']} | "
                 f"{t['crashes']} | {t['nan_states']} | {t['data_lost']} |")
    lines.append("")
    lines.append(f"{report.steps()} physics steps, {report.wall_s:.0f} s wall")
    for name, v in report.nonconverged_in_bound.items():
        lines.append(f"non-converged in-bound Stage 2 steps near the face and in contact, {name}: "
                     f"{v['nonconverged']} / {v['steps']} ({100 * v['rate']:.2f} %)")
    notes = [f"- {r.fault} / {r.target}: {n}" for r in report.rows for n in r.notes]
    if notes:
        lines += ["", "notes:", *notes]
    return "\n".join(lines)
