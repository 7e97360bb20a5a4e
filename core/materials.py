"""Material table for the five rod materials of the paper.

Every value is a room-temperature handbook value; the source of each is given beside it. The paper
specifies only the Young's moduli of the training materials (and that carbon-epoxy lies inside
[117, 193] GPa); the rest are standard values recorded here once so that no backend guesses them.

``hardening_modulus`` H is the slope of stress over *plastic* strain in the bilinear law, so the
post-yield tangent is E·H / (E + H). For metals it is the linear fit from yield to ultimate strength:
H = (σ_u − σ_y) / ε_f.

Materials beyond the five come from a materials file (TOML or JSON, ``--materials FILE`` or the config
key ``materials_file``), a config's ``[materials.NAME]`` tables, or a plugin's ``rodforesight_materials``
hook; all pass the same :class:`Material` validation. Nothing here is process-wide: a run's configuration
gathers its materials (its own and the plugins') into the task (:attr:`TaskSpec.materials
<rodforesight.core.task.TaskSpec>`), and :func:`get_material` looks a name up among the built-ins and the
table it is given::

    [materials.ti6al4v]                 # {"materials": {"ti6al4v": {...}}} in JSON
    young = 113.8e9                     # Pa (SI units throughout, as in Material)
    poisson = 0.342
    density = 4430.0                    # kg/m³
    yield_stress = 880e6                # Pa
    hardening_modulus = 1.2e9           # Pa, slope of stress over plastic strain
    source = "ASM Aerospace Specification Metals, Ti-6Al-4V annealed"
"""


from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from rodforesight.core.errors import UserError

NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
#: Plausible ranges (SI) of user-defined materials that catch unit slips, e.g. a modulus written in GPa.
RANGES = {"young": (1e6, 2e12, "Pa"), "density": (1.0, 25000.0, "kg/m^3"), "yield_stress": (1e3, 2e10, "Pa")}


