"""World-model diagnostics on tiny synthetic branch stores: hand-computed errors, curves, selection and regret."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rodforesight.core.cli.main import main
from rodforesight.core.config import RunConfig
from rodforesight.core.data.store import DemoStore
from rodforesight.core.evaluation.world_model_diagnostics import (
    BASELINE,
    DIVERSE_MIN,
    ModelSpec,
    action_diversity,
    build_world_model,
    diagnose_world_models,
    load_branches,
    parse_model_spec,
    predict_panels,
)
from rodforesight.core.task import Stage2Spec

K, H, FRAME = 8, 16, (8, 8)
X_A = [1.0, 0.5, 0.2, 0.8, 0.9, 1.1, 1.2, 1.3]  # panel A: radial error of each candidate after 4 actions
THETA_B = [3.0, 1.0, 2.0, 4.0, 5.0, 6.0, 7.0, 8.0]  # panel B: tilt of each candidate after 4 actions


def _meta() -> dict:
    return {"kind": "matched branches", "config": RunConfig().to_dict(), "seed": 0}


def _panel(target: np.ndarray, actions: np.ndarray, g: np.ndarray | None = None, **extra) -> dict:
    """One panel whose true geometry ramps linearly from ``g`` to ``g + target`` at action 4 (and on)."""
    g = np.zeros(5) if g is None else g
    ramp = (np.arange(1, H + 1) / 4.0)[None, :, None]
    out = {"frames": np.zeros((1, 2, 2, *FRAME), np.uint8), "actions": actions[None],
           "g": g[None], "future_g": (g + ramp * target[:, None, :])[None],
           "action_valid": np.ones((1, K, H), np.uint8), "contact_n": np.zeros((1, K, H)),
           "phase": [0], "split": "val"}
    out.update(extra)
    return out


def two_panel_store(path: Path) -> Path:
    """Panel A (aisi304, transition, diverse proposals, contact on candidates 0-3 in the first 4 actions,
    on 4-7 only later): x error per candidate ``X_A``. Panel B (c11000, insertion, identical proposals):
    tilt θz per candidate ``THETA_B``; candidate 7 stops converging after 6 actions."""
    rng = np.random.default_rng(0)
    b = Stage2Spec().bounds
    acts_a = b.low_array + rng.uniform(size=(K, H, 6)) * (b.high_array - b.low_array)
    acts_b = np.broadcast_to(0.5 * (b.low_array + b.high_array), (K, H, 6)).copy()
    ta = np.zeros((K, 5))
    ta[:, 0] = X_A
    tb = np.zeros((K, 5))
    tb[:, 4] = THETA_B
    a = _panel(ta, acts_a)
    a["contact_n"][0, :4, 2] = 1.5
    a["contact_n"][0, 4:, 5] = 2.0  # after the first 4 actions: still "free"
    pb = _panel(tb, acts_b, phase=[1])
    pb["action_valid"][0, 7, 6:] = 0
    with DemoStore.create(path, _meta(), FRAME, history=2, horizon=H, candidates=K) as store:
        store.append_trajectory("t0", {**a, "case_id": "demo-00000", "traj_index": 0})
        store.append_trajectory("t1", {**pb, "case_id": "demo-00001", "traj_index": 1})
    return path


class TruthModel:
    """A fake world model that knows the rolled-out truth of every panel (looked up by its chunks)."""

    privileged = False

    def __init__(self, path: Path) -> None:
        p = load_branches(path).panels
        self.truth = {p.actions[i].tobytes(): p.true_g[i] for i in range(len(p))}

    def reset(self, context: dict) -> None:
        """Nothing to reset."""

    def predict(self, history, chunks: np.ndarray) -> np.ndarray:
        """The true geometry of these chunks."""
        return self.truth[np.asarray(chunks, dtype=float).tobytes()].copy()


def test_static_errors_curves_and_selection_match_hand_computed_values(tmp_path):
    path = two_panel_store(tmp_path / "b.zarr")
    rep = diagnose_world_models(path, [ModelSpec("static", {"type": "static", "options": {}})], progress=False)
    e = rep["prediction"]["static"]
    assert e["overall"]["n"] == 16
    assert e["overall"]["radial_mae"] == pytest.approx(7.0 / 16)
    assert e["overall"]["radial_rmse"] == pytest.approx(math.sqrt(7.08 / 16))
    assert e["overall"]["tilt_mae"] == pytest.approx(36.0 / 16)
    assert e["overall"]["tilt_rmse"] == pytest.approx(math.sqrt(204.0 / 16))
    m = e["by_material"]
    assert set(m) == {"aisi304", "c11000"}
    assert m["aisi304"]["radial_mae"] == pytest.approx(0.875) and m["aisi304"]["tilt_mae"] == 0
    assert m["c11000"]["tilt_mae"] == pytest.approx(4.5) and m["c11000"]["tilt_rmse"] == pytest.approx(math.sqrt(25.5))
    c = e["by_contact"]
    assert c["contact"]["n"] == 4 and c["contact"]["radial_mae"] == pytest.approx(2.5 / 4)
    assert c["free"]["n"] == 12 and c["free"]["radial_mae"] == pytest.approx(4.5 / 12)
    assert c["free"]["tilt_mae"] == pytest.approx(3.0)
    ph = e["by_phase"]
    assert ph["transition"]["radial_mae"] == pytest.approx(0.875) and ph["insertion"]["tilt_mae"] == pytest.approx(4.5)
    assert ph["terminal"] == {"n": 0, "radial_mae": None, "radial_rmse": None, "tilt_mae": None, "tilt_rmse": None}
    assert e["source"]["radial_mae"] == 0 and e["source"]["tilt_mae"] == 0, "static starts from the true source"
    # after action s the ramp has moved s/4 of the way; B's candidate 7 drops out after action 6
    cur = rep["curves"]["static"]
    assert cur["step"] == list(range(1, 17)) and cur["n"] == [16] * 6 + [15] * 10
    for s in range(1, 17):
        n = 16 if s <= 6 else 15
        tilt_sum = 36.0 if s <= 6 else 28.0
        assert cur["radial_mae"][s - 1] == pytest.approx(s / 4 * 7.0 / n)
        assert cur["tilt_mae"][s - 1] == pytest.approx(s / 4 * tilt_sum / n)
    # static ties everywhere: it picks candidate 0, like the baseline; oracle picks 2 (A) and 1 (B)
    for name in ("static", BASELINE):
        s = rep["selection"][name]
        assert s["panels"] == 2 and s["diverse_panels"] == 1 and s["exact_match"] == 0
        assert s["regret"] == pytest.approx(((1.0 - 0.2) / 0.5 + (3.0 - 1.0) / 2.0) / 2)
        assert s["regret_diverse"] == pytest.approx((1.0 - 0.2) / 0.5)
        assert s["regret_to_best"] == pytest.approx(s["regret"])
    assert rep["panels"]["by_material"] == {"aisi304": 1, "c11000": 1} and rep["panels"]["lever_known"] == 2


def test_a_model_that_knows_the_truth_matches_the_oracle_with_zero_error(tmp_path):
    path = two_panel_store(tmp_path / "b.zarr")
    rep = diagnose_world_models(path, [ModelSpec("truth", instance=TruthModel(path))], progress=False)
    e = rep["prediction"]["truth"]
    assert e["overall"]["n"] == 16
    for key in ("radial_mae", "radial_rmse", "tilt_mae", "tilt_rmse"):
        assert e["overall"][key] == 0
        assert all(v == 0 for v in rep["curves"]["truth"][key])
    s = rep["selection"]["truth"]
    assert s["exact_match"] == 1.0 and s["regret"] == 0 and s["regret_diverse"] == 0 and s["regret_to_best"] == 0
    assert rep["models"]["truth"]["class"] == "TruthModel"


def test_diversity_is_zero_for_identical_proposals_and_large_for_spread_ones(tmp_path):
    p = load_branches(two_panel_store(tmp_path / "b.zarr")).panels
    d = action_diversity(p.actions, Stage2Spec().bounds, 4)
    assert d[1] == 0 and d[0] > DIVERSE_MIN
    one = np.zeros((1, 2, 4, 6))
    one[0, 1, :, 1] = 0.25  # dy a full range apart in each of the 4 actions: 4 of 24 components
    assert action_diversity(one, Stage2Spec().bounds, 4)[0] == pytest.approx(math.sqrt(1 / 6))


def random_store(path: Path, rng: np.random.Generator) -> Path:
    """Three trajectories with random true geometry; the last one's case id is not a demo case."""
    with DemoStore.create(path, _meta(), FRAME, history=2, horizon=H, candidates=K) as store:
        for t, (index, cid) in enumerate(((0, "demo-00000"), (3, "demo-00003"), (7, "elsewhere"))):
            n = 2
            valid = np.ones((n, K, H), np.uint8)
            valid[0, 3, 2:] = 0  # a branch that stops before action 4
            store.append_trajectory(f"t{t}", {
                "frames": rng.integers(0, 4, (n, 2, 2, *FRAME), dtype=np.uint8),
                "actions": rng.uniform(-0.2, 0.2, (n, K, H, 6)), "g": rng.normal(size=(n, 5)),
                "future_g": rng.normal(size=(n, K, H, 5)), "action_valid": valid,
                "contact_n": rng.uniform(size=(n, K, H)), "phase": [0, 1], "split": "val",
                "case_id": cid, "traj_index": index})
    return path


