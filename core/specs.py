"""The one text syntax of settings on the command line: ``--set`` values and ``NAME[:k=v,...]`` specs.

A value is a TOML literal (``3``, ``1.5e-4``, ``true``, ``[8, 8]``, ``"text"``), or a JSON value where
TOML has none (an object ``{"a": 1}``, ``null``), else the text itself as a string. Every command that
takes a value (``--set`` of a configuration or of a network config, ``bench --option``, the options of
a paired variant, a diagnosed world model or a selector) reads it with :func:`parse_value`; every
component spec (``gru:checkpoint="w.safetensors",threads=2``) with :func:`parse_component`.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable
from typing import Any

from rodforesight.core.errors import UserError


def parse_value(text: str) -> Any:
    """A value as a TOML literal, else as JSON, else the text as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_assignments(pairs: Iterable[str], where: str) -> dict[str, Any]:
    """``{key: value}`` of ``KEY=VALUE`` texts (values by :func:`parse_value`); ``where`` names the option
    in the error for a text without ``=``."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise UserError(f"{where} {pair!r} must look like key=value")
        out[key.strip()] = parse_value(value.strip())
    return out


def split_top_level(text: str, sep: str = ",") -> list[str]:
    """``text`` split at each ``sep`` outside brackets, braces and quotes, so that a list or table value
    (``checkpoints=["a", "b"]``) stays one piece."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth = max(depth - 1, 0)
        elif ch == sep and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_options(text: str, where: str) -> dict[str, Any]:
    """The options of ``k=v,k=v`` (empty text: none); a value may be a list or table with commas inside."""
    return parse_assignments(filter(None, (p.strip() for p in split_top_level(text))), f"{where}: option")


def parse_component(spec: str, where: str, default: str | None = None) -> dict[str, Any]:
    """``{"type", "options"}`` of ``NAME[:k=v,...]``; an empty name is ``default``, or an error naming
    ``where`` without one."""
    name, _, options = spec.partition(":")
    if not name.strip():
        if default is None:
            raise UserError(f"{where} names no component; expected NAME[:k=v,...]")
        name = default
    return {"type": name.strip(), "options": parse_options(options, where)}
