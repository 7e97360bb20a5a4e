"""One default: the shipped system, for run, evaluate, paired and config show alike; collect names
the expert it records; --stage2 expert is one flag away."""

from __future__ import annotations

import json

import pytest

from rodforesight.core.cli.arguments import config_from_args
from rodforesight.core.cli.main import build_parser, main
from rodforesight.core.config import RunConfig, load_config
from rodforesight.core.data.collection import demonstrator_overrides
from rodforesight.core.evaluation.paired import default_variants


def _controller(argv: list[str]) -> tuple[str, str]:
    cfg = config_from_args(build_parser().parse_args(argv))
    return cfg.stage2.type, cfg.world_model.type


def test_the_default_configuration_is_the_shipped_system():
    for cfg in (load_config(), RunConfig()):
        assert (cfg.stage2.type, cfg.world_model.type, cfg.selector.type) == ("diffusion", "rigid-lever", "paper")


@pytest.mark.parametrize("command", [["run"], ["evaluate", "--out", "x"], ["paired", "--out", "x"],
                                     ["config", "show"]])
def test_every_command_starts_from_the_same_default(command):
    assert _controller(command) == ("diffusion", "rigid-lever")


def test_stage2_expert_is_one_flag_away_and_drops_the_world_model():
    assert _controller(["run", "--stage2", "expert"]) == ("expert", "none")
    assert _controller(["evaluate", "--out", "x", "--stage2", "expert"]) == ("expert", "none")
    assert _controller(["run", "--stage2", "diffusion"]) == ("diffusion", "rigid-lever")  # the configured pair
    assert _controller(["run", "--world-model", "gru"]) == ("diffusion", "gru")
    assert _controller(["run", "--stage2", "expert", "--world-model", "static"]) == ("expert", "static")
    assert _controller(["run", "--world-model", "none"]) == ("diffusion", "none")


def test_config_show_prints_the_shipped_system(capsys):
    assert main(["config", "show"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["stage2"]["type"] == "diffusion" and cfg["world_model"]["type"] == "rigid-lever"


def test_paired_compares_the_configured_controller_with_the_references_by_default():
    names = [v.name for v in default_variants(load_config())]
    assert names == ["diffusion+rigid-lever", "straight", "expert"]
    assert [v.name for v in default_variants(load_config(overrides=['stage2.type="expert"',
                                                                    'world_model.type="none"']))] == \
        ["expert", "straight"]


def test_collect_names_the_expert_whatever_the_configured_stage2():
    def over(*argv):
        args = build_parser().parse_args(["collect", "--out", "x", *argv])
        cfg = load_config(overrides=demonstrator_overrides(args.overrides, args.full_task, args.noise))
        return cfg.stage2.type, cfg.world_model.type, cfg.stage2.options

    assert over() == ("expert", "none", {})
    assert over("--noise", "0.2") == ("noisy-expert", "none", {"noise": 0.2})
    assert over("--full-task")[:2] == ("full-task-expert", "none")
