"""Argument helpers shared by subcommands: config options and case selection."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cases import InsertionCase, find_case, load_cases
from ..config import RunConfig, load_config

CASES_DIR = Path(__file__).resolve().parents[1] / "data" / "cases"


def add_config_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE``, ``--set key=value`` (repeatable), ``--backend NAME``, ``--seed N``."""
    p.add_argument("--config", help="TOML file merged over the defaults")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set task.rod.elements=40 (repeatable)")
    p.add_argument("--backend", help="physics backend by registered name (sets backend.type)")
    p.add_argument("--seed", type=int, help="run seed (sets seed)")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """Resolve the run config from the common arguments."""
    overrides = list(getattr(args, "overrides", []) or [])
    if getattr(args, "seed", None) is not None:
        overrides.append(f"seed={args.seed}")
    return load_config(getattr(args, "config", None), overrides, getattr(args, "backend", None))


def cases_dir() -> Path:
    """Where the committed case files live (package data; ``cases/`` in the repository links here)."""
    return CASES_DIR


def add_case_args(p: argparse.ArgumentParser, default_set: str = "in_distribution") -> None:
    """``--cases FILE`` (any file of the case schema) and ``--case ID``."""
    p.add_argument("--cases", help=f"case file (default: the committed {default_set}.json)")
    p.add_argument("--case", help="run only the case with this id")
    p.set_defaults(default_case_set=default_set)


def cases_from_args(args: argparse.Namespace) -> list[InsertionCase]:
    """Cases named by ``--cases``/``--case``."""
    path = args.cases or (cases_dir() / f"{args.default_case_set}.json")
    cases = load_cases(path)
    if getattr(args, "case", None):
        cases = [find_case(cases, args.case)]
    return cases
