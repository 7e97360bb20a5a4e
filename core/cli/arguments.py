"""Argument helpers shared by subcommands: config options, case selection and the input validators.

Every numeric flag is parsed by a range-checking type (:func:`positive_int`, :func:`nonneg_int`,
:func:`positive_float`, :func:`finite_float`, ...) so a bad value is an argparse error (exit status 2, one
line); every file argument goes through :mod:`rodforesight.core.files` before it is parsed, and every
output folder through :func:`out_dir`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Collection
from pathlib import Path

from rodforesight.core.cases import InsertionCase, cases_from_obj, find_case
from rodforesight.core.config import RunConfig, load_config, plugin_materials
from rodforesight.core.errors import UserError
from rodforesight.core.files import check_file, check_out_dir, load_json_checked, read_text_checked
from rodforesight.core.materials import material_table
from rodforesight.core.task import TaskSpec

CASES_DIR = Path(__file__).resolve().parents[1] / "resources" / "cases"


def _number(kind: type, text: str) -> int | float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (counts: workers, limits, repeats, sizes)."""
    value = _number(int, text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be an integer >= 1")
    return value


def nonneg_int(text: str) -> int:
    """argparse type: an integer >= 0 (seeds)."""
    value = _number(int, text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be an integer >= 0")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (lengths, diameters, moduli, densities)."""
    value = _number(float, text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} must be a number > 0")
    return value


def nonneg_float(text: str) -> float:
    """argparse type: a finite number >= 0 (offsets, tilts)."""
    value = _number(float, text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be a number >= 0")
    return value


def finite_float(text: str) -> float:
    """argparse type: any finite number."""
    return _number(float, text)


def float_in(lo: float, hi: float, open_hi: bool = False):
    """argparse type factory: a finite number in ``[lo, hi]`` (or ``[lo, hi)`` with ``open_hi``)."""

    def parse(text: str) -> float:
        value = _number(float, text)
        if value < lo or value > hi or (open_hi and value == hi):
            raise argparse.ArgumentTypeError(f"{value} must be in [{lo}, {hi}{')' if open_hi else ']'}")
        return value

    parse.__name__ = f"number in [{lo}, {hi}]"
    return parse


def existing_file(text: str) -> str:
    """argparse type: a path that exists, is a regular file, readable and within the size limit."""
    try:
        check_file(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def out_dir(path: str | Path, what: str = "--out") -> Path:
    """An output folder, created if needed; a file, or a folder that cannot be written, is an error."""
    return check_out_dir(path, what)


def check_config_file(path: str | None) -> None:
    """``--config FILE`` must be a readable UTF-8 file within the limits (before TOML parsing)."""
    if path is not None:
        read_text_checked(path, "config file")


def add_config_args(p: argparse.ArgumentParser, seed_key: str = "seed", seed_help: str = "run seed") -> None:
    """``--config FILE``, ``--set key=value`` (repeatable), ``--backend NAME``, ``--seed N``; ``--seed`` sets
    ``seed_key`` (``cases.seed`` where the command draws case sets)."""
    p.add_argument("--config", help="TOML file merged over the defaults")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set task.rod.elements=40 (repeatable)")
    p.add_argument("--backend", help="physics backend by registered name (sets backend.type)")
    p.add_argument("--materials", metavar="FILE",
                   help="TOML or JSON file of further rod materials a case may name (sets materials_file)")
    p.add_argument("--seed", type=nonneg_int, help=f"{seed_help} (sets {seed_key})")
    p.set_defaults(seed_key=seed_key)


def add_controller_args(p: argparse.ArgumentParser) -> None:
    """``--stage2 NAME`` and ``--world-model NAME|none`` over the configured controller (by default the
    shipped system: the diffusion policy with the rigid-lever world model)."""
    p.add_argument("--stage2", help="Stage 2 policy by registered name (default: the configured one, diffusion); "
                                    "e.g. --stage2 expert for the privileged expert")
    p.add_argument("--world-model", help="world model by registered name, or none (default: the configured one, "
                                         "rigid-lever, with the configured policy; none with another --stage2)")


def controller_overrides(args: argparse.Namespace, configured: RunConfig) -> list[str]:
    """``--set`` assignments for ``--stage2`` / ``--world-model``: a world model is trained for one policy,
    so naming another policy without ``--world-model`` runs it without one."""
    stage2, world_model = getattr(args, "stage2", None), getattr(args, "world_model", None)
    out = []
    if stage2:
        out.append(f'stage2.type="{stage2}"')
        if not world_model and stage2 != configured.stage2.type:
            world_model = "none"
    if world_model:
        out.append(f'world_model.type="{world_model}"')
    return out


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """Resolve the run config from the common arguments and validate its plugins (names, roles, options)."""
    check_config_file(getattr(args, "config", None))
    overrides = list(getattr(args, "overrides", []) or []) + executor_overrides(args)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"{getattr(args, 'seed_key', 'seed')}={args.seed}")
    if getattr(args, "stage2", None) or getattr(args, "world_model", None):
        configured = load_config(getattr(args, "config", None), overrides, getattr(args, "backend", None),
                                 getattr(args, "materials", None))
        overrides += controller_overrides(args, configured)
    cfg = load_config(getattr(args, "config", None), overrides, getattr(args, "backend", None),
                      getattr(args, "materials", None))
    # every configured plugin (name, role, options) is checked here, before any command does work
    from rodforesight.core.config import validate_components
    from rodforesight.core.registry import get_registry

    validate_components(cfg, get_registry())
    return cfg


def cases_dir() -> Path:
    """Where the committed case files live (package data; ``cases/`` in the repository links here)."""
    return CASES_DIR


def add_case_args(p: argparse.ArgumentParser, default_set: str = "in_distribution") -> None:
    """``--cases FILE`` (any file of the case schema) and ``--case ID``."""
    p.add_argument("--cases", help=f"case file (default: the committed {default_set}.json)")
    p.add_argument("--case", help="run only the case with this id")
    p.set_defaults(default_case_set=default_set)


def cases_from_args(args: argparse.Namespace, materials: Collection[str]) -> list[InsertionCase]:
    """Cases named by ``--cases``/``--case``, validated against the material keys ``materials`` (the run
    configuration's: ``cfg.task.material_names()``)."""
    path = args.cases or (cases_dir() / f"{args.default_case_set}.json")
    cases = checked_cases(path, materials)
    if getattr(args, "case", None):
        cases = [find_case(cases, args.case)]
    return cases


def checked_cases(path: str | Path, materials: Collection[str] | None = None,
                  allow_empty: bool = False) -> list[InsertionCase]:
    """The cases of a case file once the file passes the checks (exists, a file, readable, UTF-8, size,
    nesting), validated against the material keys ``materials`` (default: the built-ins and the plugins');
    an empty case set is refused unless ``allow_empty``."""
    names = materials if materials is not None else tuple(material_table(plugin_materials()))
    cases = cases_from_obj(load_json_checked(path, "case file"), source=str(path), materials=names)
    if not cases and not allow_empty:
        raise UserError(f"case file {str(path)!r} holds no cases")
    return cases


def add_executor_args(p: argparse.ArgumentParser) -> None:
    """``--executor serial|process|ray``, ``--workers N``, ``--ray-address ADDR``."""
    p.add_argument("--executor", choices=("serial", "process", "ray"), help="where jobs run (executor.type)")
    p.add_argument("--workers", type=positive_int, help="parallel workers (executor.workers)")
    p.add_argument("--ray-address", help="connect to this Ray cluster instead of starting a local one")


def executor_overrides(args: argparse.Namespace) -> list[str]:
    """``--set`` assignments for the executor flags that were given."""
    out = []
    if getattr(args, "executor", None):
        out.append(f'executor.type="{args.executor}"')
    if getattr(args, "workers", None) is not None:
        out.append(f"executor.workers={args.workers}")
    if getattr(args, "ray_address", None):
        out.append(f'executor.ray_address="{args.ray_address}"')
    return out


def robot_tasks(text: str, flag: str, task: TaskSpec | None = None) -> dict[str, TaskSpec]:
    """``task`` (default: the default task) under each comma-separated ``task.robot.mode`` of ``text``, in
    order; a ValueError naming ``flag`` for an empty list or an unknown mode."""
    from dataclasses import replace

    from rodforesight.core.task import ROBOT_MODES

    base = task or TaskSpec()
    modes = [m.strip() for m in text.split(",") if m.strip()]
    if not modes:
        raise UserError(f"{flag} must name at least one robot mode; allowed: {', '.join(ROBOT_MODES)}")
    for m in modes:
        if m not in ROBOT_MODES:
            raise UserError(f"{flag}: {m!r} is not a robot mode; allowed: {', '.join(ROBOT_MODES)}")
    return {m: replace(base, robot=replace(base.robot, mode=m)) for m in modes}
