"""Resuming a demonstration collection safely: what is kept is verified, what cannot be trusted is redone.

A collection folder holds ``demos.zarr`` (the store), ``attempts.jsonl`` (one line per attempt, successes
and failures) and ``summary.json``. On resume:

- the store is verified first (:func:`check_store`): a damaged trajectory stops the run with one error
  naming it and pointing at ``rodforesight data verify DIR --repair``;
- attempts recorded as infrastructure errors (``failure`` starting with ``error:``, e.g. a worker that
  died) are forgotten, so they are attempted again; so are successes whose trajectory is not in the store
  (dropped by a repair, or never committed);
- a committed trajectory whose recorded inputs hash (case content and config) differs from what its index
  makes now is dropped and collected again (:func:`stale_trajectories`).

Attempts run in index order and the collection keeps the first ``wanted`` successes, so an interrupted,
resumed or repaired collection ends with exactly the data set of an uninterrupted one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rodforesight.core.data.store import DemoStore, DemoStoreError, drop_trajectories
from rodforesight.core.inputs import inputs_hash

__all__ = [
    "check_store",
    "collect_inputs_hash",
    "is_infrastructure_error",
    "load_attempts",
    "next_indices",
    "repair_collection",
    "stale_trajectories",
    "store_path",
    "trajectory_key",
]


def trajectory_key(index: int) -> str:
    """The store key of the ``index``-th attempt's trajectory."""
    return f"traj-{index:05d}"


def _index_of(key: str) -> int | None:
    head, _, tail = key.rpartition("-")
    return int(tail) if head == "traj" and tail.isdigit() else None


def collect_inputs_hash(case: dict[str, Any], config: dict[str, Any]) -> str:
    """The inputs hash of a trajectory: the case's content and the config (less where jobs run)."""
    return inputs_hash(case, config)


def is_infrastructure_error(record: dict[str, Any]) -> bool:
    """True for an attempt that could not run (its failure starts with ``error:``): retried on resume."""
    failure = record.get("failure")
    return isinstance(failure, str) and failure.startswith("error:")


def store_path(folder: str | Path) -> Path:
    """The store of a collection or branches folder (``DIR/demos.zarr``, ``DIR/branches.zarr``), or ``DIR``
    itself when it is a store."""
    folder = Path(folder)
    if (folder / "zarr.json").exists():
        return folder
    return folder / "branches.zarr" if (folder / "branches.zarr").exists() else folder / "demos.zarr"


def check_store(store: DemoStore) -> None:
    """Raise :class:`DemoStoreError` naming the first damaged trajectory (and how many) if any is."""
    damaged = store.damaged()
    if damaged:
        key, why = next(iter(damaged.items()))
        raise DemoStoreError(
            f"{str(store.path)!r}: trajectory {key!r} is damaged ({why}); {len(damaged)} damaged in all: run "
            f"'rodforesight data verify {store.path.parent} --repair' to drop them, then collect again"
        )


def load_attempts(path: Path, store: DemoStore) -> dict[int, dict[str, Any]]:
    """Attempts to keep, by index: the log's records less infrastructure errors, less successes whose
    trajectory is not committed, plus a record for every committed trajectory the log lacks (a run
    killed between the commit and the log line). A torn last line is ignored."""
    attempted: dict[int, dict[str, Any]] = {}
    if path.exists():
        lines = path.read_text(errors="replace").splitlines()
        for n, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                index = int(rec["index"])
            except (ValueError, KeyError, TypeError):
                if n == len(lines) - 1:
                    break  # the last line of a killed writer
                raise DemoStoreError(f"{str(path)!r}: line {n + 1} is not an attempt record") from None
            attempted[index] = rec
    for index, rec in list(attempted.items()):
        if is_infrastructure_error(rec) or (rec.get("success") and not store.has(trajectory_key(index))):
            del attempted[index]
    for key in store.keys():
        index = _index_of(key)
        if index is not None and index not in attempted:
            attempted[index] = {"index": index, "success": True, "failure": None, "recovered": True}
    return attempted


def next_indices(attempted: dict[int, Any], count: int, limit: int) -> list[int]:
    """The ``count`` smallest attempt indices below ``limit`` not yet attempted."""
    out: list[int] = []
    for i in range(limit):
        if len(out) >= count:
            break
        if i not in attempted:
            out.append(i)
    return out


def stale_trajectories(store: DemoStore, expected: dict[str, str]) -> list[str]:
    """Committed keys whose recorded inputs hash is set and differs from ``expected[key]``."""
    return [k for k in store.keys() if k in expected and store.inputs_of(k) and store.inputs_of(k) != expected[k]]


def repair_collection(folder: str | Path) -> list[str]:
    """Drop the damaged trajectories of a collection (the next ``collect`` collects them again) and the
    outdated ``summary.json``; the keys dropped."""
    path = store_path(folder)
    with DemoStore.open(path) as store:
        damaged = list(store.damaged())
    dropped = drop_trajectories(path, damaged) if damaged else []
    summary = path.parent / "summary.json"
    if dropped and summary.exists():
        summary.unlink()
    return dropped
