"""The ``rodforesight`` command line.

Each subcommand lives in its own module of :mod:`rodforesight.core.cli` and exposes
``register(subparsers)``; modules are discovered, so adding a command touches no shared file. Command
modules only parse arguments, call library functions and print. Plugins add commands through the
``rodforesight_commands`` hook (objects with the same ``register(subparsers)``), after the built-ins: a
plugin command whose name a built-in already has, or whose ``register`` fails, is skipped with a
PluginWarning naming its distribution.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings

from rodforesight.core import cli as commands
from rodforesight.core.errors import UserError
from rodforesight.core.registry import PluginError, PluginWarning, get_registry

NOT_COMMANDS = ("main", "arguments")


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (``rodforesight CMD: error: ...``), exit 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every discovered subcommand."""
    parser = OneLineParser(
        prog="rodforesight",
        description="Vision-guided insertion of slender, bendable rods: simulate, control, train, evaluate.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name in NOT_COMMANDS:
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    add_plugin_commands(sub)
    return parser


def add_plugin_commands(sub: argparse._SubParsersAction, registry: object | None = None) -> list[str]:
    """Add the subcommands of every ``rodforesight_commands`` plugin; the names added."""
    reg = registry or get_registry()
    added: list[str] = []
    for cmd, dist in reg.commands():
        before = dict(sub.choices)
        try:
            cmd.register(sub)
        except Exception as exc:  # a broken plugin command must not take the CLI down
            _restore(sub, before)
            if isinstance(exc, argparse.ArgumentError) and "conflicting subparser" in str(exc):
                why = f"{str(exc).rsplit(':', 1)[-1].strip()!r} is already a command"
            else:
                why = f"{type(exc).__name__}: {exc}"
            warnings.warn(f"a command of plugin distribution {dist!r} is skipped: {why}", PluginWarning,
                          stacklevel=2)
            continue
        replaced = [n for n in before if sub.choices.get(n) is not before[n]]
        if replaced:
            _restore(sub, before)
            warnings.warn(f"a command of plugin distribution {dist!r} is skipped: {replaced[0]!r} is a built-in "
                          f"command", PluginWarning, stacklevel=2)
            continue
        added.extend(n for n in sub.choices if n not in before)
    return added


def _restore(sub: argparse._SubParsersAction, before: dict) -> None:
    """Undo a plugin's partial registration (argparse keeps parsers in ``choices`` and help rows)."""
    for name in [n for n in sub.choices if n not in before]:
        del sub.choices[name]
    sub.choices.update(before)
    names = set(sub.choices)
    sub._choices_actions[:] = [a for a in sub._choices_actions if a.dest in names]


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, dispatch, and turn a :class:`~rodforesight.core.errors.UserError` (or a plugin
    that cannot be loaded) into a one-line message."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (UserError, PluginError) as exc:  # anything else is a bug and keeps its traceback
        print(f"rodforesight {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that vanished, a full disk, a permission denied mid-run
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        print(f"rodforesight {args.command}: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 2
    except RecursionError:
        print(f"rodforesight {args.command}: error: an input nests too deeply", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rodforesight {args.command}: interrupted; completed work is kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
