"""``rodforesight compare``: the open-loop plan reaches its hand-off; a short real run writes the report."""

import json

import numpy as np
import pytest

from rodforesight.core.cases import InsertionCase
from rodforesight.core.cli.main import main
from rodforesight.core.geometry import g_from_tip, rotvec_to_matrix, straight_pose
from rodforesight.core.physics.compare import plan_actions


def test_plan_reaches_the_misaligned_handoff_then_pushes():
    case = InsertionCase("p", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (12.0, -7.0, -70.0, 9.0, -14.0), 0)
    acts = plan_actions(case, 100.0, 20.0, 0.3, 1.5, 200, 17.0)
    assert np.abs(acts[:, :3]).max() <= 1.0 + 1e-12 and np.abs(acts[:, 3:]).max() <= 1.0 + 1e-12
    pose = straight_pose(case.initial_g, 100.0)
    c, R = pose.point(20.0), pose.rotation
    pushes = acts[:, 1] == 0.25
    first_push = int(np.argmax(pushes & np.all(acts[:, [0, 2, 3, 4, 5]] == 0, axis=1)))
    for a in acts[:first_push]:
        c, R = c + a[:3], rotvec_to_matrix(np.radians(a[3:])) @ R
    g = g_from_tip(c + R @ np.array([0.0, 80.0, 0.0]), R[:, 1])
    assert np.allclose(g, [0.3, 0.0, -2.0, 1.5, 0.0], atol=1e-6)
    assert len(acts) - first_push == 76  # (17 + 2) mm at 0.25 mm


def test_compare_writes_report_tables_plots_and_manifest(tmp_path):
    cases = tmp_path / "cases.json"
    cases.write_text(
        json.dumps(
            {
                "cases": [
                    {
                        "id": "near",
                        "material": "aisi304",
                        "diameter_mm": 4.0,
                        "grasp": 2,
                        "hole_offset_mm": [0, 0, 0],
                        "initial": {
                            "x_mm": 0.5,
                            "z_mm": 0.0,
                            "d_mm": -4.0,
                            "theta_x_deg": 1.0,
                            "theta_z_deg": 0.0,
                        },
                        "seed": 0,
                    }
                ]
            }
        )
    )
    out = tmp_path / "cmp"
    rc = main(
        [
            "compare",
            "--backends",
            "mujoco,exudyn",
            "--cases",
            str(cases),
            "--out",
            str(out),
            "--max-steps",
            "16",
            "--target-depth-mm",
            "1",
            "--no-end-cases",
        ]
    )
    assert rc == 0
    report = (out / "report.md").read_text()
    assert "| mujoco |" in report and "| exudyn |" in report and "## Insertion, case near" in report
    for f in ("near_tip.png", "near_errors.png", "config.json", "results.json"):
        assert (out / f).stat().st_size > 0
    res = json.loads((out / "results.json").read_text())
    row = res["cases"]["near"]["backends"]["exudyn"]
    assert row["failure"] is None and row["deviation"]["pre_contact_max_mm"] < 0.01
    assert abs(res["statics"]["mujoco"][0]["error_pct"]) < 2.0
    assert json.loads((out / "config.json").read_text())["command"] == "compare"


def test_compare_rejects_unknown_reference(tmp_path):
    with pytest.raises(SystemExit):
        main(["compare", "--backends", "mujoco", "--out"])  # --out needs a value
    assert main(["compare", "--backends", "mujoco", "--reference", "exudyn", "--out", str(tmp_path)]) == 2


def test_holder_gap_measures_face_edge_and_bore():
    from rodforesight.core.physics.compare import holder_gap_mm

    line = np.array([[0.0, -50.0, 0.0], [0.0, -5.0, 0.0]])
    assert holder_gap_mm(line, 2.0, 2.5, 20.0, 20.0) == pytest.approx(np.hypot(2.5, 5.0) - 2.0, abs=1e-9)
    inside = np.array([[0.3, -10.0, 0.0], [0.3, 10.0, 0.0]])
    assert holder_gap_mm(inside, 2.0, 2.5, 20.0, 20.0) == pytest.approx(0.2, abs=1e-9)
    # tilted across the entry edge: the gap between nodes 5 mm apart is found by resampling
    tilted = np.array([[0.0, -2.5, -1.0], [0.0, 2.5, 0.0]])  # both nodes clear: gaps 0.92 and 0.5
    y = -0.4 / 1.04  # the closest approach to the edge circle, from d/dy [(2 + 0.2 y)^2 + y^2] = 0
    closest = np.hypot(2.0 + 0.2 * y, y) - 2.0
    assert closest < 0
    assert holder_gap_mm(tilted, 2.0, 2.5, 20.0, 20.0) == pytest.approx(closest, abs=2e-3)
    on_face = np.array([[8.0, -20.0, 0.0], [8.0, -1.0, 0.0]])
    assert holder_gap_mm(on_face, 2.0, 2.5, 20.0, 20.0) == pytest.approx(-1.0, abs=1e-9)
