"""Plugin options: the options dataclasses of the perception parts that have no settings of their own, and
a helper that builds a config dataclass, naming unknown options and the allowed ones.

The other parts' options classes live beside them (``segment.NoisyConfig``, ``estimate.EstimatorConfig``);
``plugin.py`` names each one in its PluginSpec, so a run configuration is validated before anything runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from rodforesight.core.errors import UserError


def build_options(cls: type, owner: str, options: dict[str, Any]) -> Any:
    """``cls(**options)``; an unknown option is a ValueError listing what is allowed."""
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise UserError(f"{owner}: option {unknown[0]!r} is unknown; allowed: {', '.join(allowed)}")
    return cls(**options)


@dataclass(frozen=True)
class OracleOptions:
    """The ``oracle`` segmenter takes no options (exact labels)."""


@dataclass(frozen=True)
class RayCastOptions:
    """The ``raycast`` renderer takes no options: its resolution is ``perception.resolution``."""
