"""Checks for files given by a user: each problem is one :class:`FileCheckError` line naming the file.

Every file argument (case files, ``--config``, action files, per-case results) goes through
:func:`check_file` before it is parsed: it must exist, be a regular file, be readable and not exceed a
size limit. Text files must be UTF-8 (:func:`read_text_checked`) and JSON must not nest deeper than a
limit (:func:`load_json_checked`; the standard parser would otherwise hit Python's recursion limit).
Output folders go through :func:`check_out_dir` (not a file, creatable, writable).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from rodforesight.core.errors import UserError

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "FileCheckError",
    "check_file",
    "check_out_dir",
    "json_depth",
    "load_json_checked",
    "read_text_checked",
]

MAX_BYTES = 256 * 1024 * 1024  # 256 MiB: far above any case, config or action file
MAX_DEPTH = 64  # JSON nesting: case files nest 3 deep, configs 4


class FileCheckError(UserError):
    """A file argument that cannot be used; the message is one line naming the file."""


def check_file(path: str | os.PathLike, what: str = "file", max_bytes: int = MAX_BYTES) -> Path:
    """``path`` as a :class:`Path` once it exists, is a regular file, is readable and is not too large."""
    p = Path(path)
    if not p.exists():
        raise FileCheckError(f"{what} {str(p)!r} does not exist")
    if p.is_dir():
        raise FileCheckError(f"{what} {str(p)!r} is a directory, not a file")
    if not p.is_file():
        raise FileCheckError(f"{what} {str(p)!r} is not a regular file")
    if not os.access(p, os.R_OK):
        raise FileCheckError(f"{what} {str(p)!r} is not readable (permission denied)")
    size = p.stat().st_size
    if size > max_bytes:
        raise FileCheckError(f"{what} {str(p)!r} is {size} bytes; the limit is {max_bytes}")
    return p


def read_text_checked(path: str | os.PathLike, what: str = "file", max_bytes: int = MAX_BYTES) -> str:
    """The UTF-8 text of a checked file (random bytes give one line naming the file)."""
    p = check_file(path, what, max_bytes)
    try:
        return p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileCheckError(f"{what} {str(p)!r} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise FileCheckError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from None


def json_depth(text: str) -> int:
    """Deepest nesting of ``[``/``{`` in JSON text, ignoring brackets inside strings (linear, no recursion)."""
    depth = best = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth -= 1
    return best


def load_json_checked(path: str | os.PathLike, what: str = "JSON file", max_bytes: int = MAX_BYTES,
                      max_depth: int = MAX_DEPTH) -> Any:
    """Parse a checked JSON file; bad encoding, nesting past ``max_depth`` or bad JSON give one line."""
    text = read_text_checked(path, what, max_bytes)
    depth = json_depth(text)
    if depth > max_depth:
        raise FileCheckError(f"{what} {str(path)!r} nests {depth} deep; the limit is {max_depth}")
    try:
        return json.loads(text)
    except ValueError as exc:
        raise FileCheckError(f"{what} {str(path)!r} is not valid JSON: {exc}") from None


def check_out_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """``path`` as a :class:`Path`, created if needed, once it is a writable folder (not a file)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise FileCheckError(f"{what} {str(p)!r} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileCheckError(f"{what} {str(p)!r} cannot be created: {exc.strerror or exc}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise FileCheckError(f"{what} {str(p)!r} is not writable (permission denied)")
    return p
