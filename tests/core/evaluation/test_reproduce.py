"""``rodforesight reproduce``: declared rows, a two-case smoke run that resumes, clear refusals."""

from __future__ import annotations

import json

import pytest

from rodforesight.core.cli.main import main
from rodforesight.core.evaluation.reproduce import MISSING, ROWS, controllers, reproduce_markdown


def test_rows_are_declared_with_references_and_the_papers_numbers():
    names = [r.name for r in ROWS]
    assert len(set(names)) == len(names) and "id90" in names
    for row in ROWS:
        assert {"straight", "expert"} <= set(row.variants), row.name  # references beside every learned row
    id90 = next(r for r in ROWS if r.name == "id90")
    assert id90.paper == {"no-wm": 88.9, "gru": 96.7}
    available = controllers("compact", {})
    assert available["gru"].world_model["type"] == "gru" and available["no-wm"].world_model["type"] == "none"
    assert available["gru-ensemble"].selector == {"type": "disagreement", "options": {}}
    assert isinstance(controllers("paper", {})["gru"], str)  # the paper profile needs its weights


def test_a_two_case_row_runs_resumes_and_reports(tmp_path, capsys):
    out = tmp_path / "repro"
    argv = ["reproduce", "--only", "id90", "--limit", "2", "--variant", "straight", "--variant", "expert",
            "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "report.json").read_text())
    row = doc["rows"]["id90"]
    assert row["cases"] == 2 and set(row["variants"]) == {"straight", "expert"}
    assert row["mcnemar"]["straight vs expert"]["p_value"] <= 1.0
    assert sorted(p.name for p in (out / "id90" / "cases").glob("*.json")) == ["id-000.json", "id-001.json"]
    md = (out / "report.md").read_text()
    assert "| id90 | 2 | " in md and all(k in md for k in MISSING)
    first = row["variants"]["expert"]
    assert main(argv) == 0  # resumes: nothing to run, the same outcomes
    again = json.loads((out / "report.json").read_text())["rows"]["id90"]
    assert again["variants"]["expert"] == first and again["wall_s_this_run"] < row["wall_s_this_run"]


def test_unknown_rows_and_controllers_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "--only", "nope", "--out", str(tmp_path)])
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_the_markdown_lists_rows_not_run_with_their_reason():
    doc = {"profile": "compact", "rows": {}, "missing_rows": {"x": "needs y"}, "wall_s_this_run": 0.0}
    assert "| x | – | – | – | not run: needs y |" in reproduce_markdown(doc)
