"""Insertion cases and the fixed case sets of the paper's evaluation protocol.

A case file is JSON: ``{"cases": [{"id", "material", "diameter_mm", "grasp", "hole_offset_mm",
"initial": {"x_mm", "z_mm", "d_mm", "theta_x_deg", "theta_z_deg"}, "seed"}, ...]}`` (extra keys are
kept). ``hole_offset_mm`` places the hole relative to its nominal world position; ``initial`` is the
rod's initial distal geometry in the hole frame. The sets are generated deterministically from a
seed and committed, so they are fixed before any controller runs. A case may name a built-in material or
one of the materials it is validated against (a task's :meth:`~rodforesight.core.task.TaskSpec.material_names`).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.errors import UserError

from .materials import MATERIALS

INITIAL_KEYS = ("x_mm", "z_mm", "d_mm", "theta_x_deg", "theta_z_deg")


class CaseFileError(UserError):
    """A case file or case entry that does not match the schema; the message names case and field."""


@dataclass(frozen=True)
class InsertionCase:
    """One insertion trial: rod material and size, grasp, hole placement and initial distal geometry."""

    id: str
    material: str
    diameter_mm: float
    grasp: int
    hole_offset_mm: tuple[float, float, float]
    initial: tuple[float, float, float, float, float]  # x, z, d (mm), θx, θz (deg)
    seed: int = 0
    extras: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def initial_g(self) -> np.ndarray:
        """Initial g = [x, z, d, θx, θz]."""
        return np.asarray(self.initial, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        """Schema form (extras first, so the schema keys win)."""
        return {
            **self.extras,
            "id": self.id,
            "material": self.material,
            "diameter_mm": self.diameter_mm,
            "grasp": self.grasp,
            "hole_offset_mm": list(self.hole_offset_mm),
            "initial": dict(zip(INITIAL_KEYS, self.initial, strict=True)),
            "seed": self.seed,
        }

    @classmethod
    def from_dict(cls, raw: Any, where: str = "case", materials: Collection[str] = MATERIALS) -> InsertionCase:
        """Validate one schema entry against the material keys ``materials`` (default: the built-ins); errors
        name ``where`` (e.g. ``cases[3] (id 'a')``) and the field."""
        if not isinstance(raw, dict):
            raise CaseFileError(f"{where}: must be an object, got {type(raw).__name__}")
        cid = raw.get("id")
        if isinstance(cid, str) and cid:
            where = f"{where} (id {cid!r})"

        def need(key: str) -> Any:
            if key not in raw:
                raise CaseFileError(f"{where}: missing required field {key!r}")
            return raw[key]

        def number(value: Any, name: str) -> float:
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise CaseFileError(f"{where}: field {name!r} = {value!r} must be a finite number")
            return float(value)

        if not isinstance(cid, str) or not cid:
            raise CaseFileError(f"{where}: field 'id' = {cid!r} must be a non-empty string")
        material = need("material")
        if not isinstance(material, str) or material not in materials:
            raise CaseFileError(
                f"{where}: field 'material' = {material!r} is unknown; allowed: {'|'.join(materials)} (more from "
                f"a materials file, the configuration's materials table, or a materials plugin)"
            )
        diameter = number(need("diameter_mm"), "diameter_mm")
        if not 0.5 <= diameter <= 20.0:
            raise CaseFileError(f"{where}: field 'diameter_mm' = {diameter} must lie in [0.5, 20] mm")
        grasp = need("grasp")
        if isinstance(grasp, bool) or grasp not in (0, 1, 2):
            raise CaseFileError(f"{where}: field 'grasp' = {grasp!r} must be 0, 1 or 2")
        offset = need("hole_offset_mm")
        if not isinstance(offset, list | tuple) or len(offset) != 3:
            raise CaseFileError(f"{where}: field 'hole_offset_mm' = {offset!r} must be [dx, dy, dz]")
        offset_t = tuple(number(v, f"hole_offset_mm[{i}]") for i, v in enumerate(offset))
        initial = need("initial")
        if not isinstance(initial, dict):
            raise CaseFileError(f"{where}: field 'initial' must be an object with keys {INITIAL_KEYS}")
        init_t = []
        for k in INITIAL_KEYS:
            if k not in initial:
                raise CaseFileError(f"{where}: missing required field 'initial.{k}'")
            init_t.append(number(initial[k], f"initial.{k}"))
        if init_t[2] >= 0:
            raise CaseFileError(f"{where}: field 'initial.d_mm' = {init_t[2]} must be < 0 (outside the hole)")
        for k, v in zip(INITIAL_KEYS[3:], init_t[3:], strict=True):
            if abs(v) >= 80:
                raise CaseFileError(f"{where}: field 'initial.{k}' = {v} must lie in (-80, 80) degrees")
        seed = need("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise CaseFileError(f"{where}: field 'seed' = {seed!r} must be an integer >= 0")
        extras = {k: v for k, v in raw.items() if k not in
                  ("id", "material", "diameter_mm", "grasp", "hole_offset_mm", "initial", "seed")}
        return cls(cid, material, diameter, int(grasp), offset_t, tuple(init_t), seed, extras)


def load_cases(path: str | Path, materials: Collection[str] = MATERIALS) -> list[InsertionCase]:
    """Read and validate a case file against the material keys ``materials``; duplicate ids are an error."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise CaseFileError(f"case file {str(path)!r} does not exist") from None
    except json.JSONDecodeError as exc:
        raise CaseFileError(f"case file {str(path)!r} is not valid JSON: {exc}") from None
    return cases_from_obj(raw, source=str(path), materials=materials)


