"""The command line: foundation subcommands and user-facing errors."""

from __future__ import annotations

import json

import pytest

from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.cli.main import main


def test_cases_generate_check_and_list(capsys):
    assert main(["cases", "generate", "--check"]) == 0
    assert "DIFFERS" not in capsys.readouterr().out
    assert main(["cases", "list"]) == 0
    assert "90 cases: aisi304 29, c11000 31, carbon_epoxy 30" in capsys.readouterr().out


def test_cases_generate_writes_and_validates(tmp_path, capsys):
    assert main(["cases", "generate", "--out", str(tmp_path), "--set", "cases.seed=5"]) == 0
    assert main(["cases", "validate", str(tmp_path / "generalisation.json")]) == 0
    assert "256 cases" in capsys.readouterr().out


def test_cases_generate_seed_draws_other_cases(tmp_path):
    assert main(["cases", "generate", "--out", str(tmp_path / "a"), "--seed", "5"]) == 0
    assert main(["cases", "generate", "--out", str(tmp_path / "b"), "--set", "cases.seed=5"]) == 0
    drawn = (tmp_path / "a" / "in_distribution.json").read_text()
    assert drawn == (tmp_path / "b" / "in_distribution.json").read_text()
    assert drawn != (cases_dir() / "in_distribution.json").read_text()


def test_malformed_case_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"cases": [{"id": "x", "material": "steel"}]}))
    assert main(["cases", "validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert "(id 'x')" in err and "'material'" in err and "Traceback" not in err


def test_config_show_and_bad_override(capsys):
    assert main(["config", "show", "--set", "seed=3"]) == 0
    assert json.loads(capsys.readouterr().out)["seed"] == 3
    assert main(["config", "show", "--set", 'stage2.type="no-such-policy"']) == 2
    assert "stage2.type='no-such-policy' is not registered; allowed: " in capsys.readouterr().err
    assert main(["config", "show", "--set", "task.rod.elements=x"]) == 2
    assert "task.rod.elements" in capsys.readouterr().err


def test_plugins_lists_kinds(capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    for kind in ("backends:", "policies:", "world_models:", "perception:"):
        assert kind in out


def _one_line_error(err: str, *needles: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_unknown_plugin_option_exits_2_before_anything_runs(tmp_path, capsys):
    for argv in (["run", "--out", str(tmp_path / "run")],
                 ["evaluate", "--out", str(tmp_path / "ev"), "--limit", "1"],
                 ["collect", "--trajectories", "1", "--out", str(tmp_path / "col")],
                 ["config", "show"]):
        assert main([*argv, "--set", "backend.options.bogus=1"]) == 2, argv
        _one_line_error(capsys.readouterr().err, "unknown field 'backend.options.bogus'", "allowed: elements")
    assert not any(tmp_path.iterdir()), "nothing may be written before the config is valid"
    assert main(["run", "--out", str(tmp_path / "r"), "--set", 'stage1.type="expert"']) == 2
    _one_line_error(capsys.readouterr().err, "stage1.type='expert'", "has role stage2", "allowed: servo")
    assert main(["evaluate", "--out", str(tmp_path / "e"), "--stage2", "expert", "--set",
                 "stage2.options.position_gain=true"]) == 2
    _one_line_error(capsys.readouterr().err, "stage2.options.position_gain=True must be a number")
    assert main(["config", "show", "--set", "executor.workers=0"]) == 2
    _one_line_error(capsys.readouterr().err, "executor.workers=0 must be an integer >= 1")


ALLOY = """
[materials.ti6al4v]
young = 113.8e9
poisson = 0.342
density = 4430.0
yield_stress = 880e6
hardening_modulus = 1.2e9
source = "ASM Aerospace Specification Metals, Ti-6Al-4V annealed"
"""


def test_materials_file_alloy_runs_statics_and_an_evaluate_case(tmp_path, capsys):
    mats = tmp_path / "alloys.toml"
    mats.write_text(ALLOY)
    argv = ["statics", "--materials", str(mats), "--material", "ti6al4v", "--tip-force", "0,0,-1", "--json"]
    assert main(argv) == 0
    ti = json.loads(capsys.readouterr().out)
    assert main(["statics", "--tip-force", "0,0,-1", "--json"]) == 0
    steel = json.loads(capsys.readouterr().out)
    assert ti["material"] == "ti6al4v"
    ratio = ti["tip_displacement_mm"][2] / steel["tip_displacement_mm"][2]
    assert abs(ratio - 193.0 / 113.8) < 0.01, "tip deflection scales with 1/E"
    assert main(["statics", "--material", "ti6al4v-nowhere", "--tip-force", "0,0,-1"]) == 2
    _one_line_error(capsys.readouterr().err, "material='ti6al4v-nowhere' is unknown")
    with pytest.raises(SystemExit) as exit_info:  # argparse: usage + one error line, status 2
        main(["statics", "--diameter-mm", "-4", "--tip-force", "0,0,-1"])
    assert exit_info.value.code == 2
    assert "argument --diameter-mm: -4 must be > 0" in capsys.readouterr().err

    src = json.loads((cases_dir() / "in_distribution.json").read_text())
    case = {**src["cases"][0], "id": "ti-000", "material": "ti6al4v"}
    cases = tmp_path / "ti.json"
    cases.write_text(json.dumps({"cases": [case]}))
    assert main(["cases", "validate", str(cases)]) == 2, "without the file the alloy is unknown"
    _one_line_error(capsys.readouterr().err, "'material' = 'ti6al4v' is unknown")
    out = tmp_path / "ev"
    argv = ["evaluate", "--cases", str(cases), "--materials", str(mats), "--limit", "1", "--stage2", "expert",
            "--out", str(out), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["per_material"]["ti6al4v"]["cases"] == 1
    resolved = json.loads((out / "config.json").read_text())["config"]
    assert resolved["materials"]["ti6al4v"]["young"] == 113.8e9, "the run records the material's definition"