def test_static_error_is_the_true_change_after_4_actions_and_rigid_lever_gets_the_case_lever(tmp_path):
    from rodforesight.policies.world_models.references import RigidLeverWorldModel

    path = random_store(tmp_path / "r.zarr", np.random.default_rng(1))
    rep = diagnose_world_models(path, [parse_model_spec("static")], progress=False, plots=False)
    bs = load_branches(path)
    p = bs.panels
    d = p.future_g[:, :, 3] - p.g[:, None]
    ok = p.valid[:, :, :4].all(-1)
    radial, tilt = np.hypot(d[..., 0], d[..., 1])[ok], np.hypot(d[..., 3], d[..., 4])[ok]
    o = rep["prediction"]["static"]["overall"]
    assert o["n"] == ok.sum() == 6 * K - 3
    assert o["radial_mae"] == pytest.approx(radial.mean())
    assert o["tilt_rmse"] == pytest.approx(np.sqrt((tilt**2).mean()))
    assert rep["panels"]["eligible_for_selection"] == 3, "the panels with a branch stopping early are left out"
    assert list(p.material) == ["aisi304"] * 2 + ["aisi304"] * 2 + ["unknown"] * 2
    assert any("do not match demo_case" in n for n in rep["notes"])
    # grasp 0 -> lever 100 - 5; grasp 1 (index 3) -> 100 - 20; unknown case -> the model's own default, 75
    pred = predict_panels(build_world_model(parse_model_spec("rigid-lever")), bs, progress=False)
    for i, lever in enumerate([95.0] * 2 + [80.0] * 2 + [75.0] * 2):
        want = RigidLeverWorldModel(lever).predict(p.frames_of(i), p.actions[i])
        assert np.allclose(pred[i], want), (i, lever)


