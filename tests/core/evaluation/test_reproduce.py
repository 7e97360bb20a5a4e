"""``rodforesight reproduce``: declared rows, a two-case smoke run that resumes, clear refusals."""

from __future__ import annotations

import json
import math

import pytest

from rodforesight.core.cli.main import main
from rodforesight.core.evaluation.experiment import available, load_experiment
from rodforesight.core.evaluation.reproduce import reproduce_markdown

PAPER = load_experiment("paper")


def test_the_papers_rows_declare_references_and_the_papers_numbers():
    names = PAPER.row_names()
    assert len(set(names)) == len(names) and "id90" in names
    for row in PAPER.rows:
        assert {"straight", "expert"} <= set(row.controllers), row.name  # references beside every learned row
        assert {"no-wm", "gru", "rigid-lever"} <= set(row.controllers), row.name  # first proposal, GRU, default
    id90 = next(r for r in PAPER.rows if r.name == "id90")
    assert id90.paper["no-wm"] == 88.9 and id90.paper["gru"] == 96.7
    assert id90.paper["one-stage-diffusion"] == 1.1 and id90.paper["one-stage-bc"] == 0.0
    assert {"one-stage-diffusion", "one-stage-bc"} <= set(id90.controllers)
    variants = available(PAPER)
    assert variants["gru"].world_model["type"] == "gru" and variants["no-wm"].world_model["type"] == "none"
    assert variants["gru-ensemble"].selector == {"type": "disagreement", "options": {}}
    assert variants["gru-margin"].selector == {"type": "margin", "options": {}}
    assert variants["rigid-lever"].world_model == {"type": "rigid-lever", "options": {}}  # takes no weights
    assert isinstance(available(PAPER, profile="paper")["gru"], str)  # the paper profile needs its weights
    assert isinstance(available(PAPER, profile="paper")["one-stage-diffusion"], str)
    assert variants["one-stage-bc"].stage2["type"] == "transformer-bc"


def test_diameter_rows_run_their_own_weight_set(tmp_path):
    rows = {r.name: r for r in PAPER.rows}
    assert rows["diameter-3"].weight_set == rows["diameter-5"].weight_set == "diameters"
    assert rows["id90"].weight_set == ""
    missing = available(PAPER, weight_set="nothing-shipped")
    assert "compact-nothing-shipped.safetensors" in missing["gru"]
    assert "'nothing-shipped' weights for 'diffusion'" in missing["no-wm"]
    assert missing["straight"].stage2["type"] == "straight"  # the references still run
    given = {"nothing-shipped/diffusion": str(tmp_path / "p.safetensors"), "nothing-shipped/gru": str(tmp_path / "g")}
    chosen = available(PAPER, weights=given, weight_set="nothing-shipped")
    assert chosen["gru"].stage2["options"]["checkpoint"] == given["nothing-shipped/diffusion"]
    assert chosen["gru"].world_model["options"]["checkpoint"] == given["nothing-shipped/gru"]
    assert isinstance(chosen["gru-ensemble"], str) and isinstance(chosen["anchored"], str)  # not in the set
    assert chosen["rigid-lever"].world_model["type"] == "rigid-lever"  # weightless components need no set
    assert "checkpoint" not in available(PAPER)["gru"].stage2["options"]  # other rows: shipped compact


def test_a_two_case_row_runs_resumes_and_reports(tmp_path, capsys):
    out = tmp_path / "repro"
    argv = ["reproduce", "--only", "id90", "--limit", "2", "--variant", "straight", "--variant", "expert",
            "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "report.json").read_text())
    row = doc["rows"]["id90"]
    assert row["cases"] == 2 and set(row["variants"]) == {"straight", "expert"}
    pair = row["mcnemar"]["straight vs expert"]
    n, k = pair["a_only"] + pair["b_only"], min(pair["a_only"], pair["b_only"])
    exact = min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)  # two-sided exact McNemar
    assert n <= 2 and pair["p_value"] == pytest.approx(exact)
    assert sorted(p.name for p in (out / "id90" / "cases").glob("*.json")) == ["id-000.json", "id-001.json"]
    md = (out / "report.md").read_text()
    assert "| id90 | 2 | " in md
    first = row["variants"]["expert"]
    assert main(argv) == 0  # resumes: nothing to run, the same outcomes
    again = json.loads((out / "report.json").read_text())["rows"]["id90"]
    assert again["variants"]["expert"] == first and again["wall_s_this_run"] < row["wall_s_this_run"]


def test_unknown_rows_controllers_and_weights_are_refused(tmp_path, capsys):
    assert main(["reproduce", "--only", "nope", "--out", str(tmp_path / "a")]) != 0
    assert "row 'nope' is not in experiment paper.toml; rows: id90," in capsys.readouterr().err
    assert main(["reproduce", "--variant", "nope", "--out", str(tmp_path / "b")]) != 0
    assert "controller 'nope' is not in experiment paper.toml" in capsys.readouterr().err
    assert main(["reproduce", "--weights", "gru=missing.safetensors", "--out", str(tmp_path / "c")]) != 0
    assert "weights for 'gru': 'missing.safetensors' does not exist" in capsys.readouterr().err
    assert main(["reproduce", "--experiment", "nope", "--out", str(tmp_path / "d")]) != 0
    assert "experiment 'nope' is neither a file nor a shipped experiment; shipped: paper" in capsys.readouterr().err


def test_a_rows_controllers_not_installed_are_reported_not_run():
    from rodforesight.core.evaluation.experiment import Controller, resolve

    why = resolve(Controller("x", "diffusion", world_model="not-a-model", install="pip install x-wm"))
    assert why == "world model 'not-a-model' is not installed (pip install x-wm)"


def test_one_stage_controllers_show_no_stage1_and_count_every_case():
    from rodforesight.core.evaluation.paired import paired_report
    from rodforesight.core.evaluation.reproduce import per_material

    ok = {"success": True, "failure": None, "steps": 10, "nonconverged_steps": 0, "contact_steps": 0}
    bad = {**ok, "success": False, "failure": "stage2: control budget exhausted"}
    rows = [  # Stage 1 missed on the second case: the staged controller fails there, the direct one may not
        {"case_id": "a", "material": "m", "stage1_success": True,
         "variants": {"straight": ok, "direct": {**bad, "one_stage": True}}},
        {"case_id": "b", "material": "m", "stage1_success": False, "variants": {"direct": {**ok, "one_stage": True}}},
    ]
    rep = paired_report(rows, ["straight", "direct"])
    assert rep["variants"]["direct"]["handoffs"] == 2 and rep["variants"]["direct"]["overall_rate"] == 0.5
    assert rep["variants"]["straight"]["handoffs"] == 1 and rep["variants"]["straight"]["overall_rate"] == 0.5
    assert rep["mcnemar"]["straight vs direct"]["a_only"] == 1 and rep["mcnemar"]["straight vs direct"]["b_only"] == 1
    assert per_material(rows, ["straight", "direct"]) == {"m": {"straight": [1, 2], "direct": [1, 2]}}
    rep["row"] = {"paper": {"direct": 1.1}, "target": {}, "not_run": {}, "note": ""}
    md = reproduce_markdown({"profile": "compact", "rows": {"id90": rep}, "missing_rows": {}, "wall_s_this_run": 1})
    assert "| id90 | 2 | – (one stage) | direct | – | 50.0 | 1.1 | – |" in md
    assert "| id90 | 2 | 1/2 | straight | 1/1 | 50.0 |" in md
