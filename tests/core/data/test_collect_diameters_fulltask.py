"""``collect --diameters`` (the diameter-study set) and ``collect --full-task`` (the one-stage baselines' set),
and the default collection left bit-identical by both. One or two trajectories each (a few seconds apiece
on the native backend)."""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from rodforesight.core.cli.main import main
from rodforesight.core.config import load_config
from rodforesight.core.data.collect import CollectJob, collect_job, demo_case, diameter_of, val_cells
from rodforesight.core.data.store import DemoStore
from rodforesight.core.task import Stage2Spec

NOISE = ['stage2.type="noisy-expert"', "stage2.options.noise=0.15"]  # how runs/demos was collected

# Computed with the code before --diameters / --full-task existed (commit 56d2423).
CASES_DIGEST = "db1f0f120c82415abf922f0f046ae722d6924cf5a051572b4c1869eae6fc6f63"  # demo_case(0, 7, ..., 595)
REFERENCE = {  # index: (overrides, case digest, samples digest, attempt-record digest)
    0: ([], "81badf207c1335ac327f187e7a34e658b46131d4432669cbc01a995c50326757",
        "f38aec03823a949c7807883416f2608a51c26951d650cf6c09e5b50d6db2c5b1",
        "e242335cd40bc455d5eabbcff4ef917b6bc5779086bdd49587bf6d1b51275627"),
    1: (NOISE, "625ac8a9979cf6ed7faf0a41de97ae032c0e22cc39a3da9b653547e1a1735ff9",
        "ef4fc137a7ce3b06fa24d824dd206886a1003d0fd98a5d7cf61ed7b585f1efe2",
        "41274b42c07865efe70fb9189f76931fac1643db069482ef123e377e437f5749"),
}
# content hash of `collect --trajectories 1` (the store made of REFERENCE[0]'s samples)
DEFAULT_STORE_HASH = "sha256:5efeebe8c1f4416c4631716e80310bcf8b0b18927031d41044454dddf3b7ad46"


