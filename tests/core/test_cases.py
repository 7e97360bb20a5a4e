"""Case sets: schema validation, JSON round trip, deterministic regeneration of the committed files."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from rodforesight.core.cases import (
    CaseFileError,
    CaseRanges,
    CaseSetSpec,
    InsertionCase,
    cases_from_obj,
    dump_cases,
    generate_all,
    load_cases,
)
from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.materials import Material, get_material
from rodforesight.core.task import TaskSpec


def test_committed_sets_regenerate_byte_identically():
    spec = CaseSetSpec()
    for stem, cases in generate_all(spec).items():
        text = dump_cases(cases, {"set": stem, "generator_seed": spec.seed, "count": len(cases)})
        assert (cases_dir() / f"{stem}.json").read_text() == text, stem


def test_set_sizes_and_material_counts():
    sets = {stem: load_cases(cases_dir() / f"{stem}.json") for stem in generate_all()}
    assert Counter(c.material for c in sets["in_distribution"]) == {"aisi304": 29, "c11000": 31,
                                                                      "carbon_epoxy": 30}
    assert Counter(c.material for c in sets["generalisation"]) == {"aisi304": 88, "c11000": 87,
                                                                     "carbon_epoxy": 81}
    base = sets["in_distribution"]
    for stem, field, value in [("diameter_3mm", "diameter_mm", 3.0), ("diameter_5mm", "diameter_mm", 5.0),
                               ("material_al6061_t6", "material", "al6061_t6"),
                               ("material_pa66", "material", "pa66")]:
        assert len(sets[stem]) == 90
        for a, b in zip(base, sets[stem], strict=True):
            assert getattr(b, field) == value and a.initial == b.initial and a.grasp == b.grasp


def test_ranges_and_grid():
    spec = CaseSetSpec()
    grid = spec.grid
    assert len(grid) == 32
    for c in load_cases(cases_dir() / "in_distribution.json"):
        x, z, d, tx, tz = c.initial
        assert abs(x) <= 24 and abs(z) <= 24 and -85 <= d <= -60 and abs(tx) <= 20 and abs(tz) <= 20
        assert spec.cell_of(c.hole_offset_mm) is not None
    gen = load_cases(cases_dir() / "generalisation.json")
    for c in gen:
        assert spec.cell_of(c.hole_offset_mm) is None
        assert np.min(np.linalg.norm(np.asarray(grid) - c.hole_offset_mm, axis=1)) >= 3.0
    init = np.array([c.initial for c in gen])
    assert np.abs(init[:, :2]).max() > 24 or np.abs(init[:, 3:]).max() > 20, "generalisation must be broader"


def test_round_trip_keeps_extras():
    case = load_cases(cases_dir() / "in_distribution.json")[0]
    again = InsertionCase.from_dict(json.loads(json.dumps(case.to_dict())))
    assert again == case and again.extras == case.extras


def _doc(**change):
    entry = {"id": "a", "material": "aisi304", "diameter_mm": 4.0, "grasp": 1, "hole_offset_mm": [0, 0, 0],
             "initial": {"x_mm": 1, "z_mm": 2, "d_mm": -70, "theta_x_deg": 3, "theta_z_deg": 4}, "seed": 0}
    entry.update(change)
    return {"cases": [entry]}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"material": "oak"}, "cases\\[0\\] \\(id 'a'\\): field 'material' = 'oak' is unknown"),
        ({"grasp": 3}, "field 'grasp' = 3 must be 0, 1 or 2"),
        ({"diameter_mm": "4"}, "field 'diameter_mm' = '4' must be a finite number"),
        ({"hole_offset_mm": [0, 0]}, "field 'hole_offset_mm'"),
        ({"initial": {"x_mm": 1}}, "missing required field 'initial.z_mm'"),
        ({"seed": -1}, "field 'seed'"),
        ({"id": ""}, "field 'id'"),
    ],
)
def test_malformed_case_names_case_and_field(change, message):
    with pytest.raises(CaseFileError, match=message):
        cases_from_obj(_doc(**change))


def test_duplicate_ids_and_bad_files(tmp_path):
    doc = _doc()
    doc["cases"].append(dict(doc["cases"][0]))
    with pytest.raises(CaseFileError, match="duplicate id 'a'"):
        cases_from_obj(doc)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CaseFileError, match="not valid JSON"):
        load_cases(bad)
    with pytest.raises(CaseFileError, match="does not exist"):
        load_cases(tmp_path / "missing.json")


def _case(material: str) -> dict:
    return {"id": "m-0", "material": material, "diameter_mm": 4.0, "grasp": 1, "hole_offset_mm": [0, 0, 0],
            "initial": {"x_mm": 1, "z_mm": 2, "d_mm": -70, "theta_x_deg": 3, "theta_z_deg": 4}, "seed": 0}


def test_a_given_material_is_accepted_and_an_unknown_one_names_the_ways_to_add_it():
    unknown = r"'material' = 'inconel718' is unknown; allowed: aisi304\|.*materials file"
    with pytest.raises(CaseFileError, match=unknown):
        InsertionCase.from_dict(_case("inconel718"))
    inconel = Material("inconel718", 200e9, 0.29, 8190.0, 1030e6, 1.5e9, "custom", "test")
    task = TaskSpec(materials=(inconel,))
    assert cases_from_obj({"cases": [_case("inconel718")]}, materials=task.material_names())[0].material == "inconel718"
    assert task.material("inconel718").yield_stress == 1030e6 and get_material("inconel718", [inconel]) == inconel
    with pytest.raises(ValueError, match="'aisi304' is built in"):
        TaskSpec(materials=(Material("aisi304", 1e9, 0.3, 1000.0, 1e6, 0.0),))
    with pytest.raises(CaseFileError, match="unknown"):  # nothing was made known process-wide
        InsertionCase.from_dict(_case("inconel718"))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"grid_x_mm": ()}, "grid_x_mm=[] must list at least one hole position"),
        ({"generalisation_offset_mm": (32.0, 0.0, 32.0)}, "generalisation_offset_mm[1]=0.0 must be > 0"),
        ({"unseen_min_distance_mm": -1.0}, "unseen_min_distance_mm=-1.0 must be >= 0"),
        ({"seed": -5}, "seed=-5 must be an integer >= 0"),
        ({"in_distribution": {"tilt_deg": 90.0}}, "tilt_deg=90.0 must be < 80 degrees"),
        ({"in_distribution": {"d_mm": (-60.0, -85.0)}}, "d_mm=[-60.0, -85.0] must be [low, high] with low <= high"),
    ],
)
def test_case_set_spec_ranges(changes, message):
    import re
    from dataclasses import replace

    with pytest.raises(ValueError, match=re.escape(message)):
        if "in_distribution" in changes:
            CaseRanges(**changes["in_distribution"])
        else:
            replace(CaseSetSpec(), **changes)
