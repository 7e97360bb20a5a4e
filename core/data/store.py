"""The demonstration data store: expert samples in a chunked, compressed, appendable zarr group.

One sample = the two most recent semantic frame pairs (side + wrist label images), the next ``horizon``
actions, the source geometry g and, when known, the geometry after each of those actions, a phase
label, a split label and its ids. Samples are appended one whole trajectory at a time, atomically: the
rows are written first and the trajectory's record is committed last, so an interrupted writer never
leaves half a trajectory visible, and a resumed ``collect`` skips the keys already committed.

Layout (a zarr v3 group; every array has rows along axis 0, Blosc-zstd compressed)::

    frames        uint8   [N, history, 2, H, W]   views: 0 side, 1 wrist; history oldest first
    actions       float32 [N, horizon, 6]         [dx, dy, dz (mm), rx, ry, rz (deg)]
    g             float32 [N, 5]                  source geometry [x, z, d, θx, θz]
    future_g      float32 [N, horizon, 5]         g after each action; NaN where not provided
    action_valid  uint8   [N, horizon]            1 = a real action, 0 = padding past the trajectory end
    phase         uint8   [N]                     0 transition, 1 insertion, 2 terminal
    split         uint8   [N]                     0 train, 1 val
    step          int32   [N]                     step index of the sample in its trajectory
    traj          int32   [N]                     position of the trajectory's record in ``commits``
    commits       str     [T]                     one JSON record per committed trajectory

Group attributes hold the schema and ``meta`` (the caller's config and versions). Rows at or past the
last committed record's ``stop`` are uncommitted: readers ignore them and a writer truncates them.
One writer at a time (an exclusive lock on the directory); any number of readers.

Writer::

    store = DemoStore.open_or_create(path, meta={"config": cfg, "versions": versions()})
    for key, job in todo.items():
        if not store.has(key):
            store.append_trajectory(key, samples)   # dict of arrays, see append_trajectory

Reader::

    store = DemoStore.open(path)
    train = store.view(split="train").load()     # in-memory; view[i] -> dict of one sample
    batch = train[np.arange(64)]                 # dict of stacked arrays
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError

__all__ = [
    "DemoStore",
    "DemoStoreError",
    "DemoView",
    "PHASES",
    "SPLITS",
    "TrajectoryRecord",
    "VIEWS",
    "drop_trajectories",
]

FORMAT = "rodforesight.demos"
FORMAT_VERSION = 1
PHASES = ("transition", "insertion", "terminal")
SPLITS = ("train", "val")
VIEWS = ("side", "wrist")
ACTION_DIM = 6
GEOMETRY_DIM = 5

# Row columns in canonical order; the trailing shape is a function of the schema. A store of matched
# branches (``candidates`` K > 1) holds K chunks per row: actions, future_g and action_valid gain a K axis
# and a contact-force column is added; a demonstration store (K = 1) keeps the plain layout.
def _lead(s: Mapping[str, Any]) -> tuple[int, ...]:
    k = int(s.get("candidates", 1))
    return (k,) if k > 1 else ()


_BASE_COLUMNS: dict[str, tuple[str, Any]] = {
    "frames": ("uint8", lambda s: (s["history"], len(VIEWS), *s["frame_shape"])),
    "actions": ("float32", lambda s: (*_lead(s), s["horizon"], ACTION_DIM)),
    "g": ("float32", lambda s: (GEOMETRY_DIM,)),
    "future_g": ("float32", lambda s: (*_lead(s), s["horizon"], GEOMETRY_DIM)),
    "action_valid": ("uint8", lambda s: (*_lead(s), s["horizon"])),
    "phase": ("uint8", lambda s: ()),
    "split": ("uint8", lambda s: ()),
    "step": ("int32", lambda s: ()),
}
#: branch panels also keep what a non-privileged model knows of the source: the perception estimate of the
#: latest valid frame (NaN when there was none) and the grasp lever (tip to grasp centre, mm; NaN: unknown)
_BRANCH_COLUMNS: dict[str, tuple[str, Any]] = {"contact_n": ("float32", lambda s: (*_lead(s), s["horizon"])),
                                               "estimate": ("float32", lambda s: (GEOMETRY_DIM,)),
                                               "lever_mm": ("float32", lambda s: ())}
_TRAJ_COLUMN: dict[str, tuple[str, Any]] = {"traj": ("int32", lambda s: ())}


def columns(schema: Mapping[str, Any]) -> dict[str, tuple[str, Any]]:
    """The row columns (dtype, trailing shape of the schema) of a store with this schema."""
    extra: dict[str, tuple[str, Any]] = {}
    if int(schema.get("candidates", 1)) > 1:  # a branch store names its extra columns (contact_n alone: older)
        extra = {c: _BRANCH_COLUMNS[c] for c in schema.get("branch_columns", ("contact_n",))}
    return {**_BASE_COLUMNS, **extra, **_TRAJ_COLUMN}


def hashed_columns(schema: Mapping[str, Any]) -> tuple[str, ...]:
    """The columns the content hash covers: ``traj`` depends on the commit order, so it is left out."""
    return tuple(c for c in columns(schema) if c != "traj")


_COLUMNS = columns({})  # the demonstration layout
_HASHED = hashed_columns({})
_FILL = {"future_g": float("nan")}
_INPUT_KEYS = (
    "frames",
    "actions",
    "g",
    "future_g",
    "action_valid",
    "phase",
    "split",
    "step",
    "case_id",
    "traj_index",
    "info",
)
_REQUIRED = ("frames", "actions", "g", "phase", "split", "case_id", "traj_index")


class DemoStoreError(UserError):
    """A store that cannot be created, opened or appended to; the message says which and why."""


@dataclass(frozen=True)
class TrajectoryRecord:
    """A committed trajectory: its key, ids, rows ``[start, stop)`` and the sha256 of its samples."""

    key: str
    case_id: str
    traj_index: int
    start: int
    stop: int
    sha256: str
    info: dict[str, Any] = field(default_factory=dict)
    inputs: str = ""  # hash of what made the trajectory (case content, config), set by the writer

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.stop - self.start

    def header(self) -> dict[str, Any]:
        """The fields that identify the trajectory independently of where it is stored."""
        return {
            "key": self.key,
            "case_id": self.case_id,
            "traj_index": self.traj_index,
            "n": self.n,
            "info": self.info,
        }


def _canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _le_bytes(a: np.ndarray) -> bytes:
    """Little-endian C-order bytes, so hashes agree across machines."""
    a = np.ascontiguousarray(a)
    return a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()


def _traj_digest(header: dict[str, Any], column_digests: Mapping[str, bytes],
                 names: tuple[str, ...] = _HASHED) -> str:
    h = hashlib.sha256(_canonical_json(header).encode())
    for name in names:
        h.update(name.encode() + b"\0" + column_digests[name])
    return h.hexdigest()


def _lock(path: Path) -> int:
    """An exclusive, non-blocking advisory lock on the store's directory; the OS drops it when the
    process dies, so a killed ``collect`` never leaves a stale lock."""
    import fcntl

    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise DemoStoreError(f"{str(path)!r} is open for writing by another writer") from None
    return fd


class DemoStore:
    """A demonstration data set on disk. Make one with :meth:`create`, :meth:`open` or
    :meth:`open_or_create`; ``mode="a"`` (writer) or ``"r"`` (reader). Use as a context manager."""

    def __init__(self, path: str | Path, mode: str = "r") -> None:
        """Open an existing store (prefer :meth:`open`)."""
        import zarr

        if mode not in ("r", "a"):
            raise DemoStoreError(f"mode={mode!r} is not allowed; allowed: 'r' (read), 'a' (append)")
        self.path = Path(path)
        self.mode = mode
        if not (self.path / "zarr.json").exists():
            raise DemoStoreError(f"{str(self.path)!r} is not a demonstration store (no zarr.json)")
        self._lock = _lock(self.path) if mode == "a" else None
        try:
            self._group = zarr.open_group(str(self.path), mode="r" if mode == "r" else "r+")
            attrs = dict(self._group.attrs)
            if attrs.get("format") != FORMAT:
                raise DemoStoreError(
                    f"{str(self.path)!r} is not a demonstration store "
                    f"(format={attrs.get('format')!r}, expected {FORMAT!r})"
                )
            if attrs.get("format_version") != FORMAT_VERSION:
                raise DemoStoreError(
                    f"{str(self.path)!r} has format_version={attrs.get('format_version')!r}; "
                    f"this code reads {FORMAT_VERSION}"
                )
            self.schema = attrs["schema"]
            self.schema["frame_shape"] = tuple(self.schema["frame_shape"])
            self._cols = columns(self.schema)
            self._hashed = hashed_columns(self.schema)
            # the commit log before the rows: a writer extends rows first, so the rows seen are never
            # shorter than the commits seen, even while a writer is appending
            self._commits = self._group["commits"]
            raw = self._commits[:].tolist() if self._commits.shape[0] else []
            self._arrays = {name: self._group[name] for name in self._cols}
            self._load_commits(raw)
        except DemoStoreError:
            self.close()
            raise
        except Exception as exc:  # a damaged array, commit log or metadata file
            self.close()
            raise DemoStoreError(
                f"{str(self.path)!r} cannot be read ({type(exc).__name__}: {exc}); the store is damaged "
                "beyond per-trajectory repair: delete it and collect again"
            ) from None
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ creation and opening
    @classmethod
    def create(
        cls,
        path: str | Path,
        meta: dict[str, Any],
        frame_shape: tuple[int, int] = (64, 64),
        *,
        history: int = 2,
        horizon: int = 16,
        chunk_rows: int = 64,
        clevel: int = 5,
        candidates: int = 1,
    ) -> DemoStore:
        """A new, empty store at ``path`` (which must not exist), open for appending.

        ``meta`` (JSON data: the collection config, versions, ...) is kept in the group attributes;
        ``chunk_rows`` samples make one chunk of every array.
        """
        import zarr
        from zarr.codecs import BloscCodec, BloscShuffle

        path = Path(path)
        if path.exists():
            raise DemoStoreError(
                f"{str(path)!r} already exists; open it with DemoStore.open or choose a new path"
            )
        frame_shape = tuple(int(v) for v in frame_shape)
        for name, value, ok in (
            ("frame_shape", frame_shape, len(frame_shape) == 2 and min(frame_shape) >= 1),
            ("history", history, isinstance(history, int) and history >= 1),
            ("horizon", horizon, isinstance(horizon, int) and horizon >= 1),
            ("chunk_rows", chunk_rows, isinstance(chunk_rows, int) and chunk_rows >= 1),
            ("candidates", candidates, isinstance(candidates, int) and candidates >= 1),
            ("clevel", clevel, isinstance(clevel, int) and 1 <= clevel <= 9),
        ):
            if not ok:
                allowed = (
                    "two positive sizes (H, W)"
                    if name == "frame_shape"
                    else ("an integer in 1..9" if name == "clevel" else "an integer >= 1")
                )
                raise DemoStoreError(f"{name}={value!r} is not allowed; expected {allowed}")
        try:
            meta = json.loads(json.dumps(meta, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise DemoStoreError(
                f"meta must be JSON data (dicts, lists, strings, finite numbers): {exc}"
            ) from None
        schema = {
            "frame_shape": list(frame_shape),
            "history": history,
            "horizon": horizon,
            "views": list(VIEWS),
            "phases": list(PHASES),
            "splits": list(SPLITS),
            "action_dim": ACTION_DIM,
            "geometry_dim": GEOMETRY_DIM,
            "chunk_rows": chunk_rows,
        }
        if candidates > 1:
            schema["candidates"] = candidates
            schema["branch_columns"] = list(_BRANCH_COLUMNS)
        shape_schema = {**schema, "frame_shape": frame_shape}
        group = zarr.open_group(
            str(path),
            mode="w-",
            zarr_format=3,
            attributes={"format": FORMAT, "format_version": FORMAT_VERSION, "schema": schema, "meta": meta},
        )
        for name, (dtype, trailing) in columns(shape_schema).items():
            tail = trailing(shape_schema)
            shuffle = BloscShuffle.bitshuffle if np.dtype(dtype).itemsize == 1 else BloscShuffle.shuffle
            group.create_array(
                name,
                shape=(0, *tail),
                dtype=dtype,
                chunks=(chunk_rows, *tail),
                compressors=BloscCodec(cname="zstd", clevel=clevel, shuffle=shuffle),
                fill_value=_FILL.get(name, 0),
            )
        group.create_array("commits", shape=(0,), dtype=str, chunks=(1024,))
        return cls(path, mode="a")

    @classmethod
    def open(cls, path: str | Path, mode: str = "r") -> DemoStore:
        """An existing store; ``mode="a"`` to append (truncates uncommitted rows), ``"r"`` to read."""
        return cls(path, mode=mode)

    @classmethod
    def open_or_create(
        cls,
        path: str | Path,
        meta: dict[str, Any],
        frame_shape: tuple[int, int] = (64, 64),
        *,
        match: Iterable[str] = ("config",),
        **create_options: Any,
    ) -> DemoStore:
        """Resume the store at ``path`` or create it. A resumed store must have the same frame shape,
        history and horizon, and the same ``meta[k]`` for every ``k`` in ``match`` that either side has
        (so a resumed ``collect`` cannot mix data from two configs)."""
        path = Path(path)
        if not path.exists():
            return cls.create(path, meta, frame_shape, **create_options)
        store = cls(path, mode="a")
        want = {
            "frame_shape": tuple(frame_shape),
            **{k: create_options[k] for k in ("history", "horizon") if k in create_options},
            "candidates": int(create_options.get("candidates", 1)),
        }
        wanted_meta = json.loads(json.dumps(meta, allow_nan=False))
        problems = [
            f"{k}: stored {store.schema.get(k, 1)!r}, asked {v!r}" for k, v in want.items()
            if store.schema.get(k, 1) != v
        ]
        problems += [f"meta[{k!r}] differs" for k in match if store.meta.get(k) != wanted_meta.get(k)]
        if problems:
            store.close()
            raise DemoStoreError(
                f"{str(path)!r} cannot be resumed with these settings ({'; '.join(problems)}); "
                "use a new path or delete it"
            )
        return store

    def close(self) -> None:
        """Release the writer lock (a reader holds nothing)."""
        if getattr(self, "_lock", None) is not None:
            os.close(self._lock)
            self._lock = None

    def __enter__(self) -> DemoStore:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ commit log
    def _load_commits(self, raw: list[str]) -> None:
        records: list[TrajectoryRecord] = []
        stop = 0
        for text in raw:
            try:
                rec = TrajectoryRecord(**json.loads(text))
            except (TypeError, ValueError):
                break  # an entry whose write was interrupted: it and anything after is uncommitted
            if rec.start != stop or rec.stop <= rec.start:
                break
            records.append(rec)
            stop = rec.stop
        keys = [r.key for r in records]
        if len(set(keys)) != len(keys):
            raise DemoStoreError(
                f"{str(self.path)!r}: a trajectory key is committed twice; the store is corrupt"
            )
        self._records = records
        self._index = {r.key: i for i, r in enumerate(records)}
        self._n = stop
        for name, arr in self._arrays.items():
            if arr.shape[0] < stop:
                raise DemoStoreError(
                    f"{str(self.path)!r}: array {name!r} has {arr.shape[0]} rows but "
                    f"{stop} are committed; the store is corrupt"
                )
        if self.mode == "a":  # drop whatever an interrupted append left behind
            if len(raw) != len(records):
                self._commits.resize((len(records),))
            for arr in self._arrays.values():
                if arr.shape[0] != stop:
                    arr.resize((stop, *arr.shape[1:]))

    # ------------------------------------------------------------------ writing
    def append_trajectory(
        self, traj_key: str, samples: Mapping[str, Any], *, if_exists: str = "skip", inputs: str = ""
    ) -> bool:
        """Append one trajectory's samples atomically; False (and nothing written) if the key is committed.

        ``samples`` holds, for n samples: ``frames`` uint8 [n, history, 2, H, W], ``actions`` [n, horizon, 6],
        ``g`` [n, 5], ``phase`` [n] (0/1/2 or names), ``split`` ("train"/"val"/0/1, one value or [n]),
        ``case_id`` (str), ``traj_index`` (int); optional ``future_g`` [n, horizon, 5], ``action_valid``
        [n, horizon] (default all 1), ``step`` [n] (default 0..n-1), ``info`` (JSON dict kept in the record).
        ``if_exists="error"`` raises instead of skipping a committed key. ``inputs`` (a hash of what made the
        trajectory: case content and config) is kept in the record, so a resumed writer can tell a
        trajectory made from other inputs (:meth:`inputs_of`).
        """
        if self.mode != "a":
            raise DemoStoreError(f"{str(self.path)!r} is open read-only; open it with mode='a' to append")
        if not isinstance(traj_key, str) or not traj_key:
            raise DemoStoreError(f"traj_key={traj_key!r} must be a non-empty string")
        if if_exists not in ("skip", "error"):
            raise DemoStoreError(f"if_exists={if_exists!r} is not allowed; allowed: 'skip', 'error'")
        if traj_key in self._index:
            if if_exists == "error":
                raise DemoStoreError(f"trajectory {traj_key!r} is already committed")
            return False
        rows, header = self._validate(traj_key, samples)
        n = header["n"]
        start, stop = self._n, self._n + n
        rows["traj"] = np.full(n, len(self._records), dtype=np.int32)
        for name, arr in self._arrays.items():  # 1. the rows, past the committed end
            arr.resize((stop, *arr.shape[1:]))
            arr[start:stop] = rows[name]
        digest = _traj_digest(header, {c: hashlib.sha256(_le_bytes(rows[c])).digest() for c in self._hashed},
                              self._hashed)
        record = TrajectoryRecord(
            traj_key, header["case_id"], header["traj_index"], start, stop, digest, header["info"], str(inputs)
        )
        self._commit(record)  # 2. the record: from here on the trajectory exists
        self._records.append(record)
        self._index[traj_key] = len(self._records) - 1
        self._n = stop
        return True

    def _commit(self, record: TrajectoryRecord) -> None:
        t = len(self._records)
        self._commits.resize((t + 1,))
        self._commits[t] = _canonical_json(record.__dict__)

    def _validate(self, key: str, samples: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        where = f"trajectory {key!r}"
        allowed = (*_INPUT_KEYS, *(c for c in self._cols if c not in _COLUMNS))
        unknown = sorted(set(samples) - set(allowed))
        if unknown:
            raise DemoStoreError(
                f"{where}: unknown sample field {unknown[0]!r}; allowed: {', '.join(allowed)}"
            )
        missing = [k for k in _REQUIRED if k not in samples]
        if missing:
            raise DemoStoreError(f"{where}: missing sample field {missing[0]!r}")
        n = int(np.shape(samples["actions"])[0]) if np.ndim(samples["actions"]) else 0
        if n < 1:
            raise DemoStoreError(
                f"{where}: 'actions' must have at least one sample, shape {np.shape(samples['actions'])}"
            )
        s = self.schema
        rows: dict[str, np.ndarray] = {}

        def shaped(name: str, value: Any) -> np.ndarray:
            want = (n, *self._cols[name][1](s))
            a = np.asarray(value)
            if a.shape != want:
                raise DemoStoreError(f"{where}: {name!r} has shape {a.shape}, expected {want}")
            return a

        frames = shaped("frames", samples["frames"])
        if frames.dtype != np.uint8:
            if not np.issubdtype(frames.dtype, np.integer) and frames.dtype != bool:
                raise DemoStoreError(
                    f"{where}: 'frames' has dtype {frames.dtype}; expected uint8 label images"
                )
            if frames.size and (frames.min() < 0 or frames.max() > 255):
                raise DemoStoreError(f"{where}: 'frames' labels must be in 0..255")
        rows["frames"] = frames.astype(np.uint8)
        for name in ("actions", "g"):
            a = shaped(name, samples[name]).astype(np.float32)
            if not np.isfinite(a).all():
                raise DemoStoreError(f"{where}: {name!r} has non-finite values")
            rows[name] = a
        if samples.get("future_g") is None:
            rows["future_g"] = np.full((n, *self._cols["future_g"][1](s)), np.nan, dtype=np.float32)
        else:
            rows["future_g"] = shaped("future_g", samples["future_g"]).astype(np.float32)
        if "contact_n" in self._cols:
            rows["contact_n"] = (np.zeros((n, *self._cols["contact_n"][1](s)), dtype=np.float32)
                                 if samples.get("contact_n") is None
                                 else shaped("contact_n", samples["contact_n"]).astype(np.float32))
        for name in ("estimate", "lever_mm"):
            if name in self._cols:
                rows[name] = (np.full((n, *self._cols[name][1](s)), np.nan, dtype=np.float32)
                              if samples.get(name) is None else shaped(name, samples[name]).astype(np.float32))
        if samples.get("action_valid") is None:
            rows["action_valid"] = np.ones((n, *self._cols["action_valid"][1](s)), dtype=np.uint8)
        else:
            rows["action_valid"] = (
                shaped("action_valid", samples["action_valid"]).astype(bool).astype(np.uint8)
            )
        rows["phase"] = self._labels(where, "phase", samples["phase"], PHASES, n)
        rows["split"] = self._labels(where, "split", samples["split"], SPLITS, n)
        step = np.arange(n) if samples.get("step") is None else shaped("step", samples["step"])
        if not np.issubdtype(step.dtype, np.integer) or (step < 0).any():
            raise DemoStoreError(f"{where}: 'step' must be non-negative integers")
        rows["step"] = step.astype(np.int32)
        case_id, traj_index, info = samples["case_id"], samples["traj_index"], samples.get("info") or {}
        if not isinstance(case_id, str) or not case_id:
            raise DemoStoreError(f"{where}: 'case_id'={case_id!r} must be a non-empty string")
        if isinstance(traj_index, bool) or not isinstance(traj_index, int | np.integer) or traj_index < 0:
            raise DemoStoreError(f"{where}: 'traj_index'={traj_index!r} must be an integer >= 0")
        try:
            info = json.loads(json.dumps(info, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise DemoStoreError(f"{where}: 'info' must be JSON data: {exc}") from None
        if not isinstance(info, dict):
            raise DemoStoreError(f"{where}: 'info' must be a dict, got {type(info).__name__}")
        header = {"key": key, "case_id": case_id, "traj_index": int(traj_index), "n": n, "info": info}
        return rows, header

    @staticmethod
    def _labels(where: str, name: str, value: Any, names: tuple[str, ...], n: int) -> np.ndarray:
        a = np.asarray(value)
        if a.ndim == 0:
            a = np.full(n, a.item(), dtype=a.dtype)
        if a.shape != (n,):
            raise DemoStoreError(f"{where}: {name!r} has shape {a.shape}, expected one value or ({n},)")
        if a.dtype.kind in "US":
            lookup = {v: i for i, v in enumerate(names)}
            bad = sorted({str(v) for v in a.tolist() if v not in lookup})
            if bad:
                raise DemoStoreError(
                    f"{where}: {name}={bad[0]!r} is not allowed; allowed: {', '.join(names)}"
                )
            return np.array([lookup[v] for v in a.tolist()], dtype=np.uint8)
        if a.dtype.kind not in "iu" or a.min() < 0 or a.max() >= len(names):
            raise DemoStoreError(
                f"{where}: {name} values must be 0..{len(names) - 1} or one of {', '.join(names)}"
            )
        return a.astype(np.uint8)

    def set_meta(self, key: str, value: Any) -> None:
        """Store ``meta[key] = value`` (JSON data), e.g. a summary written when ``collect`` finishes."""
        if self.mode != "a":
            raise DemoStoreError(
                f"{str(self.path)!r} is open read-only; open it with mode='a' to change meta"
            )
        meta = dict(self.meta)
        meta[key] = json.loads(json.dumps(value, allow_nan=False))
        self._group.attrs["meta"] = meta

    # ------------------------------------------------------------------ reading
    @property
    def meta(self) -> dict[str, Any]:
        """The caller's metadata (config, versions, ...) stored at creation."""
        return dict(self._group.attrs["meta"])

    @property
    def records(self) -> list[TrajectoryRecord]:
        """Committed trajectories in commit order."""
        return list(self._records)

    def keys(self) -> list[str]:
        """Committed trajectory keys, sorted (the canonical order)."""
        return sorted(self._index)

    def inputs_of(self, traj_key: str) -> str:
        """The inputs hash recorded with a committed trajectory ("" when the writer gave none)."""
        if traj_key not in self._index:
            raise DemoStoreError(f"trajectory {traj_key!r} is not committed")
        return self._records[self._index[traj_key]].inputs

    def has(self, traj_key: str) -> bool:
        """True when ``traj_key`` is committed (a resumed writer skips it)."""
        return traj_key in self._index

    def __len__(self) -> int:
        """Number of committed samples."""
        return self._n

    @property
    def n_trajectories(self) -> int:
        """Number of committed trajectories."""
        return len(self._records)

    def column(self, name: str) -> np.ndarray:
        """One column over all committed rows, in storage order."""
        if name not in self._cols:
            raise DemoStoreError(f"column {name!r} does not exist; columns: {', '.join(self._cols)}")
        return self._arrays[name][: self._n]

    def trajectory(self, traj_key: str) -> dict[str, Any]:
        """All samples of one committed trajectory (arrays) with its ids."""
        if traj_key not in self._index:
            raise DemoStoreError(f"trajectory {traj_key!r} is not committed")
        rec = self._records[self._index[traj_key]]
        out: dict[str, Any] = {name: self._arrays[name][rec.start : rec.stop] for name in self._hashed}
        out.update(case_id=rec.case_id, traj_index=rec.traj_index, key=rec.key, info=dict(rec.info))
        return out

    def canonical_rows(self) -> np.ndarray:
        """Storage rows ordered by trajectory key, then by position in the trajectory: independent of the
        order trajectories completed in, so training reads the same data set the same way every run."""
        order = sorted(self._records, key=lambda r: r.key)
        if not order:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([np.arange(r.start, r.stop) for r in order]).astype(np.int64)

    def view(
        self, split: str | int | None = None, phase: str | int | Iterable[str | int] | None = None
    ) -> DemoView:
        """The samples of one split and/or some phases (names or numbers), in canonical order."""
        rows = self.canonical_rows()
        if split is not None:
            code = _code("split", split, SPLITS)
            rows = rows[self.column("split")[rows] == code]
        if phase is not None:
            phases = [phase] if isinstance(phase, str | int | np.integer) else list(phase)
            codes = [_code("phase", p, PHASES) for p in phases]
            rows = rows[np.isin(self.column("phase")[rows], codes)]
        return DemoView(self, rows)

    def counts(self) -> dict[str, Any]:
        """Samples and trajectories, per phase, per split, and per split and phase."""
        phase, split = self.column("phase"), self.column("split")
        by = {
            s: {p: int(((split == i) & (phase == j)).sum()) for j, p in enumerate(PHASES)}
            for i, s in enumerate(SPLITS)
        }
        traj_split = {s: 0 for s in SPLITS}
        for r in self._records:
            traj_split[SPLITS[int(split[r.start])]] += 1
        return {
            "samples": self._n,
            "trajectories": len(self._records),
            "phase": {p: int((phase == j).sum()) for j, p in enumerate(PHASES)},
            "split": {s: int((split == i).sum()) for i, s in enumerate(SPLITS)},
            "split_phase": by,
            "trajectories_by_split": traj_split,  # by the split of each trajectory's first sample
        }

    # ------------------------------------------------------------------ integrity
    def _column_digests(self) -> tuple[list[dict[str, bytes]], dict[int, str]]:
        """Per trajectory (commit order), the sha256 of each hashed column's stored bytes, and the
        trajectories (by position) whose rows could not be read at all, with the reason."""
        hashers = [{c: hashlib.sha256() for c in self._hashed} for _ in self._records]
        unreadable: dict[int, str] = {}
        starts = np.array([r.start for r in self._records], dtype=np.int64)
        chunk = int(self.schema["chunk_rows"])
        block = chunk * max(1, math.ceil(1024 / chunk))  # whole chunks, about 1024 rows a read
        for name in self._hashed:
            arr = self._arrays[name]
            for a in range(0, self._n, block):
                b = min(self._n, a + block)
                try:
                    data = arr[a:b]
                except Exception:  # noqa: BLE001 - a chunk that does not decode: find whose rows it holds
                    data = None
                t = int(np.searchsorted(starts, a, side="right") - 1)
                while t < len(self._records) and self._records[t].start < b:
                    r = self._records[t]
                    lo, hi = max(r.start, a), min(r.stop, b)
                    if data is not None:
                        hashers[t][name].update(_le_bytes(data[lo - a : hi - a]))
                    else:
                        try:
                            hashers[t][name].update(_le_bytes(arr[lo:hi]))
                        except Exception as exc:  # noqa: BLE001
                            unreadable.setdefault(t, f"column {name!r} cannot be read ({type(exc).__name__})")
                    t += 1
        return [{c: h.digest() for c, h in hs.items()} for hs in hashers], unreadable

    def content_hash(self) -> str:
        """sha256 of the committed samples and ids, trajectories in key order: the same data gives the same
        hash whatever the chunking, the commit order or the run; ``meta`` is not part of it."""
        schema = {
            k: self.schema[k] for k in ("frame_shape", "history", "horizon", "views", "phases", "splits")
        }
        schema["frame_shape"] = list(schema["frame_shape"])
        if "candidates" in self.schema:
            schema["candidates"] = self.schema["candidates"]
        h = hashlib.sha256(
            _canonical_json(
                {
                    "format": FORMAT,
                    "version": FORMAT_VERSION,
                    "schema": schema,
                    "columns": {c: self._cols[c][0] for c in self._hashed},
                }
            ).encode()
        )
        digests, unreadable = self._column_digests()
        damaged = self._damaged(digests, unreadable)
        if damaged:
            key, why = next(iter(damaged.items()))
            raise DemoStoreError(
                f"{str(self.path)!r}: trajectory {key!r} is damaged ({why}); {len(damaged)} damaged in all: "
                f"run 'rodforesight data verify {self.path} --repair' to drop them"
            )
        for t in sorted(range(len(self._records)), key=lambda i: self._records[i].key):
            rec = self._records[t]
            h.update(_traj_digest(rec.header(), digests[t], self._hashed).encode())
        return "sha256:" + h.hexdigest()

    def damaged(self) -> dict[str, str]:
        """Committed trajectories whose stored samples cannot be read or no longer match the hash recorded
        when they were committed: key -> reason, in commit order."""
        return self._damaged(*self._column_digests())

    def _damaged(self, digests: list[dict[str, bytes]], unreadable: dict[int, str]) -> dict[str, str]:
        out: dict[str, str] = {}
        for t, (r, d) in enumerate(zip(self._records, digests, strict=True)):
            if t in unreadable:
                out[r.key] = unreadable[t]
            elif _traj_digest(r.header(), d, self._hashed) != r.sha256:
                out[r.key] = "content does not match its recorded hash"
        return out

    def verify(self) -> list[str]:
        """Keys whose stored samples cannot be read or no longer match the hash recorded at commit."""
        return list(self.damaged())

    def stored_bytes(self) -> dict[str, int]:
        """Bytes on disk per array (compressed chunks and metadata)."""
        out = {}
        for name in (*self._cols, "commits"):
            out[name] = sum(f.stat().st_size for f in (self.path / name).rglob("*") if f.is_file())
        return out

    def __repr__(self) -> str:
        n, t = self._n, len(self._records)
        return f"DemoStore({str(self.path)!r}, mode={self.mode!r}, samples={n}, trajectories={t})"


