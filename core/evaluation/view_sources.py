"""What the viewer reads from a run folder: the cases' results, the resolved config and the traces.

A run folder (``rodforesight run`` / ``evaluate``) holds ``config.json`` and ``cases/ID.json``; with
``--view`` also ``traces/ID.npz``. A case without a trace is re-simulated from the recorded config and the
case's content (found by id in the committed case sets), and the re-simulation must reproduce every
recorded step's true g before its trace is used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.cases import InsertionCase, load_cases
from rodforesight.core.config import RunConfig, build
from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.campaign import load_result_record
from rodforesight.core.rollout.trace import load_trace, save_trace

CASE_SETS = Path(__file__).resolve().parents[1] / "resources" / "cases"


@dataclass
class CaseSource:
    """One case of a run: its result file, the run folder it belongs to and where its trace lives."""

    run_dir: Path
    case_id: str

    @property
    def result_path(self) -> Path:
        """The per-case result JSON."""
        return self.run_dir / "cases" / f"{self.case_id}.json"

    @property
    def trace_path(self) -> Path:
        """The trace written with ``--view`` (or by an earlier ``view``)."""
        return self.run_dir / "traces" / f"{self.case_id}.npz"


def case_sources(target: str | Path, case_ids: list[str] | None = None) -> list[CaseSource]:
    """The cases behind ``target``: a run folder (every case, or those of ``case_ids``) or one case JSON
    inside a run folder's ``cases/``; a ValueError naming what is missing."""
    p = Path(target)
    if p.is_file():
        if p.parent.name != "cases" or not (p.parent.parent / "config.json").is_file():
            raise UserError(f"{str(p)!r} is not a case result of a run folder (expected RUN/cases/ID.json beside "
                             "RUN/config.json)")
        if case_ids:
            raise UserError("a case id selects cases of a run folder; a case file names its case already")
        return [CaseSource(p.parent.parent, p.stem)]
    if not p.is_dir():
        raise UserError(f"{str(p)!r} is neither a run folder nor a case result file")
    if not (p / "config.json").is_file():
        raise UserError(f"{str(p)!r} is not a run folder (no config.json; rodforesight run and evaluate write one)")
    found = sorted(f.stem for f in (p / "cases").glob("*.json")) if (p / "cases").is_dir() else []
    if not found:
        raise UserError(f"{str(p)!r} holds no case results (cases/*.json)")
    if case_ids:
        missing = [c for c in case_ids if c not in found]
        if missing:
            raise UserError(f"case {missing[0]!r} is not in {str(p)!r}; it holds {', '.join(found)}")
        found = list(case_ids)
    return [CaseSource(p, c) for c in found]


def run_config(run_dir: Path) -> dict[str, Any]:
    """The resolved configuration a run recorded (plain data)."""
    try:
        doc = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{run_dir / 'config.json'}: not readable ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("config"), dict):
        raise UserError(f"{run_dir / 'config.json'}: holds no resolved config")
    return doc["config"]


def case_result(source: CaseSource) -> dict[str, Any]:
    """The case's result as plain data, checked against its recorded hash."""
    result, _ = load_result_record(source.result_path, source.case_id)
    return result.to_dict()


def find_case(case_id: str) -> list[InsertionCase]:
    """Every committed case with this id (the case sets name their cases apart; a list to be safe)."""
    out = []
    for f in sorted(CASE_SETS.glob("*.json")):
        out += [c for c in load_cases(f) if c.id == case_id]
    return out


def resimulate(source: CaseSource, config: dict[str, Any], result: dict[str, Any]) -> dict[str, np.ndarray]:
    """Run the case again with the run's config, keeping a trace; it must reproduce every recorded step.

    The trace is saved beside the run's others, so the next ``view`` reads it instead.
    """
    from rodforesight.core.evaluation.jobs import run_case

    cfg = build(RunConfig, config)
    candidates = find_case(source.case_id)
    if not candidates:
        raise UserError(f"case {source.case_id!r} of {str(source.run_dir)!r} has no trace and is not a committed "
                         "case; run it again recording its trace (the view option)")
    want = np.array([s["true_g"] for s in result.get("steps") or []], dtype=float)
    for case in candidates:
        again = run_case(case, cfg, trace=True)
        got = np.array([s.true_g for s in again.steps], dtype=float)
        if got.shape == want.shape and np.array_equal(got, want):
            trace = again.snapshots["trace"]
            save_trace(trace, source.trace_path)
            return trace
    raise UserError(f"re-simulating case {source.case_id!r} did not reproduce its recorded steps (another "
                     "machine or code version); run it again recording its trace (the view option)")


def case_trace(source: CaseSource, config: dict[str, Any], result: dict[str, Any]) -> tuple[dict, bool]:
    """The case's trace and whether it had to be re-simulated."""
    if source.trace_path.is_file():
        return load_trace(source.trace_path), False
    return resimulate(source, config, result), True
