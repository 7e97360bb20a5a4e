"""Templates of a backend plugin: a physics backend that wraps a registered one (the place to start)."""

from __future__ import annotations

from .common import distribution, plugin_module

PLUGIN = plugin_module("backend", "backends", "backend", "Backend", "backend",
                       "a backend over a registered one (option base): replace its methods with your physics")

OPTIONS = '''"""The options a run configuration may set under ``backend.options``."""

from dataclasses import dataclass

from rodforesight.sdk import UserError


@dataclass(frozen=True)
class {{Prefix}}Options:
    """``base``: the registered backend whose physics this one runs until you replace it."""

    base: str = "cosserat"

    def __post_init__(self) -> None:
        if not self.base or self.base == "{{name}}":
            raise UserError(f"base={self.base!r} must name another registered backend")
'''

BACKEND = '''"""The backend: every call goes to the ``base`` backend; replace the methods with your own physics."""

from rodforesight.sdk import RodBackend, TaskSpec, create


class {{Prefix}}Backend(RodBackend):
    """A :class:`RodBackend` that runs the ``base`` backend's physics under its own name."""

    name = "{{name}}"

    def __init__(self, task: TaskSpec | None = None, *, base: str = "cosserat") -> None:
        super().__init__(task)
        self.base = create("backends", base, task=self.task)
        self.capabilities = self.base.capabilities

    def reset(self, case):
        """The base backend's straight, unstrained state at the case's initial configuration."""
        return self.base.reset(case)

    def step(self, state, action, dt=0.05):
        """One control interval of the base backend's physics."""
        return self.base.step(state, action, dt)

    def geometry(self, state):
        """The base backend's distal geometry and centreline."""
        return self.base.geometry(state)

    def statics(self, problem):
        """The base backend's static equilibrium (when it has the capability)."""
        return self.base.statics(problem)

    def describe(self):
        """This backend's name beside the base backend's description."""
        return {"name": self.name, "base": self.base.describe()}
'''

TESTS = '''"""The plugin's own tests: registration and the full backend contract."""

from {{package}}.backend import {{Prefix}}Backend

from rodforesight.sdk import TaskSpec, get_registry
from rodforesight.testing import check_backend


def test_registered_through_its_entry_point():
    assert get_registry().entry("backends", "{{name}}").distribution == "{{dist}}"


def test_the_backend_contract_holds():
    check_backend(lambda: {{Prefix}}Backend(TaskSpec()))
'''

USAGE = '''Run the main job on it:

```bash
rodforesight run --backend {{name}} --case id-003
```'''

FILES = {**distribution("backend", "backends", USAGE), "{{package}}/plugin.py": PLUGIN,
         "{{package}}/options.py": OPTIONS, "{{package}}/backend.py": BACKEND, "tests/test_{{package}}.py": TESTS}
