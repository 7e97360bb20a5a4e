"""End to end on the native backend with noisy perception: both stages, executors, resume, collection."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rodforesight.core.cases import load_cases
from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.cli.main import main
from rodforesight.core.config import EXPERT_STAGE2, load_config
from rodforesight.core.data.collect import demo_case, samples_from_log, val_cells
from rodforesight.core.data.store import DemoStore
from rodforesight.core.evaluation.campaign import evaluate
from rodforesight.core.evaluation.jobs import run_case

CASE = load_cases(cases_dir() / "in_distribution.json")[3]
EXPERT = list(EXPERT_STAGE2)  # these episodes run the privileged expert (fast), named explicitly


@pytest.fixture(scope="module")
def result():
    return run_case(CASE, load_config(overrides=EXPERT))


def test_two_stage_episode_with_expert_succeeds(result):
    assert result.stage1_success and result.stage2_success, result.failure
    s1 = load_config().task.stage1
    assert result.handoff_radial_mm <= s1.handoff_radial_mm + 0.5  # judged on estimates, checked on truth
    assert abs(result.handoff_true_g[2] - s1.target_depth_mm) <= s1.handoff_depth_mm + 0.5
    assert load_config().task.stage2.success(result.final_g)
    stage1 = np.array([s.action for s in result.steps if s.stage == 1])
    stage2 = np.array([s.action for s in result.steps if s.stage == 2])
    assert np.all(np.abs(stage1) <= 1 + 1e-9)
    assert np.all(stage2[:, 1] >= 0) and np.all(np.abs(stage2[:, [0, 2]]) <= 0.5 + 1e-9)
    # Stage 1 acted on estimates: they differ from the truth by perception error, but not by much
    est = np.array([s.estimate for s in result.steps if s.stage == 1 and s.estimate is not None])
    true = np.array([s.true_g for s in result.steps if s.stage == 1 and s.estimate is not None])
    err = np.hypot(*(est - true)[:, :2].T)
    assert 0 < np.median(err) < 1.5


def test_same_result_on_serial_and_process_executors_and_resume(tmp_path, result):
    cfg = load_config(overrides=[*EXPERT, 'executor.type="process"', "executor.workers=1"])
    results, summary = evaluate([CASE], cfg, tmp_path, "test", progress=False)
    assert results[0].final_g == result.final_g and results[0].steps == result.steps
    assert summary["overall_rate"] == 1.0
    stamp = (tmp_path / "cases" / f"{CASE.id}.json").stat().st_mtime_ns
    again, _ = evaluate([CASE], cfg, tmp_path, "test", progress=False)  # resumes: nothing re-run
    assert (tmp_path / "cases" / f"{CASE.id}.json").stat().st_mtime_ns == stamp
    assert again[0].final_g == result.final_g
    assert (tmp_path / "errors.png").stat().st_size > 1000 and (tmp_path / "config.json").exists()
    with pytest.raises(ValueError, match="different configuration"):
        evaluate([CASE], load_config(overrides=[*EXPERT, "seed=1"]), tmp_path, "test", progress=False)


def test_collect_resumes_without_loss_or_duplicates(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["collect", "--trajectories", "2", "--out", str(a)]) == 0
    assert main(["collect", "--trajectories", "1", "--out", str(b)]) == 0  # an interrupted run ...
    assert main(["collect", "--trajectories", "2", "--out", str(b)]) == 0  # ... resumed
    capsys.readouterr()
    sa, sb = DemoStore.open(a / "demos.zarr"), DemoStore.open(b / "demos.zarr")
    assert sa.keys() == sb.keys() == ["traj-00000", "traj-00001"]
    assert sa.content_hash() == sb.content_hash()
    attempts = [json.loads(x) for x in (b / "attempts.jsonl").read_text().splitlines()]
    assert sorted(r["index"] for r in attempts) == [0, 1]
    view = sa.view()
    sample = view[0]
    assert sample["frames"].shape == (2, 2, 64, 64) and sample["actions"].shape == (16, 6)
    assert set(np.unique(view.column("phase"))) <= {0, 1, 2} and 2 in view.column("phase")


def test_demo_cases_cycle_materials_grasps_cells_and_split_is_by_cell():
    spec = load_config().cases
    cases = [demo_case(i, spec, 0) for i in range(288)]
    combos = {(c.material, c.grasp, c.extras["hole_cell"]) for c in cases}
    assert len(combos) == 288
    held = val_cells(spec, 0)
    assert len(held) == 3 and all(0 <= c < 32 for c in held)


def test_samples_padding_and_phases():
    from rodforesight.core.geometry import Geometry
    from rodforesight.core.policy import Frame

    def frame(d):
        g = np.array([0, 0, d, 0, 0.0])
        geom = Geometry(g, np.zeros((2, 3)), 2.0, np.zeros(3), np.eye(3))
        obs = {"side": np.zeros((4, 4), np.uint8), "wrist": np.ones((4, 4), np.uint8)}
        return Frame(obs, True, None, {"geometry": geom})

    log = [(None, frame(-10.0)), (None, frame(-10.0))]
    log += [(np.array([0, 0.25, 0, 0, 0, 0]), frame(-10 + 0.25 * (k + 1))) for k in range(60)]
    s = samples_from_log(log, history=2, horizon=16, execute=4)
    assert s["frames"].shape == (15, 2, 2, 4, 4)
    assert s["phase"][0] == 0 and 1 in s["phase"] and s["phase"][-1] == 2
    assert s["action_valid"][-1].sum() == 4 and np.all(s["actions"][-1][4:] == 0)
