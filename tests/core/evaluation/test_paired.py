"""Paired Stage 2: every variant starts from the same committed hand-off with the same seeds."""

from __future__ import annotations

import pytest

from rodforesight.core.cases import load_cases
from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.config import load_config
from rodforesight.core.evaluation.paired import PairedJob, Stage2Variant, paired_job, success_table


def test_variants_share_the_handoff_and_repeat_exactly():
    case = load_cases(cases_dir() / "in_distribution.json")[0]
    cfg = load_config()
    variants = (
        Stage2Variant("expert", {"type": "expert", "options": {}}),
        Stage2Variant("straight", {"type": "straight", "options": {}}),
        Stage2Variant("expert-again", {"type": "expert", "options": {}}),
    )
    row = paired_job(PairedJob(case.to_dict(), cfg.to_dict(), variants))
    assert row["stage1_success"]
    v = row["variants"]
    assert set(v) == {"expert", "straight", "expert-again"}
    # the same controller from the same hand-off and seeds: the same rollout, after another ran between
    assert v["expert"] == {**v["expert-again"], "wall_s": v["expert"]["wall_s"]}
    # straight never corrects: its final offset is the hand-off offset it started from
    assert abs(v["straight"]["final_radial_mm"] - row["handoff_radial_mm"]) < 0.05
    table = success_table([row], ["expert", "straight"])
    assert table["expert"]["handoffs"] == 1
    assert table["expert"]["stage2_success"] == int(v["expert"]["success"])


def test_variant_specs_parse_labels_options_and_world_models():
    from rodforesight.core.evaluation.paired import parse_variant

    v = parse_variant("gru=diffusion:checkpoint=\"w.safetensors\"+gru:threads=2")
    assert v.name == "gru" and v.stage2 == {"type": "diffusion", "options": {"checkpoint": "w.safetensors"}}
    assert v.world_model == {"type": "gru", "options": {"threads": 2}}
    v = parse_variant("noisy-expert:noise=0.3")
    assert v.name == "noisy-expert:noise=0.3" and v.stage2["options"] == {"noise": 0.3}
    assert parse_variant("straight").world_model["type"] == "none"
    import pytest

    with pytest.raises(ValueError, match="key=value"):
        parse_variant("expert:noise")


def test_paired_report_counts_every_case_and_tests_each_pair():
    from rodforesight.core.evaluation.paired import paired_markdown, paired_report

    def row(i, s1, a, b):
        out = {"a": a, "b": b}
        return {"case_id": f"c{i}", "stage1_success": s1,
                "variants": {} if not s1 else {k: {"success": v, "failure": None if v else "stage2: control budget "
                                                   "exhausted", "steps": 10, "nonconverged_steps": 0,
                                                   "contact_steps": 1} for k, v in out.items()}}

    rows = [row(0, True, True, False), row(1, True, True, False), row(2, True, True, True), row(3, False, 0, 0)]
    rep = paired_report(rows, ["a", "b"])
    assert rep["variants"]["a"]["stage2_success"] == 3 and rep["variants"]["a"]["overall_rate"] == 0.75
    assert rep["mcnemar"]["a vs b"] == {"a_only": 2, "b_only": 0, "p_value": 0.5}
    assert "| a vs b | 2 | 0 | 0.5 |" in paired_markdown(rep)


def test_degraded_handoff_reaches_the_asked_offset_and_tilt():
    import numpy as np

    case = load_cases(cases_dir() / "in_distribution.json")[1]
    cfg = load_config()
    row = paired_job(PairedJob(case.to_dict(), cfg.to_dict(), (Stage2Variant("expert", {"type": "expert"}),),
                               (1.2, 1.5)))
    g = np.asarray(row["degraded_true_g"])
    assert abs(np.hypot(g[0], g[1]) - 1.2) < 0.05 and abs(np.hypot(g[3], g[4]) - 1.5) < 0.05
    assert row["variants"]["expert"]["success"], "the expert recovers a legal, harder hand-off"


def test_a_variant_may_name_its_selector_and_hashes_apart_only_when_it_does():
    from rodforesight.core.evaluation.paired import Stage2Variant, _variant_hash, parse_variant

    v = parse_variant("ens=diffusion:threads=1+gru-ensemble@disagreement:kappa=0.5")
    assert v.name == "ens" and v.world_model["type"] == "gru-ensemble"
    assert v.selector == {"type": "disagreement", "options": {"kappa": 0.5}}
    assert parse_variant("diffusion+gru").selector is None
    with pytest.raises(ValueError, match="followed by a selector name"):
        parse_variant("diffusion+gru@")
    plain = Stage2Variant("s", {"type": "straight", "options": {}})
    h = _variant_hash("sha256:x", plain)
    assert h == _variant_hash("sha256:x", Stage2Variant("s", {"type": "straight", "options": {}}, selector=None))
    assert h != _variant_hash("sha256:x", Stage2Variant("s", {"type": "straight", "options": {}},
                                                        selector={"type": "paper", "options": {}}))
    assert h != _variant_hash("sha256:y", plain)


