"""Solver and discretisation options of the Cosserat backend, validated with messages naming the field."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from rodforesight.core.errors import UserError


@dataclass(frozen=True)
class CosseratOptions:
    """Options of :class:`~rodforesight.backends.cosserat.backend.CosseratBackend`.

    ``elements`` 0 means "use task.rod.elements". Contact acts at ``contact_samples`` points per
    element (1: the nodes, spheres of the rod radius) plus each chord's point closest to the entry
    edge; the compiled kernel handles 1 (more fall back to numpy). Friction is a tangential spring of
    stiffness ``friction_stiffness_n_per_m`` bounded by Coulomb's law. ``batch_threads`` > 1 solves the
    members of a ``step_batch`` in that many contiguous chunks on threads (the compiled solve releases
    the GIL; results are bit-identical to one thread).
    """

    elements: int = 0
    fibre_rings: int = 6
    fibre_sectors: int = 16
    plasticity: bool = True
    contact: bool = True
    friction: bool = True
    contact_samples: int = 1
    friction_stiffness_n_per_m: float = 1e5
    substeps: int = 1
    max_halvings: int = 6
    max_newton: int = 40
    force_tol_n: float = 1e-7
    mass_damping_per_s: float = 20.0
    gravity: bool = True
    max_translation_mm: float = 5.0
    max_rotation_deg: float = 10.0
    batch_threads: int = 1

    def __post_init__(self) -> None:
        ints = {
            "elements": 0,
            "fibre_rings": 1,
            "fibre_sectors": 4,
            "contact_samples": 1,
            "substeps": 1,
            "max_halvings": 0,
            "max_newton": 1,
            "batch_threads": 1,
        }
        for name, lo in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise UserError(f"cosserat.{name}={v!r} must be an integer >= {lo}")
        if self.elements == 1:
            raise UserError("cosserat.elements=1 must be 0 (task default) or >= 2")
        for name in ("friction_stiffness_n_per_m", "force_tol_n", "max_translation_mm", "max_rotation_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise UserError(f"cosserat.{name}={v!r} must be a positive finite number")
        v = self.mass_damping_per_s
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
            raise UserError(f"cosserat.mass_damping_per_s={v!r} must be a finite number >= 0")
        for name in ("plasticity", "contact", "friction", "gravity"):
            if not isinstance(getattr(self, name), bool):
                raise UserError(f"cosserat.{name}={getattr(self, name)!r} must be true or false")

    @classmethod
    def from_dict(cls, options: dict) -> CosseratOptions:
        """Build from keyword options; unknown keys are an error listing the allowed ones."""
        known = {f.name for f in fields(cls)}
        unknown = set(options) - known
        if unknown:
            raise UserError(f"unknown cosserat option(s) {sorted(unknown)}; allowed: {', '.join(sorted(known))}")
        return cls(**options)
