"""Plugin options: build a config dataclass, naming unknown options and the allowed ones."""

from __future__ import annotations

import dataclasses
from typing import Any


def build_options(cls: type, owner: str, options: dict[str, Any]) -> Any:
    """``cls(**options)``; an unknown option is a ValueError listing what is allowed."""
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"{owner}: option {unknown[0]!r} is unknown; allowed: {', '.join(allowed)}")
    return cls(**options)
