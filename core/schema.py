"""The option-schema builder: nested plain data to validated dataclasses, with errors naming the field.

Every configuration table and every plugin's options go through :func:`build`; a pluggable part is a
:class:`Component`. This module knows no configuration, so the registry and the configuration both use it.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from rodforesight.core.errors import UserError


class ConfigError(UserError):
    """An invalid configuration value; the message names the field."""


@dataclass
class Component:
    """A pluggable part: ``type`` picks the registered implementation, ``options`` configure it."""

    type: str
    options: dict[str, Any] = field(default_factory=dict)


def _check_type(value: Any, hint: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _check_type(value, a, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{path}={value!r} is invalid")
    if dataclasses.is_dataclass(hint):
        return build(hint, value, path)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}={value!r} must be a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check_type(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{path}={value!r} must have {len(args)} entries")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_check_type(v, a, f"{path}[{i}]") for i, (v, a) in pairs)
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}={value!r} must be a table")
        return dict(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}={value!r} must be a number")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}={value!r} must be an integer")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}={value!r} must be true or false")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}={value!r} must be a string")
        return value
    return value


def build(cls: type, data: Any, path: str = "") -> Any:
    """Build dataclass ``cls`` from nested plain data, checking keys and types at every level."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'} must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = set(data) - set(fields)
    if unknown:
        name = sorted(unknown)[0]
        allowed = ", ".join(fields) or "none (it takes no options)"
        raise ConfigError(f"unknown field {_join(path, name)!r}; allowed: {allowed}")
    kwargs = {k: _check_type(v, hints[k], _join(path, k)) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(_locate(path, str(exc), fields)) from None


def _locate(path: str, message: str, fields: dict[str, Any]) -> str:
    """A dataclass's own error with the config path: ``xz_mm=-1 ...`` -> ``cases.in_distribution.xz_mm=-1 ...``."""
    head = re.match(r"^([A-Za-z_][\w.]*)(?=[=\[])", message)
    if head and path:
        name = head.group(1)
        last = path.rsplit(".", 1)[-1]
        if name.split(".")[0] in fields:
            return f"{path}.{message}"
        if name.startswith(last + ".") and name.split(".")[1] in fields:
            return f"{path}{message[len(last):]}"
    return f"{path or 'config'}: {message}"


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key