def cases_from_obj(raw: Any, source: str = "<cases>", materials: Collection[str] = MATERIALS) -> list[InsertionCase]:
    """Validate a parsed case document against the material keys ``materials``."""
    if not isinstance(raw, dict) or not isinstance(raw.get("cases"), list):
        raise CaseFileError(f"{source}: top level must be an object with a list under 'cases'")
    cases, seen = [], set()
    for i, entry in enumerate(raw["cases"]):
        case = InsertionCase.from_dict(entry, where=f"{source}: cases[{i}]", materials=materials)
        if case.id in seen:
            raise CaseFileError(f"{source}: cases[{i}]: duplicate id {case.id!r}")
        seen.add(case.id)
        cases.append(case)
    return cases


def dump_cases(cases: list[InsertionCase], meta: dict[str, Any] | None = None) -> str:
    """Canonical JSON text (stable key order and float formatting, so regeneration is byte-identical)."""
    doc = {"meta": meta or {}, "cases": [c.to_dict() for c in cases]}
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def save_cases(path: str | Path, cases: list[InsertionCase], meta: dict[str, Any] | None = None) -> None:
    """Write a canonical case file."""
    Path(path).write_text(dump_cases(cases, meta))


def find_case(cases: list[InsertionCase], case_id: str) -> InsertionCase:
    """The case with this id, or an error listing a few that exist."""
    for c in cases:
        if c.id == case_id:
            return c
    sample = ", ".join(c.id for c in cases[:5])
    raise CaseFileError(f"case id {case_id!r} not found; {len(cases)} cases, e.g. {sample}")


@dataclass(frozen=True)
class CaseRanges:
    """Sampling ranges of one case family (mm, degrees)."""

    xz_mm: float = 24.0
    d_mm: tuple[float, float] = (-85.0, -60.0)
    tilt_deg: float = 20.0

    def __post_init__(self) -> None:
        _finite("xz_mm", self.xz_mm, 0.0)
        _finite("tilt_deg", self.tilt_deg, 0.0)
        if self.tilt_deg >= 80:
            raise UserError(f"tilt_deg={self.tilt_deg} must be < 80 degrees")
        lo, hi = self.d_mm
        _finite("d_mm[0]", lo)
        _finite("d_mm[1]", hi)
        if not lo <= hi < 0:
            raise UserError(f"d_mm={list(self.d_mm)} must be [low, high] with low <= high < 0 (outside the hole)")


def _finite(name: str, value: float, low: float | None = None, positive: bool = False) -> None:
    """Range check of one numeric setting; ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UserError(f"{name}={value!r} must be a finite number")
    if positive and value <= 0:
        raise UserError(f"{name}={value!r} must be > 0")
    if low is not None and value < low:
        raise UserError(f"{name}={value!r} must be >= {low:g}")


@dataclass(frozen=True)
class CaseSetSpec:
    """Hole-position grid and sampling ranges of the paper's case sets."""

    grid_x_mm: tuple[float, ...] = (-24.0, -8.0, 8.0, 24.0)
    grid_y_mm: tuple[float, ...] = (-6.0, 6.0)
    grid_z_mm: tuple[float, ...] = (-24.0, -8.0, 8.0, 24.0)
    in_distribution: CaseRanges = field(default_factory=CaseRanges)
    generalisation: CaseRanges = field(default_factory=lambda: CaseRanges(30.0, (-95.0, -55.0), 25.0))
    generalisation_offset_mm: tuple[float, float, float] = (32.0, 9.0, 32.0)
    unseen_min_distance_mm: float = 3.0
    seed: int = 20260101

    def __post_init__(self) -> None:
        for name in ("grid_x_mm", "grid_y_mm", "grid_z_mm"):
            values = getattr(self, name)
            if not values:
                raise UserError(f"{name}=[] must list at least one hole position")
            for i, v in enumerate(values):
                _finite(f"{name}[{i}]", v)
        for i, v in enumerate(self.generalisation_offset_mm):
            _finite(f"generalisation_offset_mm[{i}]", v, positive=True)
        _finite("unseen_min_distance_mm", self.unseen_min_distance_mm, 0.0)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise UserError(f"seed={self.seed!r} must be an integer >= 0")

    @property
    def grid(self) -> list[tuple[float, float, float]]:
        """The 4 × 2 × 4 training hole offsets; a cell's index is its position in this list."""
        return list(itertools.product(self.grid_x_mm, self.grid_y_mm, self.grid_z_mm))

    def cell_of(self, offset: tuple[float, float, float]) -> int | None:
        """Index of the grid cell at this offset, or None for an off-grid (unseen) position."""
        for i, p in enumerate(self.grid):
            if np.allclose(p, offset, atol=1e-6):
                return i
        return None