def drop_trajectories(path: str | Path, keys: Iterable[str]) -> list[str]:
    """Rewrite the store at ``path`` without the trajectories ``keys`` (e.g. damaged ones), keeping every
    other trajectory, its record and the meta; the keys actually dropped. Crash-safe: the new store is
    built beside the old one and swapped in by renames, so a kill leaves the old or the new store."""
    import shutil

    path = Path(path)
    drop = set(keys)
    with DemoStore(path, mode="a") as old:
        dropped = [r.key for r in old.records if r.key in drop]
        if not dropped:
            return []
        tmp = path.with_name(path.name + ".rebuild")
        if tmp.exists():
            shutil.rmtree(tmp)
        s = old.schema
        with DemoStore.create(tmp, old.meta, s["frame_shape"], history=s["history"], horizon=s["horizon"],
                              chunk_rows=int(s["chunk_rows"]), candidates=int(s.get("candidates", 1))) as new:
            for rec in old.records:
                if rec.key in drop:
                    continue
                samples = old.trajectory(rec.key)
                samples.pop("key")
                new.append_trajectory(rec.key, samples, if_exists="error", inputs=rec.inputs)
        stale = path.with_name(path.name + ".old")
        if stale.exists():
            shutil.rmtree(stale)
        path.rename(stale)
        tmp.rename(path)
    shutil.rmtree(stale)
    return dropped


