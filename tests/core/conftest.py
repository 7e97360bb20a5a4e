"""Fixtures shared by the core tests."""

from __future__ import annotations

import hashlib
import json
import os
import shutil

import pytest

from rodforesight.core.registry import get_registry


def _bad_set(d, shipped, other, model: str) -> dict:
    d.mkdir()
    junk = os.urandom(4096)
    (d / "junk.safetensors").write_bytes(junk)
    data = shipped.read_bytes()
    (d / "truncated.safetensors").write_bytes(data[: len(data) // 2])
    shutil.copyfile(shipped.with_suffix(".json"), d / "truncated.json")
    (d / "forged.safetensors").write_bytes(junk)
    manifest = json.loads(shipped.with_suffix(".json").read_text())
    manifest["weights_sha256"] = "sha256:" + hashlib.sha256(junk).hexdigest()
    (d / "forged.json").write_text(json.dumps(manifest))
    return {
        "junk": (d / "junk.safetensors", "junk.json' does not exist"),
        "truncated": (d / "truncated.safetensors", "are corrupt or were replaced"),
        "forged": (d / "forged.safetensors", "cannot be read"),
        "mismatched": (other, f"does not hold a {model} config"),
    }


@pytest.fixture(scope="session")
def bad_weights(tmp_path_factory):
    """Weight files that cannot load, for the ``policy`` slot (a diffusion policy) and the ``world_model``
    slot (a GRU world model), by what is wrong with each, as ``(path, words the refusal
    must contain)``: ``junk`` (random bytes, no manifest), ``truncated`` (the first half of the shipped
    weights beside their manifest), ``forged`` (random bytes beside a manifest edited to carry their sha256),
    ``mismatched`` (the other component's shipped file). ``shipped`` holds both loadable files."""
    d = tmp_path_factory.mktemp("weights")
    reg = get_registry()
    policy, gru = reg.load("policies", "diffusion").shipped, reg.load("world_models", "gru").shipped
    return {
        "policy": _bad_set(d / "policy", policy, gru, "diffusion-policy"),
        "world_model": _bad_set(d / "world_model", gru, policy, "GRU world-model"),
        "shipped": {"policy": policy, "world_model": gru},
    }