def digest(obj: dict) -> str:
    """sha256 over a dict of arrays (dtype, shape, bytes) and JSON values, keys sorted."""
    h = hashlib.sha256()
    for k in sorted(obj):
        v = obj[k]
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            h.update(f"{k}|{a.dtype.str}|{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(f"{k}|".encode() + json.dumps(v, sort_keys=True, default=float).encode())
    return h.hexdigest()


def _attempts(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines() if x.strip()]


def _store(out: Path):
    return DemoStore.open(out / "demos.zarr")


# ---------------------------------------------------------------------------------------------- default path
def test_default_cases_unchanged():
    cfg = load_config()
    h = hashlib.sha256()
    for i in range(0, 600, 7):
        h.update(json.dumps(demo_case(i, cfg.cases, cfg.seed).to_dict(), sort_keys=True).encode())
    assert h.hexdigest() == CASES_DIGEST


@pytest.mark.parametrize("index", sorted(REFERENCE))
def test_default_demonstrations_bit_identical(index):
    overrides, case_digest, samples_digest, record_digest = REFERENCE[index]
    cfg = load_config(overrides=overrides)
    case = demo_case(index, cfg.cases, cfg.seed)
    assert digest(case.to_dict()) == case_digest
    res = collect_job(CollectJob(index, case.to_dict(), cfg.to_dict(), val_cells(cfg.cases, cfg.seed)))
    samples = res.pop("samples")
    assert digest(samples) == samples_digest
    assert digest(res) == record_digest


def test_diameter_assignment_is_balanced_and_unconfounded():
    cells = len(load_config().cases.grid)
    ds = [diameter_of(i, cells, [2.0, 4.0, 6.0]) for i in range(9 * cells)]
    assert Counter(ds) == {2.0: 96, 4.0: 96, 6.0: 96}
    for factor in (lambda i: i % 3, lambda i: (i // 3) % 3, lambda i: (i // 9) % cells):
        for level in {factor(i) for i in range(len(ds))}:  # every material, grasp and cell sees all three
            assert set(d for i, d in enumerate(ds) if factor(i) == level) == {2.0, 4.0, 6.0}
    assert [diameter_of(i, cells, [2.0, 6.0]) for i in range(2)] == [2.0, 6.0]


# ---------------------------------------------------------------------------------------------- diameter study
@pytest.fixture(scope="module")
def diameter_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("diam") / "demos-diam"
    assert main(["collect", "--trajectories", "2", "--diameters", "2,6", "--out", str(out)]) == 0
    return out


def test_diameters_recorded_per_trajectory(diameter_set, capsys):
    capsys.readouterr()
    with _store(diameter_set) as store:
        recs = {r.key: r for r in store.records}
        assert store.meta["collect"] == {"diameters": [2.0, 6.0], "full_task": False}
        assert "full_task" not in store.meta
        summary = store.meta["summary"]
        ids = set(store.view().column("case_id"))
    assert {k: r.info["diameter_mm"] for k, r in recs.items()} == {"traj-00000": 2.0, "traj-00001": 6.0}
    assert {k: r.case_id for k, r in recs.items()} == {"traj-00000": "demo-00000-2mm",
                                                       "traj-00001": "demo-00001-6mm"}
    assert ids == {"demo-00000-2mm", "demo-00001-6mm"}  # per sample, through the case id
    assert {r["index"]: r["diameter_mm"] for r in _attempts(diameter_set)} == {0: 2.0, 1: 6.0}
    assert summary["diameters"] == [2.0, 6.0] and summary["full_task"] is False
    assert {k: v["trajectories"] for k, v in summary["by_diameter"].items()} == {"2": 1, "6": 1}
    assert json.loads((diameter_set / "summary.json").read_text())["by_diameter"] == summary["by_diameter"]
    cfg = load_config()
    case = demo_case(1, cfg.cases, cfg.seed, [2.0, 6.0])
    assert case.diameter_mm == 6.0 and case.initial == demo_case(1, cfg.cases, cfg.seed).initial


def test_diameter_set_resumes_and_refuses_other_options(diameter_set, capsys):
    with _store(diameter_set) as store:
        before = store.content_hash()
    lines = len(_attempts(diameter_set))
    assert main(["collect", "--trajectories", "2", "--diameters", "2,6", "--out", str(diameter_set)]) == 0
    assert len(_attempts(diameter_set)) == lines  # nothing attempted again
    with _store(diameter_set) as store:
        assert store.content_hash() == before and store.n_trajectories == 2
    capsys.readouterr()
    for other in ([], ["--diameters", "2,4,6"], ["--full-task"]):
        assert main(["collect", "--trajectories", "2", *other, "--out", str(diameter_set)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "was collected with --diameters 2,6" in err, err
    assert len(_attempts(diameter_set)) == lines


# ---------------------------------------------------------------------------------------------- full task
@pytest.fixture(scope="module")
def full_task_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "demos-full"
    assert main(["collect", "--trajectories", "1", "--full-task", "--out", str(out)]) == 0
    return out


def test_full_task_samples_from_the_first_control_and_inserted(full_task_set):
    with _store(full_task_set) as store:
        meta = store.meta
        (rec,) = store.records
        traj = store.trajectory(rec.key)
    assert meta["full_task"] is True and meta["collect"] == {"diameters": None, "full_task": True}
    assert meta["config"]["stage2"]["type"] == "full-task-expert"
    box = meta["one_stage"]["bounds"]
    assert box == {"low": [-1.0, 0.0, -1.0, -1.0, -1.0, -1.0], "high": [1.0] * 6}
    info = rec.info
    assert info["full_task"] is True and info["diameter_mm"] == 4.0
    # samples start at the first control, from the initial pose, in the expert's approach mode
    assert traj["step"][0] == 0 and info["approach_steps"][0] == 0 and info["approach_samples"] >= 5
    assert np.allclose(traj["g"][0], info["initial"], atol=0.05)
    assert set(np.unique(traj["phase"])) == {0, 1, 2}  # approach samples are outside the hole: transition
    assert np.all(traj["phase"][: info["approach_samples"]] == 0)
    acts = traj["actions"][traj["action_valid"] == 1]
    lo, hi = np.array(box["low"]), np.array(box["high"])
    assert np.all(acts >= lo - 1e-6) and np.all(acts <= hi + 1e-6)
    assert np.abs(acts[:, 1]).max() > 0.5  # the approach moves faster than the Stage 2 bounds allow
    assert Stage2Spec().success(np.asarray(info["final_g"]))  # ends inserted
    (attempt,) = _attempts(full_task_set)
    assert attempt["success"] and attempt["full_task"] and attempt["stage1_steps"] == 0
    assert attempt["stage2_steps"] == info["controls"] <= 260


def test_full_task_set_resumes_and_refuses_other_options(full_task_set, capsys):
    with _store(full_task_set) as store:
        before = store.content_hash()
    assert main(["collect", "--trajectories", "1", "--full-task", "--out", str(full_task_set)]) == 0
    assert len(_attempts(full_task_set)) == 1
    with _store(full_task_set) as store:
        assert store.content_hash() == before
    capsys.readouterr()
    for other in ([], ["--diameters", "2,6"], ["--full-task", "--diameters", "2,6"]):
        assert main(["collect", "--trajectories", "1", *other, "--out", str(full_task_set)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "was collected with --full-task;" in err, err
    assert main(["collect", "--full-task", "--noise", "0.1", "--out", str(full_task_set)]) == 2
    assert "cannot be combined" in capsys.readouterr().err


def test_default_collection_meta_and_hash_unchanged(tmp_path, capsys):
    out = tmp_path / "demos"
    assert main(["collect", "--trajectories", "1", "--out", str(out)]) == 0
    with _store(out) as store:
        assert "collect" not in store.meta and "full_task" not in store.meta
        assert "diameters" not in store.meta["summary"]
        assert store.content_hash() == DEFAULT_STORE_HASH
    assert "diameter_mm" not in _attempts(out)[0]
    capsys.readouterr()
    assert main(["collect", "--trajectories", "1", "--diameters", "4", "--out", str(out)]) == 2
    assert "was collected with the default options" in capsys.readouterr().err
