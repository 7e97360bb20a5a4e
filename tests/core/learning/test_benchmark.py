"""``bench decision``: the decision and the world-model call inside it are timed and reported."""

from __future__ import annotations

import json

from rodforesight.core.cli.main import main


def test_bench_decision_times_the_policy_and_the_world_model(capsys):
    argv = ["bench", "decision", "--profiles", "compact", "--threads", "1", "--repeats", "1", "--train-steps", "0",
            "--world-models", "gru,anchored", "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    (row,) = doc["results"]
    assert row["proposals"] == 8 and row["decision_ms"] > 0
    gru, anchored = doc["world_models"]  # anchored starts from the frames' perception estimate
    assert gru["world_model"] == "gru" and gru["chunks"] == 8 and gru["horizon"] == 16 and gru["predict_ms"] > 0
    assert anchored["world_model"] == "anchored" and anchored["predict_ms"] > 0


def test_a_world_model_without_a_network_is_refused(capsys):
    argv = ["bench", "decision", "--profiles", "compact", "--threads", "1", "--repeats", "1", "--train-steps", "0",
            "--world-models", "static"]
    assert main(argv) == 2
    assert "world model 'static' has no network to benchmark" in capsys.readouterr().err
