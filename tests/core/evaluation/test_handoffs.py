"""``rodforesight handoffs``: Stage 1 alone, exactly the Stage 1 of a full episode, its summary and resume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rodforesight.core.cases import load_cases
from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.cli.main import main
from rodforesight.core.config import load_config
from rodforesight.core.evaluation.handoffs import handoff_summary, run_handoffs
from rodforesight.core.evaluation.jobs import run_case

SERIAL = ['executor.type="serial"', "perception.resolution=64", 'stage2.type="straight"', 'world_model.type="none"']


@pytest.fixture(scope="module")
def case():
    return load_cases(cases_dir() / "in_distribution.json")[0]


def test_stage1_alone_hands_off_where_the_full_episode_does(case, tmp_path):
    cfg = load_config(overrides=SERIAL)
    records, summary = run_handoffs([case], cfg, tmp_path, "test", progress=False)
    full = run_case(case, cfg)
    rec = records[0]
    assert rec["success"] == full.stage1_success and rec["controls"] == full.stage1_steps
    np.testing.assert_array_equal(rec["true_g"], full.handoff_true_g)
    np.testing.assert_array_equal(rec["estimate"], full.handoff_estimate)
    assert summary["stage1_success"] == int(full.stage1_success)
    # resume: the stored record is kept, not run again
    stored = (tmp_path / "cases" / f"{case.id}.json").read_text()
    again, _ = run_handoffs([case], cfg, tmp_path, "test", progress=False)
    assert again[0]["wall_s"] == rec["wall_s"] and (tmp_path / "cases" / f"{case.id}.json").read_text() == stored


def test_summary_counts_every_case_and_describes_the_successful_ones():
    ok = [{"success": True, "radial_mm": r, "tilt_deg": t, "controls": 50, "wall_s": 1.0,
           "estimate_error": {"lateral_mm": 0.1, "depth_mm": 0.2, "tilt_deg": 0.3}}
          for r, t in zip(np.linspace(0.1, 1.0, 10), np.linspace(0.5, 2.3, 10), strict=True)]
    bad = {"success": False, "failure": "stage1: motion budget exhausted", "wall_s": 2.0}
    s = handoff_summary([*ok, bad])
    assert s["cases"] == 11 and s["stage1_success"] == 10 and s["stage1_rate"] == pytest.approx(10 / 11)
    assert s["radial_mm"]["median"] == pytest.approx(0.55) and s["tilt_deg"]["p90"] == pytest.approx(2.12)
    assert s["failures"] == ["stage1: motion budget exhausted"]


def test_command_prints_the_table_and_writes_the_summary(tmp_path, capsys):
    args = ["handoffs", "--limit", "1", "--out", str(tmp_path)] + [a for s in SERIAL for a in ("--set", s)]
    assert main(args) == 0
    assert "true tilt at hand-off" in capsys.readouterr().out
    assert json.loads((tmp_path / "summary.json").read_text())["cases"] == 1
