"""Independent training runs of one network, the lowest validation loss kept as ``OUT/best.*``.

The paper selects by validation loss over several runs (policy seeds, world-model replicas): run ``r``
trains with seed ``seed + r`` (initialisation and data order) in ``OUT/<prefix>-r/``, each resumable, and
its best checkpoint is copied to ``OUT/best.safetensors`` + ``best.json`` when it has the lowest loss.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rodforesight.core.errors import UserError
from rodforesight.core.learning.trainer import check_resume, train_on_store


def train_runs(build: Callable[..., Any], probe: Any, data: str | Path, out: str | Path, runs: int, prefix: str,
               *, resume: bool = False, **train: Any) -> dict[str, Any]:
    """Train ``runs`` runs of the network ``build(seed=...)`` makes (``probe``: the first run's, already
    built) on ``data``; ``train`` are :func:`train_on_store`'s settings. Under ``resume`` every run's resume
    state is checked before any run trains; a run without one yet (the interruption came before it) starts
    from the beginning, and a folder in which no run has one is refused. Returns the runs' summaries and the
    best run's index (also written to ``OUT/<prefix>s.json``)."""
    if runs < 1:
        raise UserError(f"{runs} runs: at least one is needed")
    out = Path(out)
    seeds = [int(probe.config.seed) + r for r in range(runs)]
    models = [probe] + [build(seed=seed) for seed in seeds[1:]]
    folders = [out / f"{prefix}-{r}" for r in range(runs)]
    started = [(f / "resume.json").exists() for f in folders]
    if resume:
        for folder, model, has in zip(folders, models, started, strict=True):
            if has or not any(started):
                check_resume(folder, model)
    results = []
    for r, (folder, model, has) in enumerate(zip(folders, models, started, strict=True)):
        summary = train_on_store(model, data, folder, resume=resume and has, **train)
        results.append({prefix: r, "seed": seeds[r], **summary})
    best = min(results, key=lambda s: (s.get("best") or {}).get("score", float("inf")))
    for suffix in (".safetensors", ".json"):
        shutil.copyfile(out / f"{prefix}-{best[prefix]}" / f"best{suffix}", out / f"best{suffix}")
    doc = {f"{prefix}s": results, f"best_{prefix}": best[prefix]}
    (out / f"{prefix}s.json").write_text(json.dumps(doc, indent=1, default=str) + "\n")
    return doc
