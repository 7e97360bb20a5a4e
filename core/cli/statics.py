"""``rodforesight statics``: clamp a rod over its proximal band, load the tip, solve to equilibrium."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace

from rodforesight.core.backend import CapabilityError, StaticsProblem
from rodforesight.core.config import plugin_materials
from rodforesight.core.materials import (
    GPA,
    MPA,
    Material,
    get_material,
    materials_from_obj,
    read_materials_file,
)
from rodforesight.core.registry import get_registry


def _vec3(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be three comma-separated numbers, e.g. 0,0,1"
        ) from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} must be three comma-separated numbers, e.g. 0,0,1")
    if not all(math.isfinite(v) for v in parts):
        raise argparse.ArgumentTypeError(f"{text!r} must be three finite numbers")
    return parts  # type: ignore[return-value]


def _number(low: float, strict: bool, integer: bool = False):
    """argparse type: a finite number (an integer with ``integer``) above ``low`` (at least, unless ``strict``)."""

    def parse(text: str) -> float | int:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(value) or value < low or (strict and value == low):
            raise argparse.ArgumentTypeError(f"{text} must be {'>' if strict else '>='} {low:g}")
        return value

    parse.__name__ = "integer" if integer else "number"
    return parse


POSITIVE = _number(0.0, strict=True)
NON_NEGATIVE = _number(0.0, strict=False)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("statics", help="static equilibrium of a clamped, tip-loaded rod")
    p.add_argument("--backend", default="cosserat", help="registered backend with the statics capability")
    p.add_argument("--material", default="aisi304",
                   help="material key (default aisi304): a built-in, one of --materials FILE or of a plugin")
    p.add_argument("--materials", metavar="FILE", help="TOML or JSON file of further materials (see core/materials.py)")
    p.add_argument("--young-gpa", type=POSITIVE, help="custom Young's modulus (GPa); overrides the material's")
    p.add_argument("--poisson", type=float, help="custom Poisson ratio")
    p.add_argument("--density", type=POSITIVE, help="custom density (kg/m³)")
    p.add_argument("--yield-mpa", type=POSITIVE, help="custom yield stress (MPa)")
    p.add_argument(
        "--hardening-gpa", type=NON_NEGATIVE, help="custom hardening modulus H (GPa, stress over plastic strain)"
    )
    p.add_argument("--length-mm", type=POSITIVE, default=100.0)
    p.add_argument("--diameter-mm", type=POSITIVE, default=4.0)
    p.add_argument("--elements", type=_number(1, strict=False, integer=True), default=20)
    p.add_argument(
        "--clamp-mm", type=NON_NEGATIVE, default=10.0, help="clamped band [0, clamp]; free length = length − clamp"
    )
    p.add_argument(
        "--tip-force", type=_vec3, default=(0.0, 0.0, 0.0), metavar="FX,FY,FZ", help="tip force (N)"
    )
    p.add_argument(
        "--tip-moment", type=_vec3, default=(0.0, 0.0, 0.0), metavar="MX,MY,MZ", help="tip moment (N·m)"
    )
    p.add_argument("--load-steps", type=_number(1, strict=False, integer=True), default=10)
    p.add_argument("--gravity", action=argparse.BooleanOptionalAction, default=False, help="gravity −z (off)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def material_from_args(args: argparse.Namespace) -> Material:
    """The named material (a built-in, a plugin's or one of ``--materials FILE``) with any custom constants
    applied."""
    extra = list(plugin_materials())
    if getattr(args, "materials", None):
        extra += materials_from_obj({"materials": read_materials_file(args.materials)}, args.materials)
    m = get_material(args.material, extra)
    changes = {}
    if args.young_gpa is not None:
        changes["young"] = args.young_gpa * GPA
    if args.poisson is not None:
        changes["poisson"] = args.poisson
    if args.density is not None:
        changes["density"] = args.density
    if args.yield_mpa is not None:
        changes["yield_stress"] = args.yield_mpa * MPA
    if args.hardening_gpa is not None:
        changes["hardening_modulus"] = args.hardening_gpa * GPA
    return replace(m, name=f"{m.name}-custom", role="custom", **changes) if changes else m


def run(args: argparse.Namespace) -> int:
    """Solve and print; exit status 1 if the solve did not converge."""
    problem = StaticsProblem(
        material_from_args(args),
        args.length_mm,
        args.diameter_mm,
        args.elements,
        args.clamp_mm,
        args.tip_force,
        args.tip_moment,
        args.load_steps,
        args.gravity,
    )
    backend = get_registry().create_from("backends", args.backend, slot="backend")
    if not backend.capabilities.statics:
        raise CapabilityError(f"backend {args.backend!r} lacks the statics capability")
    res = backend.statics(problem)
    out = {
        "backend": args.backend,
        "material": problem.material.name,
        "free_length_mm": problem.free_length_mm,
        **res.as_dict(),
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            if isinstance(v, list):
                v = "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
            print(f"{k:<22}{v}")
    return 0 if res.converged else 1
