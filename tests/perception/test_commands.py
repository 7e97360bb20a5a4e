"""The render, simulate and perception-check commands write what they promise."""

import json

import numpy as np
import pytest
from PIL import Image

from rodforesight.core.cli.main import main


def test_render_writes_views_scene_and_manifest(tmp_path):
    assert main(["render", "--case", "id-004", "--out", str(tmp_path), "--resolution", "96"]) == 0
    for name in (
        "side_labels.png",
        "side_depth.png",
        "wrist_labels.png",
        "wrist_depth.png",
        "views.png",
        "scene3d.png",
        "cameras.json",
        "config.json",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    img = np.asarray(Image.open(tmp_path / "side_labels.png"))
    assert img.shape[:2] == (96, 96)
    cams = json.loads((tmp_path / "cameras.json").read_text())
    assert set(cams) == {"side", "wrist"} and cams["side"]["width"] == 96
    manifest = json.loads((tmp_path / "config.json").read_text())
    assert manifest["command"] == "render" and "versions" in manifest


def test_render_straight_generalisation_case(tmp_path):
    from rodforesight.core.cli.arguments import cases_dir

    path = cases_dir() / "generalisation.json"
    assert (
        main(["render", "--cases", str(path), "--case", "gen-003", "--straight", "--out", str(tmp_path)]) == 0
    )
    assert (tmp_path / "views.png").exists()


def test_simulate_replays_json_and_npy_actions(tmp_path):
    acts = [[0.5, 0.5, 0.0, 0.0, 0.0, 0.0]] * 4 + [[3.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
    (tmp_path / "a.json").write_text(json.dumps(acts))
    out = tmp_path / "run"
    assert (
        main(
            [
                "simulate",
                "--case",
                "id-001",
                "--actions",
                str(tmp_path / "a.json"),
                "--out",
                str(out),
                "--segmenter",
                "oracle",
                "--resolution",
                "32",
            ]
        )
        == 0
    )
    doc = json.loads((out / "trajectory.json").read_text())
    assert doc["actions_run"] == 5 and len(doc["steps"]) == 6
    g = np.array([s["g"] for s in doc["steps"]])
    assert g[4, 0] - g[0, 0] == pytest.approx(2.0, abs=0.05)  # four 0.5 mm moves in x
    assert doc["steps"][-1]["clipped"] and doc["steps"][-1]["action_applied"][0] == 1.0
    assert (out / "trajectory.png").exists() and (out / "config.json").exists()
    np.save(tmp_path / "a.npy", np.array(acts))
    assert (
        main(
            [
                "simulate",
                "--case",
                "id-001",
                "--actions",
                str(tmp_path / "a.npy"),
                "--out",
                str(out),
                "--segmenter",
                "oracle",
                "--resolution",
                "32",
            ]
        )
        == 0
    )
    doc2 = json.loads((out / "trajectory.json").read_text())
    np.testing.assert_allclose([s["g"] for s in doc2["steps"]], g)


def test_simulate_rejects_bad_actions(tmp_path, capsys):
    (tmp_path / "bad.json").write_text(json.dumps([[1, 2, 3]]))
    assert (
        main(
            ["simulate", "--case", "id-001", "--actions", str(tmp_path / "bad.json"), "--out", str(tmp_path)]
        )
        == 2
    )
    assert "[N, 6]" in capsys.readouterr().err


def test_perception_check_json(tmp_path, capsys):
    from rodforesight.core.cases import load_cases, save_cases
    from rodforesight.core.cli.arguments import cases_dir

    few = tmp_path / "few.json"
    save_cases(few, load_cases(cases_dir() / "in_distribution.json")[:6])
    assert (
        main(
            [
                "perception-check",
                "--cases",
                str(few),
                "--resolutions",
                "64",
                "--json",
                "--out",
                str(tmp_path / "pc"),
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["cases"] == 6
    rows = {(r["sensing"], r["segmenter"], r["region"]): r for r in report["results"]}
    assert set(rows) == {
        (p, s, g)
        for p in ("clean", "realistic")
        for s in ("oracle", "noisy")
        for g in ("initial", "handoff", "inserted")
    }
    assert rows["clean", "oracle", "handoff"]["radial_mm"]["median"] < 1.0
    assert rows["realistic", "oracle", "handoff"]["radial_mm"]["median"] < 2.0
    assert (tmp_path / "pc" / "report.json").exists() and (tmp_path / "pc" / "config.json").exists()


def test_bench_perception_times_every_part_per_profile(capsys):
    assert main(["bench", "perception", "--limit", "1", "--repeats", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cpu"]
    rows = {r["sensing"]: r for r in out["results"]}
    assert set(rows) == {"clean", "realistic"}
    for r in rows.values():
        assert r["frames"] == 4 and r["path"] == "compiled"  # one case, two samples, two repeats
        assert all(r[f"{k}_ms"] > 0 for k in ("render", "segment", "estimate"))
        # each observation's total is the sum of its parts, so its median is at least every part's median
        assert all(r[f"{k}_ms"] <= r["total_ms"] + 1e-9 for k in ("render", "sensing", "segment", "estimate"))
        assert 0 < r["cpu_ms"] <= 5 * r["total_ms"]
        assert r["frames_per_s"] == pytest.approx(1e3 / r["total_ms"])
    assert rows["clean"]["sensing_ms"] < rows["realistic"]["sensing_ms"]  # clean adds no error source


def test_bench_perception_against_the_reference_path(capsys):
    assert main(["bench", "perception", "--limit", "1", "--repeats", "1", "--sensing", "realistic",
                 "--reference", "--json"]) == 0
    rows = {r["path"]: r for r in json.loads(capsys.readouterr().out)["results"]}
    assert set(rows) == {"compiled", "reference"}
    speedup = rows["compiled"]["speedup"]
    assert speedup["total"] == pytest.approx(rows["reference"]["total_ms"] / rows["compiled"]["total_ms"])
