"""Templates of a selector plugin: a Stage 2 chunk selector with options."""

from __future__ import annotations

from .common import distribution, plugin_module

PLUGIN = plugin_module("selector", "selectors", "selector", "Selector", "selector",
                       "smallest predicted radial error plus weight x tilt after the executed prefix")

OPTIONS = '''"""The options a run configuration may set under ``selector.options``."""

from dataclasses import dataclass

from rodforesight.sdk import UserError


@dataclass(frozen=True)
class {{Prefix}}Options:
    """``tilt_weight``: millimetres of radial error one degree of tilt counts as."""

    tilt_weight: float = 1.0

    def __post_init__(self) -> None:
        if not self.tilt_weight >= 0:
            raise UserError(f"tilt_weight={self.tilt_weight!r} must be >= 0")
'''

SELECTOR = '''"""The selector: radial error plus weighted tilt of the geometry predicted after the executed prefix."""

import numpy as np


class {{Prefix}}Selector:
    """Picks the chunk whose predicted ``radial + tilt_weight * tilt`` is smallest (ties: lowest index)."""

    uses_members = False  # the member-mean prediction is enough

    def __init__(self, tilt_weight: float = 1.0) -> None:
        self.tilt_weight = float(tilt_weight)

    def select(self, predicted, chunks, execute):
        """Index of the chunk to execute from ``predicted`` ``[k, H + 1, 5]`` (g = x, z, d, θx, θz)."""
        g = np.asarray(predicted, dtype=float)[:, execute]
        score = np.hypot(g[:, 0], g[:, 1]) + self.tilt_weight * np.hypot(g[:, 3], g[:, 4])
        return int(np.argmin(score))
'''

TESTS = '''"""The plugin's own tests: registration, options, the choice it makes."""

import numpy as np
import pytest

from rodforesight.sdk import ChunkSelector, Component, get_registry


def test_registered_and_built_with_checked_options():
    reg = get_registry()
    assert reg.entry("selectors", "{{name}}").distribution == "{{dist}}"
    selector = reg.create_from("selectors", Component("{{name}}", {"tilt_weight": 2.0}), slot="selector")
    assert isinstance(selector, ChunkSelector)
    with pytest.raises(Exception, match="tilt_weight"):
        reg.validate("selectors", Component("{{name}}", {"tilt_weight": -1.0}), "selector", "selector")


def test_picks_the_smallest_weighted_error_after_the_prefix():
    selector = get_registry().create_from("selectors", "{{name}}", slot="selector")
    predicted = np.zeros((3, 17, 5))
    predicted[:, 4] = [[1.0, 0, 0, 0, 0], [0.2, 0, 0, 0.5, 0], [0, 0.1, 0, 0, 0]]
    predicted[2, 5:] = 9.0  # what happens after the prefix does not count
    assert selector.select(predicted, np.zeros((3, 16, 6)), 4) == 2
'''

USAGE = '''Use it in a paired run beside the paper's rule:

```bash
rodforesight paired --limit 2 --variant diffusion+gru@paper \\
    --variant 'diffusion+gru@{{name}}:tilt_weight=2.0' --out paired
```'''

FILES = {**distribution("selector", "selectors", USAGE), "{{package}}/plugin.py": PLUGIN,
         "{{package}}/options.py": OPTIONS, "{{package}}/selector.py": SELECTOR, "tests/test_{{package}}.py": TESTS}
