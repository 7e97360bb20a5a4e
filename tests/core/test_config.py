"""Configuration: TOML defaults, overrides, and errors that name the field."""

from __future__ import annotations

import json
import re

import pytest

from rodforesight.core.config import (
    ConfigError,
    RunConfig,
    apply_override,
    build,
    load_config,
    parse_value,
    validate_components,
    write_run_manifest,
)
from rodforesight.core.materials import MATERIALS, get_material
from rodforesight.core.registry import get_registry
from rodforesight.core.task import TaskSpec


def test_defaults_match_the_paper():
    cfg = load_config()
    assert cfg.task.rod.length_mm == 100 and cfg.task.rod.diameter_mm == 4 and cfg.task.rod.elements == 20
    assert cfg.task.contact.stiffness_n_per_m == 1e4
    assert (cfg.task.contact.mu_static, cfg.task.contact.mu_dynamic) == (0.2, 0.15)
    assert cfg.task.hole.diameter_mm(4.0) == 5.0 and cfg.task.hole.depth_mm == 20
    assert cfg.backend.type == "cosserat"
    assert len(cfg.cases.grid) == 32


def test_overrides_and_backend_flag(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('seed = 7\n[task.rod]\nelements = 30\n')
    cfg = load_config(f, ["task.contact.mu_static=0.3", "backend.options.substeps=4"], backend="mujoco")
    assert cfg.seed == 7 and cfg.task.rod.elements == 30 and cfg.task.contact.mu_static == 0.3
    assert cfg.backend.type == "mujoco" and cfg.backend.options == {"substeps": 4}


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("task.rod.elements=abc", "task.rod.elements='abc' must be an integer"),
        ("task.rod.elements=1", "rod.elements=1 must be an integer >= 2"),
        ("task.rod.colour=3", "unknown field 'task.rod.colour'; allowed: length_mm, diameter_mm, elements"),
        ("executor.type=gpu", "executor.type='gpu' is not allowed; allowed: serial, process, ray"),
        ("task.contact.mu_dynamic=0.5", "mu_dynamic=0.5 must lie in"),
        ("seed=-1", "seed=-1 must be an integer >= 0"),
        ("nonsense", "must look like key=value"),
    ],
)
def test_invalid_values_name_field_value_and_allowed(override, message):
    with pytest.raises(ConfigError, match=message.replace("(", "\\(").replace("[", "\\[")):
        load_config(overrides=[override])


def test_parse_value_and_missing_file(tmp_path):
    assert parse_value("3") == 3 and parse_value("1.5") == 1.5 and parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2] and parse_value("cosserat") == "cosserat"
    assert apply_override({}, "a.b=2") == {"a": {"b": 2}}
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")


def test_manifest_has_config_and_versions(tmp_path):
    path = write_run_manifest(tmp_path, load_config(), "test")
    doc = json.loads(path.read_text())
    assert doc["config"]["task"]["rod"]["elements"] == 20
    assert doc["versions"]["numpy"] != "not installed" and doc["command"] == "test"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("executor.workers=0", "executor.workers=0 must be an integer >= 1"),
        ("executor.workers=-2", "executor.workers=-2 must be an integer >= 1"),
        ("cases.in_distribution.xz_mm=-1.0", "cases.in_distribution.xz_mm=-1.0 must be >= 0"),
        ("cases.generalisation.d_mm=[-50.0, 5.0]", "cases.generalisation.d_mm=[-50.0, 5.0] must be [low, high]"),
        ("cases.unseen_min_distance_mm=-3.0", "cases.unseen_min_distance_mm=-3.0 must be >= 0"),
        ("cases.seed=-1", "cases.seed=-1 must be an integer >= 0"),
        ("cases.grid_x_mm=[]", "cases.grid_x_mm=[] must list at least one hole position"),
        ('output_dir=" "', "output_dir=' ' must be a folder name"),
        ("perception.resolution=0", "perception.resolution=0 must lie in [8, 1024]"),
        ("task.stage1.budget=0", "task.stage1.budget=0 must be an integer >= 1"),
        ("task.stage1.stationary_frames=-1", "task.stage1.stationary_frames=-1 must be an integer >= 1"),
        ("task.stage2.proposals=0", "task.stage2.proposals=0 must be an integer >= 1"),
        ("task.stage2.recovery_budget=-1", "task.stage2.recovery_budget=-1 must be an integer >= 0"),
        ("task.stage2.dt_s=0.0", "task.stage2.dt_s=0.0 must be a positive finite number"),
    ],
)
def test_numeric_fields_are_range_checked(override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_config(overrides=[override])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("backend.options.bogus=1", "unknown field 'backend.options.bogus'; allowed: elements, "),
        ('backend.options.elements="x"', "backend.options.elements='x' must be an integer"),
        ("backend.options.substeps=0", "backend.options: cosserat.substeps=0 must be an integer >= 1"),
        ("segmenter.options.swap_prob=2.0", "segmenter.options: segmenter.swap_prob=2.0 must be a probability"),
        ("stage1.options.gain=1", "unknown field 'stage1.options.gain'; allowed: none (it takes no options)"),
        ("stage2.options.tilt_gain=0.0", "unknown field 'stage2.options.tilt_gain'; allowed: checkpoint, "),
        ('stage1.type="expert"', "stage1.type='expert': policy 'expert' (rodforesight) has role stage2, but the "
                                 "stage1 slot needs a stage1 plugin; allowed: servo"),
        ('stage2.type="servo"', "stage2.type='servo': policy 'servo' (rodforesight) has role stage1"),
        ('segmenter.type="geometry"', "has role estimator, but the segmenter slot needs a segmenter plugin"),
        ('perception.estimator="raycast"', "perception.estimator='raycast': perception part 'raycast'"),
        ('backend.type="rodforesight:nope"', "backend.type='rodforesight:nope'"),
    ],
)
def test_plugin_options_and_roles_are_validated_at_load(override, message):
    cfg = load_config(overrides=[override])  # the default Stage 2: the diffusion policy
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate_components(cfg, get_registry())


