"""Demonstration store: round trip, atomic per-trajectory commits, resume after a killed writer, no
duplicates, a content hash independent of chunking and commit order, compression on.

Run as a script (``python test_dataset.py PATH N [crash_at]``) it is the writer the interruption tests kill.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rodforesight.core.data.store import PHASES, DemoStore, DemoStoreError, drop_trajectories, merge_stores

FRAME = (32, 40)
N_STEPS = 7


def make_traj(seed: int, n: int = N_STEPS, future: bool = True) -> dict:
    """A deterministic trajectory of label images (a few rectangles, like semantic masks) and actions."""
    rng = np.random.default_rng(seed)
    h, w = FRAME
    frames = np.zeros((n, 2, 2, h, w), dtype=np.uint8)
    for i in range(n):
        for t in range(2):
            for v in range(2):
                x0, y0 = rng.integers(0, w - 10), rng.integers(0, h - 8)
                frames[i, t, v, y0 : y0 + 8, x0 : x0 + 10] = 1  # rod
                frames[i, t, v, h - 6 :, :] = 3  # holder
                frames[i, t, v, h - 6 :, w // 2 - 3 : w // 2 + 3] = 2  # hole
    phase = np.array([0] * (n // 2) + [1] * (n - n // 2 - 1) + [2], dtype=np.uint8)
    out = {
        "frames": frames,
        "actions": rng.uniform(-0.5, 0.5, (n, 16, 6)),
        "g": rng.normal(size=(n, 5)),
        "phase": phase,
        "split": "val" if seed % 3 == 0 else "train",
        "case_id": f"case-{seed % 5}",
        "traj_index": seed,
        "info": {"material": ["aisi304", "c11000", "cfrp"][seed % 3], "grasp": seed % 3},
    }
    if future:
        out["future_g"] = rng.normal(size=(n, 16, 5))
        valid = np.ones((n, 16), dtype=np.uint8)
        valid[-1, 8:] = 0
        out["action_valid"] = valid
    return out


def key(i: int) -> str:
    return f"traj-{i:04d}"


def build(path: Path, seeds, chunk_rows: int = 64, meta: dict | None = None) -> DemoStore:
    store = DemoStore.create(path, meta or {"config": {"seed": 1}}, frame_shape=FRAME, chunk_rows=chunk_rows)
    for s in seeds:
        assert store.append_trajectory(key(s), make_traj(s))
    return store


def test_round_trip_reopen_and_views(tmp_path):
    meta = {"config": {"seed": 1, "materials": ["aisi304"]}, "versions": {"numpy": np.__version__}}
    with build(tmp_path / "d.zarr", [0, 1, 2], meta=meta) as store:
        assert len(store) == 3 * N_STEPS and store.n_trajectories == 3
    store = DemoStore.open(tmp_path / "d.zarr")
    assert store.meta == meta and store.keys() == [key(0), key(1), key(2)]
    for s in (0, 1, 2):
        want, got = make_traj(s), store.trajectory(key(s))
        np.testing.assert_array_equal(got["frames"], want["frames"])
        np.testing.assert_array_equal(got["actions"], want["actions"].astype(np.float32))
        np.testing.assert_array_equal(got["g"], want["g"].astype(np.float32))
        np.testing.assert_array_equal(got["future_g"], want["future_g"].astype(np.float32))
        np.testing.assert_array_equal(got["action_valid"], want["action_valid"])
        np.testing.assert_array_equal(got["phase"], want["phase"])
        np.testing.assert_array_equal(got["step"], np.arange(N_STEPS))
        assert (got["case_id"], got["traj_index"], got["info"]) == (want["case_id"], s, want["info"])
    counts = store.counts()
    assert counts["samples"] == 21 and counts["phase"] == {"transition": 9, "insertion": 9, "terminal": 3}
    assert counts["split"] == {"train": 14, "val": 7} and counts["trajectories_by_split"] == {
        "train": 2,
        "val": 1,
    }
    val = store.view(split="val")
    assert len(val) == N_STEPS and set(val.column("traj_key")) == {key(0)}
    sample = val[2]
    assert sample["frames"].shape == (2, 2, *FRAME) and sample["actions"].shape == (16, 6)
    assert (sample["case_id"], sample["traj_index"], sample["step"], sample["split"]) == ("case-0", 0, 2, 1)
    terminal = store.view(phase="terminal")
    assert len(terminal) == 3 and (terminal.column("phase") == PHASES.index("terminal")).all()
    both = store.view(split="train", phase=["transition", 1])
    assert len(both) == 12 and both.counts()["phase"] == {"transition": 6, "insertion": 6, "terminal": 0}
    # the rows themselves are the train trajectories' transition and insertion samples, not just 12 rows
    assert set(both.column("traj_key")) == {key(1), key(2)} and (both.column("split") == 0).all()
    assert set(both.column("phase").tolist()) == {PHASES.index("transition"), PHASES.index("insertion")}
    loaded = both.load()
    idx = np.array([5, 0, 5, 11])
    for name, value in both[idx].items():
        np.testing.assert_array_equal(loaded[idx][name], value)


def test_missing_future_geometry_is_nan_and_defaults(tmp_path):
    store = DemoStore.create(tmp_path / "d.zarr", {}, frame_shape=FRAME)
    store.append_trajectory("a", make_traj(4, future=False))
    got = store.trajectory("a")
    assert np.isnan(got["future_g"]).all() and (got["action_valid"] == 1).all()


def test_re_append_of_a_committed_key_is_skipped(tmp_path):
    store = build(tmp_path / "d.zarr", [0, 1])
    before = store.content_hash()
    assert store.append_trajectory(key(1), make_traj(1)) is False
    with pytest.raises(DemoStoreError, match="already committed"):
        store.append_trajectory(key(1), make_traj(1), if_exists="error")
    store.close()
    store = DemoStore.open(tmp_path / "d.zarr", mode="a")
    assert store.append_trajectory(key(0), make_traj(0)) is False
    assert len(store) == 2 * N_STEPS and store.content_hash() == before


def test_uncommitted_rows_are_invisible_then_truncated_and_resume_is_exact(tmp_path, monkeypatch):
    reference = build(tmp_path / "ref.zarr", range(4)).content_hash()
    store = build(tmp_path / "d.zarr", [0, 1])

    def crash(record):
        raise KeyboardInterrupt("interrupted before the commit")

    monkeypatch.setattr(store, "_commit", crash)
    with pytest.raises(KeyboardInterrupt):
        store.append_trajectory(key(2), make_traj(2))
    store.close()
    assert DemoStore.open(tmp_path / "d.zarr")._arrays["frames"].shape[0] == 3 * N_STEPS  # rows were written
    reader = DemoStore.open(tmp_path / "d.zarr")
    assert len(reader) == 2 * N_STEPS and not reader.has(key(2)) and len(reader.view()) == 2 * N_STEPS
    writer = DemoStore.open(tmp_path / "d.zarr", mode="a")
    assert all(a.shape[0] == 2 * N_STEPS for a in writer._arrays.values())  # truncated on open
    for s in range(4):
        writer.append_trajectory(key(s), make_traj(s))
    assert writer.content_hash() == reference and writer.verify() == []


def test_torn_commit_entries_are_ignored(tmp_path):
    store = build(tmp_path / "d.zarr", [0, 1])
    commits = store._commits
    commits.resize((4,))
    commits[2] = '{"key": "traj-0002", "start": 14'  # a half-written record
    store.close()
    reader = DemoStore.open(tmp_path / "d.zarr")
    assert reader.keys() == [key(0), key(1)]
    writer = DemoStore.open(tmp_path / "d.zarr", mode="a")
    assert writer._commits.shape == (2,)
    writer.append_trajectory(key(2), make_traj(2))
    assert DemoStore.open(tmp_path / "d.zarr").keys() == [key(0), key(1), key(2)]


def _writer(path: str, n: int, crash_at: int) -> None:
    """Child process: append trajectories 0..n-1, printing each commit; die without warning at crash_at."""
    store = DemoStore.open_or_create(path, {"config": {"seed": 1}}, frame_shape=FRAME)
    if crash_at >= 0:
        real = store._commit

        def commit(record):
            if record.key == key(crash_at):
                os._exit(9)  # the rows are written, the record is not
            real(record)

        store._commit = commit
    for s in range(n):
        if store.append_trajectory(key(s), make_traj(s)):
            print(f"committed {s}", flush=True)


def _run_writer(path: Path, n: int, crash_at: int = -1) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, __file__, str(path), str(n), str(crash_at)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _resume_and_check(path: Path, n: int, reference: str, committed: set[int]) -> None:
    store = DemoStore.open_or_create(path, {"config": {"seed": 1}}, frame_shape=FRAME)
    assert {int(k.split("-")[1]) for k in store.keys()} >= committed
    assert store.verify() == []  # what is committed is whole
    for s in range(n):
        store.append_trajectory(key(s), make_traj(s))
    assert store.keys() == [key(s) for s in range(n)] and len(store) == n * N_STEPS
    assert store.content_hash() == reference


def test_writer_killed_between_rows_and_commit_resumes_without_loss(tmp_path):
    n = 5
    reference = build(tmp_path / "ref.zarr", range(n)).content_hash()
    proc = _run_writer(tmp_path / "d.zarr", n, crash_at=3)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 9, err
    assert out.split("\n")[:3] == ["committed 0", "committed 1", "committed 2"]
    reader = DemoStore.open(tmp_path / "d.zarr")
    assert reader.keys() == [key(0), key(1), key(2)]
    assert reader._arrays["actions"].shape[0] == 4 * N_STEPS  # the uncommitted rows are on disk, unseen
    _resume_and_check(tmp_path / "d.zarr", n, reference, {0, 1, 2})


def test_writer_killed_at_an_arbitrary_point_resumes_without_loss(tmp_path):
    n = 40
    reference = build(tmp_path / "ref.zarr", range(n)).content_hash()
    proc = _run_writer(tmp_path / "d.zarr", n)
    committed = set()
    for line in proc.stdout:
        committed.add(int(line.split()[1]))
        reader = DemoStore.open(tmp_path / "d.zarr")  # a reader beside a busy writer sees whole trajectories
        assert {key(s) for s in committed} <= set(reader.keys()) and reader.verify() == []
        if len(committed) == 4:
            proc.send_signal(signal.SIGKILL)  # wherever the writer is now
            break
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()
    proc.stdout.close()
    proc.stderr.close()
    _resume_and_check(tmp_path / "d.zarr", n, reference, committed)


def test_content_hash_ignores_chunking_order_and_reopen_but_not_data(tmp_path):
    a = build(tmp_path / "a.zarr", range(6), chunk_rows=5)
    b = build(tmp_path / "b.zarr", [5, 3, 1, 0, 2, 4], chunk_rows=64, meta={"config": {"other": True}})
    h = a.content_hash()
    assert h.startswith("sha256:") and len(h) == 7 + 64
    assert b.content_hash() == h
    a.close()
    assert DemoStore.open(tmp_path / "a.zarr").content_hash() == h
    for name, va in a.view(split="train").load()[np.arange(10)].items():  # canonical read order too
        np.testing.assert_array_equal(b.view(split="train")[np.arange(10)][name], va)

    changed = DemoStore.create(tmp_path / "c.zarr", {}, frame_shape=FRAME)
    for s in range(6):
        t = make_traj(s)
        if s == 4:
            t["actions"][3, 2, 1] += 1e-3
        changed.append_trajectory(key(s), t)
    assert changed.content_hash() != h
    relabelled = DemoStore.create(tmp_path / "e.zarr", {}, frame_shape=FRAME)
    for s in range(6):
        relabelled.append_trajectory(key(s), {**make_traj(s), "case_id": "other"} if s == 2 else make_traj(s))
    assert relabelled.content_hash() != h
    fewer = build(tmp_path / "f.zarr", range(5))
    assert fewer.content_hash() != h

    tampered = DemoStore.open(tmp_path / "a.zarr", mode="a")
    frames = tampered._arrays["frames"]
    row = tampered.records[2].start + 1
    frames[row, 0, 0, 0, 0] = 7
    assert tampered.verify() == [key(2)]
    with pytest.raises(DemoStoreError, match=r"trajectory 'traj-0002' is damaged.*data verify"):
        tampered.content_hash()  # a damaged store has no content hash: one clear error naming it


def test_compression_is_on(tmp_path):
    store = build(tmp_path / "d.zarr", range(10))
    meta = json.loads((tmp_path / "d.zarr" / "frames" / "zarr.json").read_text())
    codecs = {c["name"]: c.get("configuration", {}) for c in meta["codecs"]}
    assert codecs["blosc"]["cname"] == "zstd" and codecs["blosc"]["shuffle"] == "bitshuffle"
    raw = store.column("frames").nbytes
    stored = store.stored_bytes()["frames"]
    assert stored < raw / 10, (stored, raw)  # label images compress by far more than 10x


def test_validation_errors_name_the_field(tmp_path):
    store = DemoStore.create(tmp_path / "d.zarr", {}, frame_shape=FRAME)
    t = make_traj(1)
    with pytest.raises(
        DemoStoreError, match=r"'frames' has shape \(7, 2, 2, 32, 32\), expected \(7, 2, 2, 32, 40\)"
    ):
        store.append_trajectory("x", {**t, "frames": t["frames"][..., :32]})
    with pytest.raises(
        DemoStoreError, match="phase='landing' is not allowed; allowed: transition, insertion"
    ):
        store.append_trajectory("x", {**t, "phase": ["landing"] * N_STEPS})
    with pytest.raises(DemoStoreError, match="split values must be 0..1"):
        store.append_trajectory("x", {**t, "split": 2})
    bad = t["actions"].copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(DemoStoreError, match="'actions' has non-finite values"):
        store.append_trajectory("x", {**t, "actions": bad})
    with pytest.raises(DemoStoreError, match="unknown sample field 'reward'"):
        store.append_trajectory("x", {**t, "reward": 1.0})
    with pytest.raises(DemoStoreError, match="missing sample field 'case_id'"):
        store.append_trajectory("x", {k: v for k, v in t.items() if k != "case_id"})
    assert len(store) == 0 and store._arrays["frames"].shape[0] == 0  # nothing was written
    with pytest.raises(DemoStoreError, match="already exists"):
        DemoStore.create(tmp_path / "d.zarr", {})
    with pytest.raises(DemoStoreError, match="meta must be JSON data"):
        DemoStore.create(tmp_path / "m.zarr", {"x": object()})
    with pytest.raises(DemoStoreError, match="open read-only"):
        DemoStore.open(tmp_path / "d.zarr").append_trajectory("x", t)
    with pytest.raises(DemoStoreError, match="not a demonstration store"):
        DemoStore.open(tmp_path)


def test_one_writer_at_a_time_and_resume_checks_config(tmp_path):
    path = tmp_path / "d.zarr"
    writer = DemoStore.open_or_create(path, {"config": {"seed": 1}}, frame_shape=FRAME)
    with pytest.raises(DemoStoreError, match="open for writing by another writer"):
        DemoStore.open(path, mode="a")
    assert len(DemoStore.open(path)) == 0  # readers are fine
    writer.close()
    with pytest.raises(DemoStoreError, match=r"meta\['config'\] differs"):
        DemoStore.open_or_create(path, {"config": {"seed": 2}}, frame_shape=FRAME)
    with pytest.raises(DemoStoreError, match="frame_shape"):
        DemoStore.open_or_create(path, {"config": {"seed": 1}}, frame_shape=(64, 64))
    with DemoStore.open_or_create(
        path, {"config": {"seed": 1}, "versions": {"x": 1}}, frame_shape=FRAME
    ) as again:
        again.set_meta("summary", {"attempts": 3})
    assert DemoStore.open(path).meta["summary"] == {"attempts": 3}


if __name__ == "__main__":
    _writer(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))


# ---------------------------------------------------------------- damage: found, named, repaired
def _chunks(store_path: Path, column: str) -> list[Path]:
    return sorted(p for p in (store_path / column / "c").rglob("*") if p.is_file())


def test_deleted_chunk_is_found_named_and_repaired(tmp_path):
    path = tmp_path / "d.zarr"
    build(path, range(6), chunk_rows=10).close()  # 42 rows, 5 chunks: chunk 1 holds rows 10..19
    _chunks(path, "frames")[1].unlink()
    store = DemoStore.open(path)
    damaged = store.damaged()
    assert list(damaged) == [key(1), key(2)] and "recorded hash" in damaged[key(1)]
    with pytest.raises(DemoStoreError, match=r"trajectory 'traj-0001' is damaged"):
        store.content_hash()
    assert drop_trajectories(path, damaged) == [key(1), key(2)]
    repaired = DemoStore.open(path)
    assert repaired.verify() == [] and repaired.keys() == [key(i) for i in (0, 3, 4, 5)]
    assert repaired.content_hash() == build(tmp_path / "ref.zarr", (0, 3, 4, 5)).content_hash()
    assert not (tmp_path / "d.zarr.old").exists() and not (tmp_path / "d.zarr.rebuild").exists()


def test_undecodable_chunk_is_a_damaged_trajectory_not_a_traceback(tmp_path):
    path = tmp_path / "d.zarr"
    build(path, range(4), chunk_rows=10).close()
    chunk = _chunks(path, "actions")[0]
    chunk.write_bytes(b"\x00garbage" * 20)
    store = DemoStore.open(path)
    damaged = store.damaged()
    assert list(damaged) == [key(0), key(1)] and "cannot be read" in damaged[key(0)]
    drop_trajectories(path, damaged)
    assert DemoStore.open(path).keys() == [key(2), key(3)]


def test_inputs_hash_is_kept_through_reopen_and_repair(tmp_path):
    path = tmp_path / "d.zarr"
    with DemoStore.create(path, {}, frame_shape=FRAME) as store:
        for s in range(3):
            store.append_trajectory(key(s), make_traj(s), inputs=f"sha256:{s}")
    drop_trajectories(path, [key(1)])
    store = DemoStore.open(path)
    assert [store.inputs_of(k) for k in store.keys()] == ["sha256:0", "sha256:2"]
    assert len(store) == 2 * N_STEPS
    np.testing.assert_array_equal(store.trajectory(key(2))["frames"], make_traj(2)["frames"])


def test_damaged_metadata_is_one_clear_error(tmp_path):
    path = tmp_path / "d.zarr"
    build(path, range(2)).close()
    (path / "commits" / "zarr.json").write_text("{not json")
    with pytest.raises(DemoStoreError, match=r"cannot be read .*damaged"):
        DemoStore.open(path)


def test_a_branch_store_holds_k_candidates_per_row_and_hashes_them(tmp_path):
    rng = np.random.default_rng(0)
    with DemoStore.create(tmp_path / "b.zarr", {"kind": "branches"}, frame_shape=FRAME, candidates=8) as store:
        n = 3
        store.append_trajectory("t0", {
            "frames": rng.integers(0, 5, (n, 2, 2, *FRAME), dtype=np.uint8),
            "actions": rng.normal(size=(n, 8, 16, 6)), "g": rng.normal(size=(n, 5)),
            "future_g": rng.normal(size=(n, 8, 16, 5)), "action_valid": np.ones((n, 8, 16)),
            "contact_n": rng.uniform(size=(n, 8, 16)), "phase": [0, 1, 1], "split": "train",
            "case_id": "c", "traj_index": 0})
        with pytest.raises(DemoStoreError, match="shape"):
            store.append_trajectory("t1", {"frames": np.zeros((1, 2, 2, *FRAME), np.uint8),
                                           "actions": np.zeros((1, 16, 6)), "g": np.zeros((1, 5)), "phase": 0,
                                           "split": "train", "case_id": "c", "traj_index": 1})
        first = store.content_hash()
    again = DemoStore.open(tmp_path / "b.zarr")
    assert again.schema["candidates"] == 8 and again.content_hash() == first
    row = again.view()[0]
    assert row["actions"].shape == (8, 16, 6) and row["contact_n"].shape == (8, 16)
    assert not again.damaged()


def _branch_store(path: Path, seed: int, n: int, kind: str) -> DemoStore:
    rng = np.random.default_rng(seed)
    store = DemoStore.create(path, {"kind": kind, "config": {"seed": seed}}, frame_shape=FRAME, candidates=2)
    for t in range(2):
        store.append_trajectory(f"t{t}", {
            "frames": rng.integers(0, 5, (n, 2, 2, *FRAME), dtype=np.uint8),
            "actions": rng.normal(size=(n, 2, 16, 6)), "g": rng.normal(size=(n, 5)),
            "future_g": rng.normal(size=(n, 2, 16, 5)), "estimate": rng.normal(size=(n, 5)),
            "lever_mm": np.full(n, 70.0 + t), "phase": 1, "split": "train" if t else "val",
            "case_id": f"c{t}", "traj_index": t})
    return store


def test_branch_panels_keep_the_estimate_and_lever_and_merged_stores_keep_every_trajectory(tmp_path):
    with _branch_store(tmp_path / "a.zarr", 0, 3, "matched branches") as a:
        est_a = a.view().load().column("estimate")
    with _branch_store(tmp_path / "b.zarr", 1, 2, "matched branches at controller states"):
        pass
    # a store without the estimate column (no value given) reads NaN there
    with DemoStore.create(tmp_path / "c.zarr", {}, frame_shape=FRAME, candidates=2) as c:
        c.append_trajectory("t0", {"frames": np.zeros((1, 2, 2, *FRAME), np.uint8), "actions": np.zeros((1, 2, 16, 6)),
                                   "g": np.zeros((1, 5)), "phase": 0, "split": "train", "case_id": "c",
                                   "traj_index": 0})
        assert np.isnan(c.view()[0]["estimate"]).all()
    with merge_stores([tmp_path / "a.zarr", tmp_path / "b.zarr"], tmp_path / "m.zarr") as m:
        assert m.n_trajectories == 4 and len(m) == 2 * 3 + 2 * 2
        assert sorted(m.keys()) == ["s0/t0", "s0/t1", "s1/t0", "s1/t1"]
        assert [s["kind"] for s in m.meta["sources"]] == ["matched branches", "matched branches at controller states"]
        assert m.meta["config"] == {"seed": 0} and not m.damaged()
        assert np.array_equal(m.trajectory("s0/t0")["estimate"], est_a[:3])
        assert np.allclose(m.view(split="train").load().column("lever_mm"), 71.0)
    with DemoStore.create(tmp_path / "d.zarr", {}, frame_shape=FRAME) as d:
        d.append_trajectory("t0", {"frames": np.zeros((1, 2, 2, *FRAME), np.uint8), "actions": np.zeros((1, 16, 6)),
                                   "g": np.zeros((1, 5)), "phase": 0, "split": "train", "case_id": "c",
                                   "traj_index": 0})
    with pytest.raises(DemoStoreError, match="cannot be merged"):
        merge_stores([tmp_path / "a.zarr", tmp_path / "d.zarr"], tmp_path / "m2.zarr")
