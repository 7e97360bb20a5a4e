"""Torch datasets over demonstration stores.

:class:`DemoDataset` serves samples of a :class:`~rodforesight.core.data.store.DemoView` as tensors
(``frames`` uint8, ``actions`` float32, ``phase`` int64, ``action_valid`` uint8). Frames stay uint8 (the
one-hot expansion happens in the model), so a full 8k-sample store is ~130 MB in memory; a view larger
than ``max_memory_mb`` is read from the zarr store one batch at a time instead (``__getitems__``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from rodforesight.core.data.store import DemoView
from rodforesight.core.errors import UserError

FIELDS = ("frames", "actions", "phase", "action_valid")
_DTYPES = {"frames": torch.uint8, "actions": torch.float32, "phase": torch.int64, "action_valid": torch.uint8,
           "g": torch.float32, "future_g": torch.float32, "step": torch.int64, "split": torch.int64,
           "contact_n": torch.float32, "estimate": torch.float32, "lever_mm": torch.float32}


class DemoDataset(Dataset):
    """Samples of a demonstration view as dicts of tensors; batches with :meth:`batch` / ``__getitems__``."""

    def __init__(self, view: DemoView, fields: Sequence[str] = FIELDS, *, limit: int | None = None,
                 max_memory_mb: float = 2048.0) -> None:
        unknown = [f for f in fields if f not in _DTYPES]
        if unknown:
            raise UserError(f"field {unknown[0]!r} is not a sample field; allowed: {', '.join(_DTYPES)}")
        self.fields = tuple(fields)
        if limit is not None:
            if limit < 1:
                raise UserError(f"limit={limit} must be >= 1")
            view = type(view)(view.store, view.rows[:limit])
        self.view = view
        per_sample = sum(int(np.prod(view.store._arrays[f].shape[1:])) * np.dtype(view.store._arrays[f].dtype).itemsize
                         for f in self.fields)
        self.in_memory = per_sample * len(view) <= max_memory_mb * 2**20
        self._columns = ({f: torch.from_numpy(np.ascontiguousarray(view.column(f))).to(_DTYPES[f])
                          for f in self.fields} if self.in_memory else None)

    def __len__(self) -> int:
        """Number of samples."""
        return len(self.view)

    def batch(self, index: Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """Stacked samples ``index`` (positions in the view)."""
        idx = np.asarray(index, dtype=np.int64)
        if self._columns is not None:
            t = torch.from_numpy(idx)
            return {f: c[t] for f, c in self._columns.items()}
        order = np.argsort(idx, kind="stable")  # read rows in storage order, then restore the order asked
        raw = self.view[idx[order]]
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        return {f: torch.from_numpy(np.ascontiguousarray(raw[f][inv])).to(_DTYPES[f]) for f in self.fields}

    def __getitems__(self, index: list[int]) -> dict[str, torch.Tensor]:
        """Batched access for ``DataLoader`` (one read per batch)."""
        return self.batch(index)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        """One sample."""
        return {k: v[0] for k, v in self.batch([i]).items()}

    def mean_chunk(self) -> torch.Tensor:
        """The mean action chunk ``[horizon, 6]`` (a trivial baseline)."""
        if self._columns is not None and "actions" in self._columns:
            return self._columns["actions"].mean(0)
        return torch.from_numpy(np.asarray(self.view.column("actions"), dtype=np.float32).mean(0))


def phase_balanced_weights(phase: np.ndarray) -> np.ndarray:
    """Sampling weights that give each phase stratum (transition, insertion, terminal) the same total
    weight, uniform inside a stratum: the paper's phase sampling, so the short insertion and terminal
    parts of long trajectories are seen as often as their transition part."""
    phase = np.asarray(phase).reshape(-1)
    if phase.size == 0:
        raise UserError("phase sampling needs at least one sample")
    w = np.empty(len(phase))
    for p in np.unique(phase):
        m = phase == p
        w[m] = 1.0 / m.sum()
    return w / w.sum()