def test_resume_runs_only_the_missing_variants_from_the_same_handoff(tmp_path):
    import json

    from rodforesight.core.evaluation.paired import run_paired

    case = load_cases(cases_dir() / "in_distribution.json")[0]
    cfg = load_config(overrides=['executor.type="serial"'])
    straight = Stage2Variant("straight", {"type": "straight", "options": {}})
    expert = Stage2Variant("expert", {"type": "expert", "options": {}})
    first = run_paired([case], cfg, [straight], tmp_path, progress=False)[0]
    path = tmp_path / f"{case.id}.json"
    row = json.loads(path.read_text())
    row["variants"]["straight"]["marker"] = "kept"  # proves the straight outcome is reused, not re-run
    path.write_text(json.dumps(row))
    both = run_paired([case], cfg, [straight, expert], tmp_path, progress=False)[0]
    assert both["variants"]["straight"]["marker"] == "kept" and "expert" in both["variants"]
    assert both["handoff_true_g"] == first["handoff_true_g"]
    assert set(json.loads(path.read_text())["variant_inputs"]) == {"straight", "expert"}
    changed = Stage2Variant("straight", {"type": "straight", "options": {}}, selector={"type": "paper"})
    again = run_paired([case], cfg, [changed], tmp_path, progress=False)[0]
    assert "marker" not in again["variants"]["straight"]  # a changed variant runs again


def test_executed_prediction_errors_compare_the_chosen_prediction_with_what_happened():
    from rodforesight.core.evaluation.paired import executed_prediction_errors

    d = {"executed": 4, "predicted_path": [[0, 0, 0, 0, 0]] * 3 + [[0.3, 0.4, 1.0, 1.0, 0.0]],
         "actual_path": [[0, 0, 0, 0, 0]] * 3 + [[0.0, 0.0, 2.0, 0.0, 0.0]]}
    out = executed_prediction_errors([d, {"executed": 4, "chosen": 0}])
    assert out == {"radial_mm": [0.5], "tilt_deg": [1.0], "executed": [4]}


def test_a_one_stage_variant_starts_from_the_initial_pose_and_resumes_without_stage1(tmp_path):
    import json

    from rodforesight.core.evaluation.paired import overall_success, paired_report, run_paired

    case = load_cases(cases_dir() / "in_distribution.json")[0]
    cfg = load_config(overrides=['executor.type="serial"'])
    direct = Stage2Variant("direct", {"type": "full-task-expert", "options": {}})
    straight = Stage2Variant("straight", {"type": "straight", "options": {}})
    row = run_paired([case], cfg, [direct], tmp_path, progress=False)[0]
    o = row["variants"]["direct"]
    assert o["one_stage"] is True and row["stage1_success"] is not None
    # it ran the whole task under the one-stage budget: more controls than Stage 2 alone may take (160)
    assert o["success"] and o["controls"] > 160 and o["controls"] <= 260
    path = tmp_path / f"{case.id}.json"
    stored = json.loads(path.read_text())
    stored["variants"]["direct"]["marker"] = "kept"
    path.write_text(json.dumps(stored))
    both = run_paired([case], cfg, [direct, straight], tmp_path, progress=False)[0]
    assert both["variants"]["direct"]["marker"] == "kept" and "straight" in both["variants"]
    assert both["handoff_true_g"] == row["handoff_true_g"]
    # a Stage 1 miss fails the staged variants, not the one-stage one
    failed = {**both, "stage1_success": False}
    assert overall_success(failed, "direct") and not overall_success(failed, "straight")
    report = paired_report([failed], ["direct", "straight"])
    assert report["variants"]["direct"]["one_stage"] and report["variants"]["direct"]["handoffs"] == 1
    assert report["variants"]["direct"]["overall_rate"] == 1.0 and report["variants"]["straight"]["handoffs"] == 0


def test_a_one_stage_variant_with_a_world_model_is_refused():
    from rodforesight.core.evaluation.paired import is_one_stage

    assert not is_one_stage(Stage2Variant("s", {"type": "straight", "options": {}}))
    bad = Stage2Variant("d", {"type": "full-task-expert", "options": {}}, {"type": "rigid-lever", "options": {}})
    with pytest.raises(ValueError, match="runs without a world model"):
        is_one_stage(bad)
