"""Every component a run names is built once up front: a weight file that cannot load is one ComponentError
naming the slot and the file; configuration errors and programming errors pass unchanged."""

from __future__ import annotations

import shutil

import pytest

from rodforesight.core.config import EXPERT_STAGE2, ConfigError, load_config
from rodforesight.core.rollout import components as parts
from rodforesight.core.rollout.components import ComponentError, check_components, create

BAD_KINDS = ("junk", "truncated", "forged", "mismatched")  # the bad_weights fixture (tests/core/conftest.py)


@pytest.mark.parametrize("kind", BAD_KINDS)
@pytest.mark.parametrize("slot", ["policy", "world_model"])
def test_a_weight_file_that_cannot_load_is_one_error_naming_slot_and_file(bad_weights, slot, kind):
    path, words = bad_weights[slot][kind]
    if slot == "policy":
        cfg = load_config(overrides=['stage2.type="diffusion"', f'stage2.options.checkpoint="{path}"'])
        named = "stage2 'diffusion' cannot be built: "
    else:
        cfg = load_config(overrides=['world_model.type="gru"', f'world_model.options.checkpoint="{path}"'])
        named = "world_model 'gru' cannot be built: "
    with pytest.raises(ComponentError) as info:
        check_components(cfg)
    message = str(info.value)
    assert isinstance(info.value, ValueError) and message.startswith(named), message
    assert words in message and path.stem in message and "\n" not in message


def test_extra_components_are_checked_once_per_weight_content(bad_weights, tmp_path, monkeypatch):
    good = tmp_path / "copy.safetensors"
    shutil.copyfile(bad_weights["shipped"]["world_model"], good)
    shutil.copyfile(bad_weights["shipped"]["world_model"].with_suffix(".json"), good.with_suffix(".json"))
    built = []
    real = parts.create
    monkeypatch.setattr(parts, "create", lambda *a, **k: built.append(a[0]) or real(*a, **k))
    cfg = load_config(overrides=list(EXPERT_STAGE2))  # the configuration itself names no world model
    extra = [("world_models", {"type": "gru", "options": {"checkpoint": str(good)}}, "world_model"),
             ("world_models", {"type": "none", "options": {}}, "world_model")]
    check_components(cfg, extra=extra)
    check_components(cfg, extra=extra)
    assert built.count("world_models") == 1  # the same file, unchanged: built once; "none" never
    junk, _ = bad_weights["world_model"]["junk"]
    shutil.copyfile(junk, good)  # new content at the same path is built again, and refused
    with pytest.raises(ComponentError, match="world_model 'gru' cannot be built: .*corrupt or were replaced"):
        check_components(cfg, extra=extra)


def test_configuration_and_programming_errors_are_not_rewrapped():
    class Broken:
        def create_from(self, *args, **kwargs):
            raise TypeError("a bug in a plugin")

    class Refusing:
        def create_from(self, *args, **kwargs):
            raise ConfigError("stage2.options.x=1 is unknown")

    with pytest.raises(TypeError, match="a bug in a plugin"):
        create("policies", {"type": "expert"}, "stage2", Broken())
    with pytest.raises(ConfigError) as info:
        create("policies", {"type": "expert"}, "stage2", Refusing())
    assert type(info.value) is ConfigError