def test_cli_writes_the_report_and_plots(tmp_path, capsys):
    path = two_panel_store(tmp_path / "b.zarr")
    out = tmp_path / "out"
    rc = main(["diagnose", "world-model", "--branches", str(path), "--world-model", "static",
               "--world-model", "lever=rigid-lever", "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    rep = json.loads((out / "diagnostics.json").read_text())
    assert set(rep) >= {"kind", "inputs", "versions", "notes", "outcome", "panels", "models", "prediction", "curves",
                        "selection", "plots"}
    assert list(rep["selection"]) == [BASELINE, "static", "lever"]
    assert rep["inputs"]["split"] == "val" and rep["inputs"]["panels"] == 2 and "numpy" in rep["versions"]
    assert rep["plots"]["files"] == ["error_vs_step.png", "panels.png"]
    for name in ("diagnostics.md", "error_vs_step.png", "panels.png"):
        assert (out / name).stat().st_size > 0
    md = (out / "diagnostics.md").read_text()
    assert "| model | exact match | regret all | regret diverse |" in md and "TRUE source geometry" in md


def test_refusals_name_the_problem(tmp_path, capsys):
    demo = tmp_path / "demos.zarr"
    with DemoStore.create(demo, {"kind": "demos"}, FRAME, history=2, horizon=H) as store:
        store.append_trajectory("t", {"frames": np.zeros((1, 2, 2, *FRAME), np.uint8), "actions": np.zeros((1, H, 6)),
                                      "g": np.zeros((1, 5)), "phase": 0, "split": "val", "case_id": "c",
                                      "traj_index": 0})
    with pytest.raises(ValueError, match=r"demonstration store \(candidates=1\), not a matched-branch store"):
        load_branches(demo)
    branches = two_panel_store(tmp_path / "b.zarr")
    for argv, msg in ((["--branches", str(demo)], "candidates=1"),
                      (["--branches", str(tmp_path / "nowhere")], "no branch store there"),
                      (["--branches", str(branches), "--split", "train"], "split 'train' has no panels"),
                      (["--branches", str(branches), "--world-model", ":x=1"], "names no world model")):
        assert main(["diagnose", "world-model", *argv, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
        assert msg in capsys.readouterr().err


def test_model_specs_parse_like_paired_variants():
    m = parse_model_spec("trained=gru:checkpoint=runs/wm/best.safetensors,threads=1")
    assert m.label == "trained" and m.component == {"type": "gru", "options": {
        "checkpoint": "runs/wm/best.safetensors", "threads": 1}}
    m = parse_model_spec("rigid-lever:lever_mm=70")
    assert m.label == "rigid-lever:lever_mm=70" and m.component["options"] == {"lever_mm": 70}
    with pytest.raises(ValueError, match="key=value"):
        parse_model_spec("gru:checkpoint")


def test_the_change_error_ignores_a_common_source_offset():
    import numpy as np

    from rodforesight.core.evaluation.world_model_diagnostics import component_errors

    true = np.zeros((1, 2, 5, 5))
    true[..., 1:, 0] = np.arange(1, 5)  # x grows by 1 mm per action
    pred = true + np.array([0.3, 0.0, 0.0, 0.0, 0.0])  # right change, 0.3 mm source offset
    r, _ = component_errors(pred[:, :, 4], true[:, :, 4])
    rc, _ = component_errors(pred[:, :, 4] - pred[:, :, 0], true[:, :, 4] - true[:, :, 0])
    assert np.allclose(r, 0.3) and np.allclose(rc, 0.0)
