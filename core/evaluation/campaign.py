"""An evaluation campaign: run cases through an executor, resume from per-case files, write the report."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from rodforesight.core.cases import InsertionCase
from rodforesight.core.config import RunConfig, write_run_manifest
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.jobs import EpisodeJob, episode_job
from rodforesight.core.evaluation.report import plot_errors, table, write_snapshots
from rodforesight.core.evaluation.summary import summarise
from rodforesight.core.files import FileCheckError, read_text_checked
from rodforesight.core.inputs import digest, inputs_hash, physics
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import check_components
from rodforesight.core.rollout.executors import is_failure, make_executor
from rodforesight.core.rollout.runner import EpisodeResult, StepRecord
from rodforesight.core.rollout.trace import save_trace
from rodforesight.core.weights import controller_weights

PROVENANCE = "provenance"
_RESULT_KEYS = frozenset(f.name for f in fields(EpisodeResult)) - {"snapshots"} | {
    "success", "handoff_radial_mm", "handoff_tilt_deg"}


def case_inputs_hash(case: InsertionCase, config: dict) -> str:
    """sha256 of what determines a case's result: the case's content, the physics of the config and the
    content of the weight files its Stage 2 policy and world model load (new weights at the same path run
    again; a config whose components load none keeps the hash it always had)."""
    weights = controller_weights(get_registry(), config.get("stage2"), config.get("world_model"))
    return inputs_hash(case.to_dict(), config, weights=weights)


def result_record(result: EpisodeResult, inputs: str) -> dict[str, Any]:
    """The per-case JSON: the result, plus the hash of its inputs and of its own content."""
    d = result.to_dict()
    d[PROVENANCE] = {"inputs": inputs, "content": digest(d)}
    return d


class ResultFileError(UserError):
    """A per-case result file that cannot be trusted (unreadable, edited, forged or mislabelled)."""


def load_result_record(path: Path, case_id: str) -> tuple[EpisodeResult, str]:
    """A per-case result and the inputs hash it was made from; :class:`ResultFileError` naming the file
    when its content does not match its recorded hash, it has unknown keys or belongs to another case."""
    hint = "delete it to re-run the case"
    try:
        d = json.loads(read_text_checked(path, "result file"))
    except (FileCheckError, ValueError) as exc:
        raise ResultFileError(f"{path}: not a readable result file ({exc}); {hint}") from None
    if not isinstance(d, dict) or not isinstance(d.get(PROVENANCE), dict):
        raise ResultFileError(f"{path}: no provenance record (not written by this version); {hint}")
    prov = d.pop(PROVENANCE)
    if digest(d) != prov.get("content"):
        raise ResultFileError(f"{path}: content does not match its recorded hash (edited or forged); {hint}")
    extra = sorted(set(d) - _RESULT_KEYS)
    if extra:
        raise ResultFileError(f"{path}: unknown key {extra[0]!r}; {hint}")
    if d.get("case_id") != case_id:
        raise ResultFileError(f"{path}: holds case {d.get('case_id')!r}, expected {case_id!r}; {hint}")
    try:
        steps = [StepRecord(**s) for s in d.pop("steps", [])]
        for k in ("success", "handoff_radial_mm", "handoff_tilt_deg"):
            d.pop(k, None)
        return EpisodeResult(**d, steps=steps), str(prov.get("inputs"))
    except TypeError as exc:
        raise ResultFileError(f"{path}: malformed result ({exc}); {hint}") from None


def is_infrastructure_error(result: EpisodeResult) -> bool:
    """True for a result recorded because the job could not run (worker died, raised): re-run on resume."""
    return bool(result.failure) and result.failure.startswith("error:")


def write_view(result: EpisodeResult, trace: dict, out: Path, config: dict) -> Path:
    """A case's trace (``traces/ID.npz``) and its Rerun recording (``view/ID.rrd``); the recording's path."""
    from rodforesight.core.evaluation.viewer import write_recording

    save_trace(trace, out / "traces" / f"{result.case_id}.npz")
    return write_recording(result.to_dict(), trace, out / "view" / f"{result.case_id}.rrd", config)


def evaluate(cases: Sequence[InsertionCase], cfg: RunConfig, out: Path, command: str,
             snapshots: bool = False, progress: bool = True,
             view: bool = False) -> tuple[list[EpisodeResult], dict[str, Any]]:
    """Run every case and write per-case JSON and the summary.

    ``view``: also write each case's trace (``traces/ID.npz``) and its Rerun recording (``view/ID.rrd``,
    :mod:`rodforesight.core.evaluation.viewer`); a case kept from an earlier run without a trace runs again
    so that it gets one (with the same result).

    Resumes: a case whose result file exists is kept when the file's content matches its hash and it was
    made from the same inputs (case content and config); a case whose inputs differ, or whose result is an
    infrastructure error (``failure`` starting with ``error:``, e.g. a worker that died), is re-run; a file
    whose content does not match (edited, forged, unknown keys, another case) stops the run with
    :class:`ResultFileError` naming it, before anything runs. Every component the configuration names is
    built once here before the first case is dispatched (:func:`check_components`): one that cannot be
    built stops the run with a ``ComponentError`` and no case starts.
    """
    if not cases:
        raise UserError("no cases to evaluate (the case set is empty)")
    ids = [c.id for c in cases]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise UserError(f"case id {dup!r} appears twice in the case set")
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "config.json"
    if manifest.exists() and physics(json.loads(manifest.read_text()).get("config", {})) != physics(cfg.to_dict()):
        raise UserError(f"{str(out)!r} holds results of a different configuration; resume only with the same "
                         f"config, or write to a new folder")
    per_case = out / "cases"
    config = cfg.to_dict()
    inputs = {c.id: case_inputs_hash(c, config) for c in cases}
    done: dict[str, EpisodeResult] = {}
    for c in cases:
        path = per_case / f"{c.id}.json"
        if path.exists():
            res, made_from = load_result_record(path, c.id)
            traced = not view or (out / "traces" / f"{c.id}.npz").exists()
            if made_from == inputs[c.id] and not is_infrastructure_error(res) and traced:
                done[c.id] = res
    if view:
        from rodforesight.core.evaluation.viewer import require_rerun

        require_rerun()  # before anything runs
    todo = [c for c in cases if c.id not in done]
    if todo:
        check_components(cfg, todo[0].diameter_mm)
    write_run_manifest(out, cfg, command, cases=[c.id for c in cases])
    per_case.mkdir(exist_ok=True)
    jobs = [EpisodeJob(c.to_dict(), config, True, snapshots, keep_trace=view) for c in todo]
    errors: dict[str, str] = {}
    with make_executor(cfg.executor) as ex:
        for i, res in ex.imap_unordered(episode_job, jobs, desc="cases", progress=progress):
            case = todo[i]
            if is_failure(res):
                errors[case.id] = res.describe()
                res = EpisodeResult(case.id, case.material, failure=f"error: {res.error_type}: {res.message}")
            record = json.dumps(result_record(res, inputs[case.id]), indent=1) + "\n"
            tmp = per_case / f".{case.id}.json.tmp"
            tmp.write_text(record)
            tmp.replace(per_case / f"{case.id}.json")  # atomic: a killed run never leaves half a file
            trace = res.snapshots.pop("trace", None)
            if trace is not None:
                write_view(res, trace, out, config)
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
