"""The command-line value and component-spec syntax."""

import pytest

from rodforesight.core.errors import UserError
from rodforesight.core.specs import parse_component, parse_options, split_top_level


def test_a_list_value_keeps_its_commas():
    spec = parse_component('gru-ensemble:checkpoints=["a.safetensors", "b.safetensors"],threads=2', "--variant")
    assert spec == {"type": "gru-ensemble",
                    "options": {"checkpoints": ["a.safetensors", "b.safetensors"], "threads": 2}}


def test_quotes_and_tables_are_single_pieces():
    assert split_top_level('a="x,y",b={"c": 1, "d": 2},e=3') == ['a="x,y"', 'b={"c": 1, "d": 2}', "e=3"]
    assert parse_options("kappa=1, margin=0.2", "sel") == {"kappa": 1, "margin": 0.2}
    assert parse_options("", "sel") == {}


def test_an_option_without_a_value_is_named():
    with pytest.raises(UserError, match="'threads' must look like key=value"):
        parse_options("kappa=1,threads", "gru")