def test_an_option_out_of_its_range_names_plugin_field_and_range():
    cfg = load_config(overrides=['stage2.type="expert"', "stage2.options.tilt_gain=0.0"])
    with pytest.raises(ConfigError, match=re.escape("stage2.options: expert.tilt_gain=0.0 must lie in (0, 1]")):
        validate_components(cfg, get_registry())


def test_every_builtin_backend_option_class_validates(monkeypatch):
    for backend, option in (("exudyn", "step_size=0.5"), ("mujoco", "bore_segmentz=3")):
        cfg = load_config(overrides=[f"backend.options.{option}"], backend=backend)
        with pytest.raises(ConfigError, match=f"backend.options.*{option.split('=')[0]}"):
            validate_components(cfg, get_registry())
    validate_components(load_config(overrides=["backend.options.substeps=2"]), get_registry())
    validate_components(load_config(overrides=['backend.type="rodforesight:cosserat"']), get_registry())


ALLOY = """
[materials.ti6al4v]
young = 113.8e9
poisson = 0.342
density = 4430.0
yield_stress = 880e6
hardening_modulus = 1.2e9
source = "ASM, Ti-6Al-4V annealed"
"""


def test_materials_file_is_read_into_the_config_and_its_task(tmp_path):
    f = tmp_path / "alloys.toml"
    f.write_text(ALLOY)
    cfg = load_config(materials_file=f)
    assert cfg.materials["ti6al4v"]["young"] == 113.8e9 and cfg.materials_file == str(f)
    assert cfg.task.material("ti6al4v").density == 4430.0 and "ti6al4v" in cfg.task.material_names()
    with pytest.raises(ValueError, match="'ti6al4v' is unknown"):  # nothing was made known process-wide
        get_material("ti6al4v")
    assert "materials" not in cfg.to_dict()["task"]  # the top-level table is the one source
    rebuilt = build(RunConfig, cfg.to_dict())  # a worker rebuilding the config from plain data
    assert rebuilt.materials == cfg.materials and rebuilt.task.material("ti6al4v") == cfg.task.material("ti6al4v")
    assert RunConfig().task.material_names() == tuple(MATERIALS)  # a default config knows the built-ins
    stray = TaskSpec(materials=(rebuilt.task.material("ti6al4v"),))
    with pytest.raises(ConfigError, match="task.materials holds 'ti6al4v': a run's materials come from its"):
        RunConfig(task=stray)  # it would be lost when a worker rebuilds the config from plain data
    j = tmp_path / "alloys.json"
    j.write_text(json.dumps({"materials": {"ti_json": {**cfg.materials["ti6al4v"], "role": "custom"}}}))
    f2 = tmp_path / "run.toml"
    f2.write_text(f'materials_file = "{j}"\n[materials.inline_alloy]\nyoung = 70e9\npoisson = 0.3\n'
                  f'density = 2700.0\nyield_stress = 200e6\nhardening_modulus = 0.5e9\n')
    cfg2 = load_config(f2)
    assert set(cfg2.materials) == {"ti_json", "inline_alloy"} and cfg2.task.material("inline_alloy").young == 70e9


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("[materials.x]\nyoung = 113.8\npoisson = 0.3\ndensity = 4430.0\nyield_stress = 8e8\nhardening_modulus = 0",
         "material 'x': young=113.8 must lie in [1e+06, 2e+12] Pa"),
        ("[materials.x]\nyoung = 1e11\npoisson = 0.7\ndensity = 4430.0\nyield_stress = 8e8\nhardening_modulus = 0",
         "Material 'x': poisson=0.7 must lie in (-1, 0.5)"),
        ("[materials.x]\nyoung = 1e11\npoisson = 0.3\ndensity = 4430.0\nyield_stress = 8e8\nhardening_modulus = 0\n"
         "colour = 1", "material 'x': field 'colour' is unknown; allowed: young, "),
        ("[materials.x]\nyoung = 1e11\npoisson = 0.3\ndensity = 4430.0\nyield_stress = 8e8",
         "material 'x': missing required field 'hardening_modulus'"),
        ('[materials.x]\nyoung = "stiff"\npoisson = 0.3\ndensity = 1.0\nyield_stress = 8e8\nhardening_modulus = 0',
         "Material 'x': young='stiff' must be a finite number"),
        ("[materials.aisi304]\nyoung = 1e11\npoisson = 0.3\ndensity = 4430.0\nyield_stress = 8e8\n"
         "hardening_modulus = 0", "material 'aisi304' is built in; choose another name"),
        ("materials = 3", "top level must have a table 'materials'"),
        ("[materials", "is not valid TOML"),
    ],
)
def test_bad_materials_file_names_material_field_value(tmp_path, body, message):
    f = tmp_path / "m.toml"
    f.write_text(body)
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_config(materials_file=f)


def test_missing_materials_file(tmp_path):
    with pytest.raises(ConfigError, match="materials file .* does not exist"):
        load_config(materials_file=tmp_path / "none.toml")
    with pytest.raises(ConfigError, match="is not a file"):
        load_config(materials_file=tmp_path)
