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
from demonstration_fingerprints import CASES_DIGEST, REFERENCE, digest, fingerprint

from rodforesight.core.cli.main import main
from rodforesight.core.config import load_config
from rodforesight.core.data.collect import CollectJob, collect_job, demo_case, diameter_of, val_cells
from rodforesight.core.data.store import DemoStore
from rodforesight.core.task import Stage2Spec

FINGERPRINTS = json.loads((Path(__file__).parent / "default_demonstrations.json").read_text())


def assert_fingerprint(got: dict, want: dict, where: str, rel: float = 1e-6, atol: float = 1e-6,
                       kinds: bool = True) -> None:
    """``got`` matches ``want``: exact keys, shapes and integers; float sums to ``rel`` / ``atol``, label
    counts to 1e-4; ``kinds``: the dtype kinds too (a store keeps floats as float32)."""
    assert sorted(got) == sorted(want), where
    for k, w in want.items():
        g = got[k]
        if isinstance(w, dict) and "shape" in w:
            assert g["shape"] == w["shape"] and (not kinds or g["kind"] == w["kind"]), f"{where}: {k}"
            if "labels" in w:
                assert np.allclose(g["labels"], w["labels"], rtol=1e-4, atol=2), f"{where}: {k} labels"
            elif "sum" in w:
                assert g["nan"] == w["nan"], f"{where}: {k} NaNs"
                for s in ("sum", "abs"):
                    assert g[s] == pytest.approx(w[s], rel=rel, abs=atol), f"{where}: {k} {s}"
            else:
                assert g["values"] == w["values"], f"{where}: {k}"
        else:
            assert _approx(g, w), f"{where}: {k}: {g!r} != {w!r}"


def _approx(g, w) -> bool:
    if isinstance(w, dict):
        return isinstance(g, dict) and sorted(g) == sorted(w) and all(_approx(g[k], w[k]) for k in w)
    if isinstance(w, list):
        return isinstance(g, list) and len(g) == len(w) and all(_approx(a, b) for a, b in zip(g, w, strict=True))
    if isinstance(w, float):
        return g == pytest.approx(w, rel=1e-6, abs=1e-6)
    return g == w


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
def test_default_demonstrations_unchanged(index):
    overrides, case_digest = REFERENCE[index]
    cfg = load_config(overrides=overrides)
    case = demo_case(index, cfg.cases, cfg.seed)
    assert digest(case.to_dict()) == case_digest
    res = collect_job(CollectJob(index, case.to_dict(), cfg.to_dict(), val_cells(cfg.cases, cfg.seed)))
    samples = res.pop("samples")
    info = samples.pop("info")
    want = FINGERPRINTS[str(index)]
    assert_fingerprint(fingerprint(samples), want["samples"], f"trajectory {index} samples")
    assert_fingerprint(fingerprint(info), want["info"], f"trajectory {index} info")
    assert_fingerprint(fingerprint(res), want["record"], f"trajectory {index} record")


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
    # two diameters other than the task's 4 mm that Stage 1 hands off reliably (a 2 mm rod is under two side
    # pixels wide at 128 px, and its first attempts may not hand off, which would reorder the trajectories)
    out = tmp_path_factory.mktemp("diam") / "demos-diam"
    assert main(["collect", "--trajectories", "2", "--diameters", "5,6", "--out", str(out)]) == 0
    return out