@dataclass(frozen=True)
class Material:
    """Isotropic, bilinear elastoplastic rod material (SI units)."""

    name: str
    young: float  # Pa
    poisson: float
    density: float  # kg/m^3
    yield_stress: float  # Pa
    hardening_modulus: float  # Pa, slope of stress over plastic strain
    role: str = "custom"
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise UserError(f"Material name={self.name!r} must be letters, digits, '_', '.' or '-'")
        for name in ("young", "poisson", "density", "yield_stress", "hardening_modulus"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise UserError(f"Material {self.name!r}: {name}={value!r} must be a finite number")
        for name in ("young", "density", "yield_stress"):
            if not getattr(self, name) > 0:
                raise UserError(f"Material {self.name!r}: {name}={getattr(self, name)!r} must be positive and finite")
        if not (-1.0 < self.poisson < 0.5):
            raise UserError(f"Material {self.name!r}: poisson={self.poisson!r} must lie in (-1, 0.5)")
        if self.hardening_modulus < 0:
            raise UserError(
                f"Material {self.name!r}: hardening_modulus={self.hardening_modulus!r} must be >= 0"
            )
        for name in ("role", "source"):
            if not isinstance(getattr(self, name), str):
                raise UserError(f"Material {self.name!r}: {name}={getattr(self, name)!r} must be a string")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + ν))."""
        return self.young / (2.0 * (1.0 + self.poisson))

    @property
    def tangent_modulus(self) -> float:
        """Post-yield slope of stress over total strain, E·H / (E + H)."""
        return self.young * self.hardening_modulus / (self.young + self.hardening_modulus)

    @property
    def yield_strain(self) -> float:
        """σ_y / E."""
        return self.yield_stress / self.young


GPA = 1e9
MPA = 1e6

MATERIALS: dict[str, Material] = {
    # ASM Handbook Vol. 1 / AK Steel 304 data sheet (annealed): E 193 GPa, ν 0.29, ρ 8000 kg/m³,
    # σ_y 215 MPa, σ_u 505 MPa, elongation 70 % -> H = (505 - 215) / 0.70 = 0.41 GPa.
    "aisi304": Material("aisi304", 193 * GPA, 0.29, 8000.0, 215 * MPA, 0.414 * GPA, "training",
                        "ASM Handbook Vol. 1; AK Steel 304/304L product data (annealed)"),
    # Copper Development Association, C11000 H02 (half hard) rod: E 117 GPa, ν 0.34, ρ 8890 kg/m³,
    # σ_y 250 MPa, σ_u 290 MPa, elongation 25 % -> H = 0.16 GPa.
    "c11000": Material("c11000", 117 * GPA, 0.34, 8890.0, 250 * MPA, 0.16 * GPA, "training",
                       "Copper Development Association, C11000 H02 rod"),
    # Daniel & Ishai, Engineering Mechanics of Composite Materials, AS4/3501-6 unidirectional:
    # E1 142 GPa, ν12 0.27, ρ 1580 kg/m³; treated as an isotropic surrogate (the paper's choice).
    # Brittle in reality: the longitudinal compressive strength 1440 MPa is taken as the yield
    # stress, with a steep hardening modulus (0.1 E) standing in for the lack of ductility.
    "carbon_epoxy": Material("carbon_epoxy", 142 * GPA, 0.27, 1580.0, 1440 * MPA, 14.2 * GPA, "training",
                             "Daniel & Ishai, AS4/3501-6 unidirectional (isotropic surrogate)"),
    # ASM Aerospace Specification Metals, 6061-T6: E 68.9 GPa, ν 0.33, ρ 2700 kg/m³, σ_y 276 MPa,
    # σ_u 310 MPa, elongation 12 % -> H = 0.283 GPa.
    "al6061_t6": Material("al6061_t6", 68.9 * GPA, 0.33, 2700.0, 276 * MPA, 0.283 * GPA, "unseen test",
                          "ASM Aerospace Specification Metals, 6061-T6"),
    # BASF Ultramid A3K (PA66), dry as moulded, ISO 527: E 3.5 GPa, ν 0.39, ρ 1130 kg/m³,
    # σ_y 85 MPa at 4.5 % strain, σ_u 85 MPa; post-yield slope taken as 0.2 GPa (isotropic surrogate).
    "pa66": Material("pa66", 3.5 * GPA, 0.39, 1130.0, 85 * MPA, 0.2 * GPA, "unseen test",
                     "BASF Ultramid A3K data sheet, dry as moulded (isotropic surrogate)"),
}

TRAINING_MATERIALS = ("aisi304", "c11000", "carbon_epoxy")
TEST_MATERIALS = ("al6061_t6", "pa66")


MATERIAL_FIELDS = tuple(f.name for f in fields(Material) if f.name != "name")
REQUIRED_FIELDS = ("young", "poisson", "density", "yield_stress", "hardening_modulus")


def material_from_dict(name: Any, raw: Any, where: str = "materials") -> Material:
    """A :class:`Material` from one plain table of a materials file; errors name the material and the field."""
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise UserError(f"{where}: material name {name!r} must be letters, digits, '_', '.' or '-'")
    if not isinstance(raw, dict):
        raise UserError(f"{where}: material {name!r} must be a table of {', '.join(REQUIRED_FIELDS)}")
    data = dict(raw)
    if data.pop("name", name) != name:
        raise UserError(f"{where}: material {name!r} has name={raw['name']!r}; drop it or make it equal")
    unknown = sorted(set(data) - set(MATERIAL_FIELDS))
    if unknown:
        raise UserError(f"{where}: material {name!r}: field {unknown[0]!r} is unknown; "
                         f"allowed: {', '.join(MATERIAL_FIELDS)}")
    missing = [f for f in REQUIRED_FIELDS if f not in data]
    if missing:
        raise UserError(f"{where}: material {name!r}: missing required field {missing[0]!r} (SI units)")
    data.setdefault("role", "custom")
    try:
        mat = Material(name, **data)
    except (ValueError, TypeError) as exc:
        raise UserError(f"{where}: {exc}") from None
    for f, (lo, hi, unit) in RANGES.items():
        value = getattr(mat, f)
        if not lo <= value <= hi:
            raise UserError(f"{where}: material {name!r}: {f}={value!r} must lie in [{lo:g}, {hi:g}] {unit} "
                             f"(SI units, e.g. 200 GPa = 200e9)")
    if mat.yield_stress >= mat.young:
        raise UserError(f"{where}: material {name!r}: yield_stress={mat.yield_stress!r} must be below "
                         f"young={mat.young!r} (a yield strain below 1)")
    return mat


def materials_from_obj(doc: Any, source: str = "materials") -> list[Material]:
    """Validate a parsed materials document ``{"materials": {name: {field: value}}}``."""
    if not isinstance(doc, dict) or not isinstance(doc.get("materials"), dict):
        raise UserError(f"{source}: top level must have a table 'materials' of materials by name")
    mats = [material_from_dict(n, raw, source) for n, raw in doc["materials"].items()]
    for m in mats:
        if m.name in MATERIALS and m != MATERIALS[m.name]:
            raise UserError(f"{source}: material {m.name!r} is built in; choose another name")
    return mats


def read_materials_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read and validate a TOML or JSON materials file; the plain, validated tables by name."""
    p = Path(path)
    where = f"materials file {str(p)!r}"
    if not p.exists():
        raise UserError(f"{where} does not exist")
    if not p.is_file():
        raise UserError(f"{where} is not a file")
    try:
        text = p.read_text()
        doc = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        kind = "JSON" if p.suffix.lower() == ".json" else "TOML"
        raise UserError(f"{where} is not valid {kind}: {exc}") from None
    except OSError as exc:
        raise UserError(f"{where} cannot be read: {exc}") from None
    mats = materials_from_obj(doc, where)
    return {m.name: {f: getattr(m, f) for f in MATERIAL_FIELDS} for m in mats}


def material_table(materials: Any = ()) -> dict[str, Material]:
    """Materials by name: ``materials`` (Material objects) after the built-ins; a different definition under
    a built-in name is an error naming it."""
    out = dict(MATERIALS)
    for m in materials:
        if not isinstance(m, Material):
            raise UserError(f"{m!r} is not a Material")
        if m.name in MATERIALS and m != MATERIALS[m.name]:
            raise UserError(f"material {m.name!r} is built in; choose another name")
        out.setdefault(m.name, m)
    return out


def get_material(name: str, materials: Any = ()) -> Material:
    """A material by key among the built-ins and ``materials``, with an error that lists the known keys."""
    if name in MATERIALS:
        return MATERIALS[name]
    known = material_table(materials)
    try:
        return known[name]
    except KeyError:
        raise UserError(f"material={name!r} is unknown; allowed: {', '.join(known)}") from None