def merge_stores(sources: Iterable[str | Path], path: str | Path) -> DemoStore:
    """A new store at ``path`` holding every trajectory of ``sources`` (same kind and shapes), e.g. expert
    branches aggregated with branches at a controller's states. Keys become ``s<j>/<key>`` (source j), the
    meta keeps the first source's config and names every source with its content hash. Returned open for
    reading."""
    srcs = [DemoStore.open(p) for p in sources]
    try:
        if len(srcs) < 2:
            raise DemoStoreError(f"merging needs at least 2 stores, got {len(srcs)}")
        shape = ("frame_shape", "history", "horizon", "candidates", "branch_columns")
        first = srcs[0].schema
        for st in srcs[1:]:
            diff = [k for k in shape if st.schema.get(k) != first.get(k)]
            if diff:
                raise DemoStoreError(f"{str(st.path)!r} cannot be merged with {str(srcs[0].path)!r}: its {diff[0]} "
                                     f"is {st.schema.get(diff[0])!r}, not {first.get(diff[0])!r}")
        meta = {**{k: v for k, v in srcs[0].meta.items() if k in ("config", "versions", "policy", "policy_weights")},
                "kind": "merged", "sources": [{"path": str(st.path), "kind": st.meta.get("kind"),
                                               "content_hash": st.content_hash(),
                                               "controller": st.meta.get("controller")} for st in srcs]}
        with DemoStore.create(path, meta, first["frame_shape"], history=first["history"], horizon=first["horizon"],
                              chunk_rows=int(first["chunk_rows"]), candidates=int(first.get("candidates", 1))) as new:
            for j, st in enumerate(srcs):
                for rec in st.records:
                    samples = st.trajectory(rec.key)
                    samples.pop("key")
                    new.append_trajectory(f"s{j}/{rec.key}", samples, if_exists="error", inputs=rec.inputs)
    finally:
        for st in srcs:
            st.close()
    return DemoStore.open(path)


