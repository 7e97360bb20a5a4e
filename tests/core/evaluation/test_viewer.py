"""The episode viewer: a Rerun recording of a real short episode, read back with Rerun's own reader."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from rodforesight.core.cases import InsertionCase
from rodforesight.core.cli.main import main
from rodforesight.core.config import load_config
from rodforesight.core.evaluation.campaign import evaluate
from rodforesight.core.evaluation.viewer import ViewerUnavailable, recording_entities, require_rerun, write_recording
from rodforesight.core.policy import Frame
from rodforesight.core.rollout.trace import TracingPlant, load_trace, trace_arrays

pytest.importorskip("rerun", reason="the viewer's optional dependency: pip install 'rodforesight[viz]'")

# a short real episode of the default (learned) system: the case starts near the hand-off pose, so Stage 1
# is a few controls, and Stage 2 has a budget of three decisions
CASE = InsertionCase("near", "aisi304", 4.0, 0, (0.0, 0.0, 0.0), (0.8, -0.6, -13.0, 1.0, -0.8), 3)
SHORT = ["task.stage2.budget=12"]

SCENE = {"world/holder", "world/hole", "world/rod", "world/rod/tip", "world/gripper", "world/estimate",
         "world/estimate/tip", "cameras/side/labels", "cameras/side/depth", "cameras/wrist/labels",
         "cameras/wrist/depth", "errors/radial_mm/true", "errors/radial_mm/estimate", "errors/tilt_deg/true",
         "errors/tilt_deg/estimate", "contact/force_n", "stage", "status", "summary", "world/decision/candidates",
         "world/decision/chosen", "world/decision/actual"}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = load_config(overrides=SHORT)
    assert cfg.stage2.type == "diffusion" and cfg.world_model.type == "rigid-lever"  # the default system
    results, _ = evaluate([CASE], cfg, out, "test", progress=False, view=True)
    assert results[0].stage1_success, results[0].failure
    return out


def test_run_with_view_writes_a_recording_of_every_entity_on_the_control_timeline(run_dir):
    result = json.loads((run_dir / "cases" / "near.json").read_text())
    steps, decisions = result["steps"], result["decisions"]
    assert len(decisions) >= 2 and all(len(d["candidate_paths"]) == 8 for d in decisions)
    entities = recording_entities(run_dir / "view" / "near.rrd")
    assert SCENE <= set(entities), SCENE - set(entities)
    points = len(steps) + 1  # the initial configuration and the state after every step
    for name in ("world/rod", "world/gripper", "errors/radial_mm/true", "contact/force_n", "stage"):
        assert entities[name] == points, (name, entities[name], points)
    assert entities["world/decision/candidates"] == len(decisions)
    assert entities["world/holder"] == 0  # static
    trace = load_trace(run_dir / "traces" / "near.npz")
    assert entities["cameras/side/labels"] == int(np.sum(trace["image_index"] >= 0)) > len(decisions)
    # the trace is the episode the result records: the same true g at every time point
    assert np.allclose(trace["g"][1:], np.array([s["true_g"] for s in steps]), atol=1e-4)
    assert trace["centreline"].shape[1:] == (21, 3) and trace["labels"].dtype == np.uint8


def test_view_command_writes_a_recording_from_a_case_file(run_dir, tmp_path, capsys):
    out, still = tmp_path / "one.rrd", tmp_path / "still.png"
    assert main(["view", str(run_dir / "cases" / "near.json"), "--out", str(out), "--still", str(still)]) == 0
    printed = capsys.readouterr().out
    assert "near:" in printed and "re-simulating" not in printed and "open with: rerun" in printed
    assert recording_entities(out) == recording_entities(run_dir / "view" / "near.rrd")
    assert still.stat().st_size > 20_000  # the matplotlib still of the last decision
    assert main(["view", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_steps_without_estimate_or_images_are_recorded_with_the_estimate_cleared(tmp_path):
    """Steps may carry the true geometry only (no estimate, no rendered views): the viewer keeps going."""
    from rodforesight.core.evaluation.views import straight_geometry
    from rodforesight.core.task import TaskSpec

    task = TaskSpec()
    geoms = [straight_geometry(task, CASE, np.asarray(CASE.initial_g) + [0, 0, i, 0, 0]) for i in range(4)]

    class Plant:
        def __init__(self):
            self.i = 0

        def reset(self, case, seed):
            return Frame(None, True, np.zeros(5), {"geometry": geoms[0]})

        def apply(self, action):
            self.i += 1
            obs = {"side": np.zeros((8, 8), np.uint8), "wrist": np.ones((8, 8), np.uint8)} if self.i == 2 else None
            est = None if self.i % 2 else np.asarray(geoms[self.i].g)
            info = type("Info", (), {"contact_force_n": np.zeros(3)})()
            return Frame(obs, est is not None, est, {"geometry": geoms[self.i]}), info

    plant = TracingPlant(Plant())
    plant.reset(CASE, 0)
    steps = []
    for _ in range(3):
        frame, _ = plant.apply(np.zeros(6))
        steps.append({"stage": 2, "true_g": [float(v) for v in frame.info["geometry"].g], "contact_force_n": 0.0,
                      "estimate": None if frame.estimate is None else frame.estimate.tolist()})
    trace = trace_arrays(plant.frames, steps)
    assert trace["image_index"].tolist() == [-1, -1, 0, -1] and np.isnan(trace["estimate"][1]).all()
    result = {"case_id": "fake", "steps": steps, "decisions": [], "stage1_success": True, "success": False,
              "failure": "stage2: control budget exhausted"}
    entities = recording_entities(write_recording(result, trace, tmp_path / "f.rrd", load_config().to_dict()))
    assert entities["world/rod"] == 4 and entities["cameras/side/labels"] == 1
    assert entities["world/estimate"] == 4  # logged or cleared at every time point
    assert entities["errors/radial_mm/estimate"] == 2  # time points 0 and 2


def test_missing_rerun_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ViewerUnavailable, match=r"pip install 'rodforesight\[viz\]'"):
        require_rerun()
