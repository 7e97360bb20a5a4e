"""Experiment files: the schema's checks name the file and the entry; a user's file runs like the paper's."""

from __future__ import annotations

import json

import pytest

from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.cli.main import main
from rodforesight.core.evaluation.experiment import ExperimentError, load_experiment

MINIMAL = """
[controllers.straight]
stage2 = "straight"
[controllers.expert]
stage2 = "expert"
[controllers.lever]
stage2 = "diffusion"
world_model = "rigid-lever"

[[rows]]
name = "mine"
title = "my two cases"
cases = "mine.json"
controllers = ["straight", "expert"]
paper = { straight = 50 }
"""


def _write(tmp_path, text):
    path = tmp_path / "exp.toml"
    path.write_text(text)
    return path


def test_a_users_experiment_reads_its_cases_beside_it_and_runs(tmp_path):
    committed = json.loads((cases_dir() / "in_distribution.json").read_text())
    (tmp_path / "mine.json").write_text(json.dumps({**committed, "cases": committed["cases"][:1]}))
    exp = load_experiment(_write(tmp_path, MINIMAL))
    row = exp.rows[0]
    assert exp.row_names() == ("mine",) and row.paper == {"straight": 50.0} and row.limit is None
    assert exp.case_file(row, cases_dir()) == tmp_path / "mine.json"
    assert exp.controllers["lever"].components() == [("stage2", "policies", "diffusion"),
                                                      ("world_model", "world_models", "rigid-lever")]
    out = tmp_path / "out"
    assert main(["reproduce", "--experiment", str(tmp_path / "exp.toml"), "--out", str(out)]) == 0
    doc = json.loads((out / "report.json").read_text())
    assert doc["experiment"] == str(tmp_path / "exp.toml") and doc["rows"]["mine"]["cases"] == 1
    assert set(doc["rows"]["mine"]["variants"]) == {"straight", "expert"}


@pytest.mark.parametrize(("edit", "message"), [
    (("controllers = [\"straight\", \"expert\"]", "controllers = [\"straight\"]"),
     "rows.mine.controllers: every row runs the references straight and expert beside its controllers; "
     "'expert' is missing"),
    (("controllers = [\"straight\", \"expert\"]", "controllers = [\"straight\", \"expert\", \"gru\"]"),
     "rows.mine.controllers: 'gru' is not declared; declared: straight, expert, lever"),
    (("straight = 50", "straight = 150"), "rows.mine.paper.straight = 150: an overall success in percent"),
    (("straight = 50", "nobody = 50"), "rows.mine.paper.nobody: not a controller of this experiment"),
    (("world_model = \"rigid-lever\"", "world-model = \"rigid-lever\""),
     "controllers.lever.world-model: unknown key; allowed: install, note, selector, stage2, world_model"),
    (("title = \"my two cases\"", "title = \"\""), "rows[0].title: a row needs a non-empty title"),
    (("[[rows]]", "limit = 3\n[[rows]]"), "controllers.lever.limit: unknown key"),
])
def test_schema_errors_name_the_file_and_the_entry(tmp_path, edit, message):
    path = _write(tmp_path, MINIMAL.replace(*edit))
    with pytest.raises(ExperimentError) as err:
        load_experiment(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_duplicate_rows_and_unreadable_files_are_refused(tmp_path):
    row = MINIMAL[MINIMAL.index("[[rows]]"):]
    with pytest.raises(ExperimentError, match="row 'mine' is declared twice"):
        load_experiment(_write(tmp_path, MINIMAL + row))
    with pytest.raises(ExperimentError, match="cannot be read"):
        load_experiment(_write(tmp_path, "[[rows]\n"))
    with pytest.raises(ExperimentError, match="does not exist"):
        load_experiment(tmp_path / "absent.toml")