def _code(name: str, value: str | int, names: tuple[str, ...]) -> int:
    if isinstance(value, str):
        if value not in names:
            raise DemoStoreError(f"{name}={value!r} is not allowed; allowed: {', '.join(names)}")
        return names.index(value)
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < len(names):
        raise DemoStoreError(
            f"{name}={value!r} is not allowed; allowed: {', '.join(names)} or 0..{len(names) - 1}"
        )
    return int(value)


class DemoView:
    """An indexable selection of samples (no torch): ``view[i]`` is one sample as a dict, ``view[idx]``
    (slice or integer array) a batch of stacked arrays. Reads from disk unless made with :meth:`load`."""

    def __init__(
        self, store: DemoStore, rows: np.ndarray, columns: dict[str, np.ndarray] | None = None
    ) -> None:
        self.store = store
        self.rows = np.asarray(rows, dtype=np.int64)
        self._columns = columns  # in-memory columns aligned with ``rows`` (after load)
        recs = store._records
        self._case_ids = np.array([r.case_id for r in recs], dtype=object)
        self._traj_index = np.array([r.traj_index for r in recs], dtype=np.int64)
        self._keys = np.array([r.key for r in recs], dtype=object)

    def __len__(self) -> int:
        return len(self.rows)

    def load(self) -> DemoView:
        """The same view with every column read into memory (one pass over the chunks)."""
        cols = {name: self._read(name, np.arange(len(self.rows))) for name in self.store._cols}
        return DemoView(self.store, self.rows, cols)

    def _read(self, name: str, pos: np.ndarray) -> np.ndarray:
        if self._columns is not None:
            return self._columns[name][pos]
        rows = self.rows[pos]
        if rows.size == 0:
            return self.store._arrays[name][0:0]
        uniq, inverse = np.unique(rows, return_inverse=True)
        lo, hi = int(uniq[0]), int(uniq[-1]) + 1
        if hi - lo <= 2 * len(uniq):  # dense: one contiguous read
            return self.store._arrays[name][lo:hi][uniq - lo][inverse]
        return self.store._arrays[name].oindex[uniq][inverse]

    def column(self, name: str) -> np.ndarray:
        """One column over the view (an array, or the ids ``case_id``, ``traj_key``, ``traj_index``).

        Sample fields: frames, actions, g, future_g, action_valid, phase, split, step and the ids."""
        pos = np.arange(len(self.rows))
        ids = {"case_id": self._case_ids, "traj_key": self._keys, "traj_index": self._traj_index}
        if name in ids:
            return ids[name][self._read("traj", pos)]
        if name not in self.store._hashed:
            raise DemoStoreError(
                f"column {name!r} does not exist; columns: {', '.join([*self.store._hashed, *ids])}"
            )
        return self._read(name, pos)

    def __getitem__(self, index: int | slice | np.ndarray) -> dict[str, Any]:
        scalar = isinstance(index, int | np.integer)
        if scalar:
            if not -len(self.rows) <= index < len(self.rows):
                raise IndexError(f"sample {index} out of range for a view of {len(self.rows)}")
            pos = np.array([index % len(self.rows)])
        elif isinstance(index, slice):
            pos = np.arange(len(self.rows))[index]
        else:
            pos = np.asarray(index, dtype=np.int64)
        out: dict[str, Any] = {name: self._read(name, pos) for name in self.store._cols}
        traj = out.pop("traj")  # the commit position: a storage detail, replaced by the ids
        out["case_id"] = self._case_ids[traj]
        out["traj_key"] = self._keys[traj]
        out["traj_index"] = self._traj_index[traj]
        if scalar:
            return {k: _scalar(v[0]) for k, v in out.items()}
        return out

    def counts(self) -> dict[str, dict[str, int]]:
        """Samples of this view per phase and per split."""
        phase, split = self._read("phase", np.arange(len(self))), self._read("split", np.arange(len(self)))
        return {
            "phase": {p: int((phase == j).sum()) for j, p in enumerate(PHASES)},
            "split": {s: int((split == i).sum()) for i, s in enumerate(SPLITS)},
        }


def _scalar(v: Any) -> Any:
    """numpy 0-d values as Python scalars; arrays and strings as they are."""
    return v.item() if isinstance(v, np.generic) else v
