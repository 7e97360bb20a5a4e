"""Options dataclasses of the built-in policies and world models whose implementation modules define none.

The expert's options are :class:`rodforesight.policies.expert.ExpertConfig`; the references' are in
``policies/references/configuration.py``. ``plugin.py`` names each one in its PluginSpec.
"""

from __future__ import annotations

from dataclasses import dataclass

from rodforesight.core.errors import UserError


@dataclass(frozen=True)
class ServoOptions:
    """The Stage 1 ``servo`` takes no options: its gains and budget are ``task.stage1``."""


@dataclass(frozen=True)
class StaticWorldModelOptions:
    """The ``static`` reference world model takes no options."""


@dataclass(frozen=True)
class RigidLeverOptions:
    """``rigid-lever``: the gripper-to-tip lever (mm) until a reset supplies the case's own."""

    lever_mm: float = 75.0

    def __post_init__(self) -> None:
        if not (isinstance(self.lever_mm, int | float) and 0 < self.lever_mm < 1e4):
            raise UserError(f"rigid-lever.lever_mm={self.lever_mm!r} must lie in (0, 1e4) mm")
