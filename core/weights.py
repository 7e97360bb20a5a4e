"""The weight files a learned component loads, and their content digests.

A Stage 2 outcome depends on a learned component's weights as much as on its options, yet the options
often name no file (the shipped weights load by default) or name a file whose content is replaced by a new
training run at the same path. Resumable runs therefore key their stored outcomes on these digests too,
so that new weights run again instead of silently reusing the outcomes of the old ones.

A component class tells which files it loads through, in this order:

- a ``weight_files(options) -> Sequence[path]`` static or class method (e.g. an ensemble's shipped replicas);
- the ``checkpoint`` option (one file) or the ``checkpoints`` option (several);
- its ``shipped`` attribute (the default weights), when that file exists.

Each ``.safetensors`` file is digested together with its JSON manifest beside it, which holds the config.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = ["component_weights", "controller_weights", "file_digest", "weight_files"]


def weight_files(cls: Any, options: Mapping[str, Any]) -> tuple[Path, ...]:
    """The weight files an instance of ``cls`` built with ``options`` loads (empty: none, or not learned)."""
    hook = getattr(cls, "weight_files", None)
    if callable(hook):
        return tuple(Path(p) for p in hook(dict(options)))
    if options.get("checkpoint"):
        return (Path(options["checkpoint"]),)
    if options.get("checkpoints"):
        return tuple(Path(p) for p in options["checkpoints"])
    shipped = getattr(cls, "shipped", None)
    if isinstance(shipped, (str, Path)) and Path(shipped).is_file():
        return (Path(shipped),)
    return ()


def file_digest(path: str | Path) -> str:
    """``sha256:…`` of a weight file and of its JSON manifest when one lies beside it; ``missing`` if absent."""
    p = Path(path)
    if not p.is_file():
        return "missing"
    parts = [p] + ([p.with_suffix(".json")] if p.suffix == ".safetensors" and p.with_suffix(".json").is_file()
                   else [])
    return _digest(tuple((str(q.resolve()), q.stat().st_mtime_ns, q.stat().st_size) for q in parts))


@lru_cache(maxsize=64)
def _digest(parts: tuple[tuple[str, int, int], ...]) -> str:
    h = hashlib.sha256()
    for name, _, _ in parts:
        with open(name, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return "sha256:" + h.hexdigest()


def component_weights(registry: Any, group: str, spec: Mapping[str, Any]) -> list[str]:
    """The digests of the weight files of a component ``{"type", "options"}`` of registry ``group``, in the
    order the component loads them (an unknown type has none: building it fails later with the registry's
    error, which names the choices)."""
    if spec.get("type") in (None, "none"):
        return []
    try:
        cls = registry.load(group, spec["type"])
    except LookupError:
        return []
    return [file_digest(p) for p in weight_files(cls, spec.get("options") or {})]


def controller_weights(registry: Any, policy: Mapping[str, Any] | None,
                       world_model: Mapping[str, Any] | None) -> dict[str, list[str]]:
    """The digests of a Stage 2 controller's weight files by slot (``policy``, ``world_model``); empty when it
    loads none, so that a key made without weights stays what it always was."""
    found = {"policy": component_weights(registry, "policies", policy or {}),
             "world_model": component_weights(registry, "world_models", world_model or {})}
    return found if any(found.values()) else {}
