"""Checkpoints: safetensors weights beside a JSON manifest; nothing is ever unpickled.

``NAME.safetensors`` holds tensors only; ``NAME.json`` holds the manifest: format, kind, profile, the full
config, the data set's content hash, epoch, train/val loss, versions and the sha256 of the weights file.
Loading checks the file against the recorded sha256 (a truncated or altered file is refused), the config
against the model's (a mismatch names the differing keys), and the tensor names and shapes (strict).
Resume state (optimizer, EMA, rng, progress) is stored the same way: tensors in safetensors, the rest JSON.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from rodforesight.core.errors import UserError

FORMAT = "rodforesight.checkpoint"
FORMAT_VERSION = 1


class CheckpointError(UserError):
    """A checkpoint that is missing, corrupt, or does not match the model it is loaded into."""


def learning_versions() -> dict[str, str]:
    """Versions that matter for reproducing a training run."""
    import numpy
    import safetensors

    out = {"python": platform.python_version(), "torch": torch.__version__, "numpy": numpy.__version__,
           "safetensors": safetensors.__version__}
    try:
        from importlib.metadata import version

        out["rodforesight"] = version("rodforesight")
    except Exception:  # noqa: BLE001 - a source tree without installed metadata
        out["rodforesight"] = "unknown"
    return out


def paths(path: str | Path) -> tuple[Path, Path]:
    """``(weights, manifest)`` for a checkpoint given as ``X``, ``X.safetensors`` or ``X.json``."""
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def save_tensors(path: str | Path, tensors: dict[str, torch.Tensor], manifest: dict[str, Any]) -> Path:
    """Write ``tensors`` (CPU copies, contiguous) and ``manifest`` (JSON data); returns the weights path.

    The weights are written first, atomically, and the manifest (with the weights' sha256) last, so a
    reader never pairs a manifest with weights it does not describe."""
    weights, man = paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    flat = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    tmp = weights.with_name(weights.name + ".tmp")
    save_file(flat, str(tmp))
    os.replace(tmp, weights)
    full = {"format": FORMAT, "format_version": FORMAT_VERSION, **manifest,
            "weights": weights.name, "weights_sha256": _sha256(weights),
            "tensors": len(flat), "parameters": int(sum(v.numel() for v in flat.values()))}
    _atomic_write_text(man, json.dumps(full, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return weights


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a checkpoint; a clear :class:`CheckpointError` if it is missing or not ours."""
    weights, man = paths(path)
    if not man.exists():
        raise CheckpointError(f"checkpoint manifest {str(man)!r} does not exist (expected beside {weights.name})")
    try:
        data = json.loads(man.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint manifest {str(man)!r} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{str(man)!r} is not a RodForesight checkpoint manifest (format "
                              f"{data.get('format') if isinstance(data, dict) else None!r}, expected {FORMAT!r})")
    if data.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{str(man)!r} has format_version={data.get('format_version')!r}; "
                              f"this code reads {FORMAT_VERSION}")
    return data


def load_tensors(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """``(tensors on CPU, manifest)``, after checking the weights file against the manifest's sha256."""
    weights, _ = paths(path)
    manifest = read_manifest(path)
    if not weights.exists():
        raise CheckpointError(f"checkpoint weights {str(weights)!r} do not exist")
    digest = _sha256(weights)
    if digest != manifest.get("weights_sha256"):
        raise CheckpointError(f"checkpoint weights {str(weights)!r} are corrupt or were replaced: sha256 "
                              f"{digest[:19]}… does not match the manifest's "
                              f"{str(manifest.get('weights_sha256'))[:19]}…")
    try:
        tensors = load_file(str(weights), device="cpu")
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint weights {str(weights)!r} cannot be read: {exc}") from None
    return tensors, manifest


def config_mismatch(expected: dict[str, Any], found: dict[str, Any]) -> list[str]:
    """``key: checkpoint X, model Y`` for every key whose value differs (JSON-normalised)."""
    a, b = json.loads(json.dumps(expected)), json.loads(json.dumps(found))
    return [f"{k}: checkpoint {b.get(k, '<missing>')!r}, model {a.get(k, '<missing>')!r}"
            for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def save_checkpoint(path: str | Path, model: torch.nn.Module, manifest: dict[str, Any],
                    state: dict[str, torch.Tensor] | None = None) -> Path:
    """Save a model's weights (or the given ``state``) with a manifest that records ``model.config``."""
    cfg = model.config.to_dict()
    man = {"kind": "weights", "profile": cfg.get("profile"), "config": cfg, **manifest}
    man.setdefault("versions", learning_versions())
    return save_tensors(path, state if state is not None else model.state_dict(), man)


def load_checkpoint(path: str | Path, model: torch.nn.Module, *, check: tuple[str, ...] | None = None) -> dict:
    """Load weights into ``model`` (on its device) after checking the manifest; returns the manifest.

    ``check``: the config keys that must agree (default: the model config's ``architecture()`` if it has
    one, else every key)."""
    tensors, manifest = load_tensors(path)
    cfg = model.config
    want = cfg.architecture() if hasattr(cfg, "architecture") else cfg.to_dict()
    if check is not None:
        want = {k: cfg.to_dict()[k] for k in check}
    found = manifest.get("config")
    if not isinstance(found, dict):
        raise CheckpointError(f"checkpoint {str(path)!r} has no config in its manifest")
    diff = config_mismatch(want, {k: found.get(k, "<missing>") for k in want})
    if diff:
        raise CheckpointError(f"checkpoint {str(path)!r} does not match the model config: " + "; ".join(diff))
    own = model.state_dict()
    missing, unexpected = sorted(set(own) - set(tensors)), sorted(set(tensors) - set(own))
    shapes = [f"{k}: checkpoint {tuple(tensors[k].shape)}, model {tuple(own[k].shape)}"
              for k in own if k in tensors and tensors[k].shape != own[k].shape]
    if missing or unexpected or shapes:
        parts = ([f"missing {missing[:3]}"] if missing else []) + ([f"unexpected {unexpected[:3]}"]
                                                                   if unexpected else []) + shapes[:3]
        raise CheckpointError(f"checkpoint {str(path)!r} does not fit the model: " + "; ".join(parts))
    model.load_state_dict({k: v.to(own[k].dtype) for k, v in tensors.items()}, strict=True)
    return manifest


# ------------------------------------------------------------------ optimizer state without pickle


def optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimizer's state as flat tensors ``optim.<param>.<name>`` plus JSON (param groups, scalars)."""
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, st in sd["state"].items():
        for name, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"optim.{idx}.{name}"] = v
            else:
                scalars.setdefault(str(idx), {})[name] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_state(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`optimizer_tensors`: a ``state_dict`` for ``Optimizer.load_state_dict``."""
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("optim."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    for idx, sc in meta.get("scalars", {}).items():
        state.setdefault(int(idx), {}).update(sc)
    return {"state": state, "param_groups": meta["param_groups"]}