def test_diameters_recorded_per_trajectory(diameter_set, capsys):
    capsys.readouterr()
    with _store(diameter_set) as store:
        recs = {r.key: r for r in store.records}
        assert store.meta["collect"] == {"diameters": [5.0, 6.0], "full_task": False}
        assert "full_task" not in store.meta
        summary = store.meta["summary"]
        ids = set(store.view().column("case_id"))
    assert {k: r.info["diameter_mm"] for k, r in recs.items()} == {"traj-00000": 5.0, "traj-00001": 6.0}
    assert {k: r.case_id for k, r in recs.items()} == {"traj-00000": "demo-00000-5mm",
                                                       "traj-00001": "demo-00001-6mm"}
    assert ids == {"demo-00000-5mm", "demo-00001-6mm"}  # per sample, through the case id
    assert {r["index"]: r["diameter_mm"] for r in _attempts(diameter_set)} == {0: 5.0, 1: 6.0}
    assert summary["diameters"] == [5.0, 6.0] and summary["full_task"] is False
    assert {k: v["trajectories"] for k, v in summary["by_diameter"].items()} == {"5": 1, "6": 1}
    assert json.loads((diameter_set / "summary.json").read_text())["by_diameter"] == summary["by_diameter"]
    cfg = load_config()
    case = demo_case(1, cfg.cases, cfg.seed, [5.0, 6.0])
    assert case.diameter_mm == 6.0 and case.initial == demo_case(1, cfg.cases, cfg.seed).initial


def test_diameter_set_resumes_and_refuses_other_options(diameter_set, capsys):
    with _store(diameter_set) as store:
        before = store.content_hash()
    lines = len(_attempts(diameter_set))
    assert main(["collect", "--trajectories", "2", "--diameters", "5,6", "--out", str(diameter_set)]) == 0
    assert len(_attempts(diameter_set)) == lines  # nothing attempted again
    with _store(diameter_set) as store:
        assert store.content_hash() == before and store.n_trajectories == 2
    capsys.readouterr()
    for other in ([], ["--diameters", "2,4,6"], ["--full-task"]):
        assert main(["collect", "--trajectories", "2", *other, "--out", str(diameter_set)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "was collected with --diameters 5,6" in err, err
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
    for other in ([], ["--diameters", "5,6"], ["--full-task", "--diameters", "5,6"]):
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
        view = store.view()
        stored = {k: view.column(k) for k in ("frames", "actions", "g", "future_g")}
    want = {k: v for k, v in FINGERPRINTS["0"]["samples"].items() if k in stored}
    # the store keeps float32: sums to float32 precision
    assert_fingerprint(fingerprint(stored), want, "the default store", rel=1e-5, atol=1e-2, kinds=False)
    assert "diameter_mm" not in _attempts(out)[0]
    capsys.readouterr()
    assert main(["collect", "--trajectories", "1", "--diameters", "4", "--out", str(out)]) == 2
    assert "was collected with the default options" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- matched branches
def test_branches_replay_each_trajectory_with_its_own_rod(diameter_set, tmp_path, capsys):
    import shutil

    from rodforesight.policies.diffusion.policy import DiffusionPolicy

    ckpt = tmp_path / "policy" / "best.safetensors"
    ckpt.parent.mkdir()
    shutil.copy(DiffusionPolicy.shipped, ckpt)
    shutil.copy(DiffusionPolicy.shipped.with_suffix(".json"), ckpt.with_suffix(".json"))
    out = tmp_path / "branches"
    args = ["branches", "--policy", str(ckpt), "--data", str(diameter_set), "--limit", "1", "--out", str(out)]
    assert main(args) == 0
    (attempt,) = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    assert attempt["success"], attempt  # the 5 mm trajectory replays bit-identically on a 5 mm rod
    assert attempt["case_id"] == "demo-00000-5mm" and attempt["branches"] > 0
    with DemoStore.open(out / "branches.zarr") as store:
        assert set(store.view().column("case_id")) == {"demo-00000-5mm"}
    manifest = json.loads(ckpt.with_suffix(".json").read_text())
    ckpt.with_suffix(".json").write_text(json.dumps({**manifest, "retrained": True}))  # new weights, same path
    capsys.readouterr()
    assert main(args) == 2  # branches of other weights are never mixed into the store
    assert "policy_weights" in capsys.readouterr().err


def test_branches_refuse_a_full_task_set(full_task_set, tmp_path, capsys):
    from rodforesight.policies.diffusion.policy import DiffusionPolicy

    assert main(["branches", "--policy", str(DiffusionPolicy.shipped), "--data", str(full_task_set), "--out",
                 str(tmp_path / "b")]) == 2
    assert "is a full-task set" in capsys.readouterr().err
