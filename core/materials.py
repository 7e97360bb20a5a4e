"""Material table for the five rod materials of the paper.

Every value is a room-temperature handbook value; the source of each is given beside it. The paper
specifies only the Young's moduli of the training materials (and that carbon-epoxy lies inside
[117, 193] GPa); the rest are standard values recorded here once so that no backend guesses them.

``hardening_modulus`` H is the slope of stress over *plastic* strain in the bilinear law, so the
post-yield tangent is E·H / (E + H). For metals it is the linear fit from yield to ultimate strength:
H = (σ_u − σ_y) / ε_f.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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
        for field in ("young", "density", "yield_stress"):
            value = getattr(self, field)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"Material {self.name!r}: {field}={value!r} must be positive and finite")
        if not (-1.0 < self.poisson < 0.5):
            raise ValueError(f"Material {self.name!r}: poisson={self.poisson!r} must lie in (-1, 0.5)")
        if not (math.isfinite(self.hardening_modulus) and self.hardening_modulus >= 0):
            raise ValueError(
                f"Material {self.name!r}: hardening_modulus={self.hardening_modulus!r} must be >= 0"
            )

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


def get_material(name: str) -> Material:
    """Look up a material by its key, with an error that lists the known keys."""
    try:
        return MATERIALS[name]
    except KeyError:
        raise ValueError(f"material={name!r} is unknown; allowed: {', '.join(MATERIALS)}") from None