def draw_initial(rng: np.random.Generator, r: CaseRanges) -> tuple[float, ...]:
    """One initial pose (x, z, d mm, θx, θz °) drawn from the ranges ``r`` (case generation, collection)."""
    x, z = rng.uniform(-r.xz_mm, r.xz_mm, 2)
    d = rng.uniform(*r.d_mm)
    tx, tz = rng.uniform(-r.tilt_deg, r.tilt_deg, 2)
    return tuple(round(float(v), 4) for v in (x, z, d, tx, tz))


def _materials(counts: dict[str, int], rng: np.random.Generator) -> list[str]:
    mats = [m for m, n in counts.items() for _ in range(n)]
    return [mats[i] for i in rng.permutation(len(mats))]


def generate_in_distribution(spec: CaseSetSpec = CaseSetSpec()) -> list[InsertionCase]:
    """The 90 fixed configurations: 29 AISI 304, 31 C11000, 30 carbon-epoxy on the training grid."""
    rng = np.random.default_rng(spec.seed)
    mats = _materials({"aisi304": 29, "c11000": 31, "carbon_epoxy": 30}, rng)
    grid = spec.grid
    cases = []
    for i, m in enumerate(mats):
        cell = int(rng.integers(len(grid)))
        cases.append(InsertionCase(
            id=f"id-{i:03d}", material=m, diameter_mm=4.0, grasp=int(rng.integers(3)),
            hole_offset_mm=tuple(float(v) for v in grid[cell]),
            initial=draw_initial(rng, spec.in_distribution), seed=spec.seed % 100000 + i,
            extras={"hole_cell": cell},
        ))
    return cases


def generate_generalisation(spec: CaseSetSpec = CaseSetSpec()) -> list[InsertionCase]:
    """256 cases (88 / 87 / 81) at unseen hole positions with broader initial poses."""
    rng = np.random.default_rng(spec.seed + 1)
    mats = _materials({"aisi304": 88, "c11000": 87, "carbon_epoxy": 81}, rng)
    grid = np.asarray(spec.grid)
    lim = np.asarray(spec.generalisation_offset_mm)
    cases = []
    for i, m in enumerate(mats):
        while True:
            off = rng.uniform(-lim, lim)
            if np.min(np.linalg.norm(grid - off, axis=1)) >= spec.unseen_min_distance_mm:
                break
        cases.append(InsertionCase(
            id=f"gen-{i:03d}", material=m, diameter_mm=4.0, grasp=int(rng.integers(3)),
            hole_offset_mm=tuple(round(float(v), 4) for v in off),
            initial=draw_initial(rng, spec.generalisation), seed=spec.seed % 100000 + 1000 + i,
        ))
    return cases


def variant(cases: list[InsertionCase], suffix: str, **changes: Any) -> list[InsertionCase]:
    """The same configurations with some fields changed (diameter or material studies)."""
    from dataclasses import replace

    return [replace(c, id=f"{c.id}-{suffix}", **changes) for c in cases]


def generate_all(spec: CaseSetSpec = CaseSetSpec()) -> dict[str, list[InsertionCase]]:
    """Every fixed case set, by file stem."""
    base = generate_in_distribution(spec)
    return {
        "in_distribution": base,
        "generalisation": generate_generalisation(spec),
        "diameter_3mm": variant(base, "d3", diameter_mm=3.0),
        "diameter_5mm": variant(base, "d5", diameter_mm=5.0),
        "material_al6061_t6": variant(base, "al6061", material="al6061_t6"),
        "material_pa66": variant(base, "pa66", material="pa66"),
    }
