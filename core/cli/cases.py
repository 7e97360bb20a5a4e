"""``rodforesight cases``: generate, list and validate case files."""

from __future__ import annotations

import argparse
import json
from collections import Counter

from rodforesight.core.cases import dump_cases, generate_all
from rodforesight.core.cli.arguments import add_config_args, cases_dir, checked_cases, config_from_args, out_dir


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand and its actions."""
    p = sub.add_parser("cases", help="generate, list or validate case files")
    s = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    g = s.add_parser("generate", help="write every fixed case set (deterministic from cases.seed)")
    add_config_args(g, seed_key="cases.seed", seed_help="seed the case sets are drawn from")
    g.add_argument("--out", help="output folder (default: the committed case folder)")
    g.add_argument("--check", action="store_true", help="only check the committed files are byte-identical")
    g.set_defaults(func=generate)
    ls = s.add_parser("list", help="list the cases of a file")
    ls.add_argument("file", nargs="?", help="case file (default: the committed in_distribution.json)")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=list_cases)
    v = s.add_parser("validate", help="validate case files against the schema")
    v.add_argument("files", nargs="+")
    v.set_defaults(func=validate)


def generate(args: argparse.Namespace) -> int:
    """Regenerate the sets; with --check, report any committed file that differs."""
    cfg = config_from_args(args)
    out = out_dir(args.out) if args.out else cases_dir()
    bad = 0
    for stem, cases in generate_all(cfg.cases).items():
        text = dump_cases(cases, {"set": stem, "generator_seed": cfg.cases.seed, "count": len(cases)})
        path = out / f"{stem}.json"
        if args.check:
            same = path.exists() and path.read_text() == text
            bad += not same
            print(f"{'ok' if same else 'DIFFERS'}  {path} ({len(cases)} cases)")
        else:
            path.write_text(text)
            print(f"wrote {path} ({len(cases)} cases)")
    return 1 if bad else 0


def list_cases(args: argparse.Namespace) -> int:
    """One line per case, then the material counts."""
    cases = checked_cases(args.file or cases_dir() / "in_distribution.json", allow_empty=True)
    if args.json:
        print(json.dumps([c.to_dict() for c in cases], indent=1))
        return 0
    print(f"{'id':<16}{'material':<14}{'d_mm':>5}{'grasp':>6}  {'hole offset mm':<22}initial x z d θx θz")
    for c in cases:
        off = ",".join(f"{v:.1f}" for v in c.hole_offset_mm)
        init = " ".join(f"{v:7.2f}" for v in c.initial)
        print(f"{c.id:<16}{c.material:<14}{c.diameter_mm:>5.1f}{c.grasp:>6}  {off:<22}{init}")
    counts = ", ".join(f"{m} {n}" for m, n in sorted(Counter(c.material for c in cases).items()))
    print(f"{len(cases)} cases: {counts}")
    return 0


def validate(args: argparse.Namespace) -> int:
    """Load each file; the first error names the file, the case and the field."""
    for f in args.files:
        cases = checked_cases(f)
        print(f"ok  {f}: {len(cases)} cases")
    return 0
