"""``rodforesight.sdk``: the public, versioned plugin API; a plugin distribution imports this and
``rodforesight.testing``, nothing else of RodForesight.

Declaring a plugin (cheap, no torch): :class:`PluginSpec` (with ``api="MAJOR.MINOR"``, the version below
that the plugin is written against), :func:`hookimpl`, :data:`API_VERSION`. The contracts: :class:`Frame`,
:class:`ChunkPolicy`, :class:`WorldModel`, :class:`ChunkSelector`, :class:`Stage1Controller`,
:class:`RodBackend` and the task (:class:`TaskSpec`, :class:`Stage2Spec`, :func:`one_stage`). Options and
configs (pure data): :class:`LearnedOptions`, :class:`NetworkConfig`, :class:`WorldModelConfig`,
:class:`TransformerShape`, :func:`encoder_config`. Networks and components (torch, imported on first
use): :class:`MaskEncoder`, :func:`transformer_stack`, :class:`WorldModelNet`, :class:`LearnedWorldModel`,
:class:`LearnedPolicy`, the action box helpers, sampling weights, checkpoints. Running: :func:`create`
builds any registered part, :func:`run_cli` runs a ``rodforesight`` command in this process.
:class:`UserError` (1.1) is what a plugin raises for a bad option or input: the command line prints it as
one line.

The API version changes its minor number when something is added and its major number when something
is removed or changes meaning; ``rodforesight plugins`` names a plugin whose version does not fit.
"""

from __future__ import annotations

import importlib
from typing import Any

from rodforesight.core.backend import RodBackend
from rodforesight.core.config import Component
from rodforesight.core.errors import UserError
from rodforesight.core.hookspecs import API_VERSION, PluginSpec, hookimpl
from rodforesight.core.policy import ChunkPolicy, ChunkSelector, Frame, Stage1Controller, WorldModel
from rodforesight.core.registry import DISABLE_ENV, PluginError, get_registry
from rodforesight.core.task import ONE_STAGE_BOUNDS, Stage2Spec, TaskSpec, one_stage

from .config import (
    DELTA_SCALE,
    G_SCALE,
    STAGE2_BOUNDS,
    NetworkConfig,
    TransformerShape,
    WorldModelConfig,
    encoder_config,
)
from .frames import observation_frames
from .options import LearnedOptions

#: torch-importing names, loaded on first access so that a plugin's cheap module stays cheap
_LAZY = {
    "MaskEncoder": "encoder", "policy_encoder": "encoder",
    "WorldModelNet": "networks", "encode_actions": "networks", "decode_actions": "networks",
    "balanced_weights": "networks", "transformer_stack": "networks",
    "Learned": "learned", "LearnedPolicy": "learned", "LearnedWorldModel": "learned", "use_device": "learned",
    "CheckpointError": "checkpoints", "save_checkpoint": "checkpoints", "load_checkpoint": "checkpoints",
    "load_tensors": "checkpoints", "read_manifest": "checkpoints", "phase_balanced_weights": "checkpoints",
}

__all__ = ["API_VERSION", "DELTA_SCALE", "DISABLE_ENV", "G_SCALE", "ONE_STAGE_BOUNDS", "STAGE2_BOUNDS",
           "ChunkPolicy", "ChunkSelector", "Component", "Frame", "LearnedOptions", "NetworkConfig", "PluginError",
           "PluginSpec", "RodBackend", "Stage1Controller", "Stage2Spec", "TaskSpec", "TransformerShape", "WorldModel",
           "UserError", "WorldModelConfig", "create", "encoder_config", "get_registry", "hookimpl",
           "observation_frames",
           "one_stage", "run_cli", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def create(kind: str, name: str, **context: Any) -> Any:
    """A registered part (``kind``: backends, policies, world_models, perception, selectors) built by name,
    with its options checked; ``context`` are the keyword arguments it is built with (``task=...``)."""
    return get_registry().create_from(kind, name, **context)


def run_cli(argv: list[str]) -> int:
    """Run a ``rodforesight`` command in this process; its exit status (plugin tests, notebooks)."""
    from rodforesight.core.cli.main import main

    return main(list(argv))
