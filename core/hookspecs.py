"""Hook specifications: how a plugin tells RodForesight what it provides.

A plugin is any module, found through an entry point of one of the groups ``rodforesight.backends``,
``rodforesight.policies``, ``rodforesight.world_models``, ``rodforesight.perception``, ``rodforesight.selectors``,
``rodforesight.materials`` or ``rodforesight.commands``, that implements one or more of these hooks.
Component hooks return :class:`PluginSpec` lists naming an import target (and, beside it, the
options dataclass), so the heavy implementation is imported only when a configuration selects it
and the options class only when a configuration is validated. Built-ins register through exactly
these hooks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pluggy

from rodforesight.core.errors import UserError

PROJECT = "rodforesight"
#: The plugin API this RodForesight provides (``MAJOR.MINOR``): :mod:`rodforesight.sdk`, these hooks and
#: ``rodforesight.testing``. A plugin built for ``M.m`` works with any ``M.n`` where ``n >= m``.
API_VERSION = "1.2"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

#: Roles a component may declare; a config slot accepts only a plugin of its role. ``wrapper`` marks a
#: part RodForesight builds around another one (e.g. a sensing profile around the segmenter), which no
#: slot accepts directly.
ROLES = ("backend", "stage1", "stage2", "world_model", "renderer", "segmenter", "estimator", "selector",
         "wrapper")


@dataclass(frozen=True)
class PluginSpec:
    """One registered implementation.

    ``name`` is what a configuration's ``type`` names; ``target`` is the lazily imported
    ``module:attribute`` factory; ``options`` (optional) is the ``module:attribute`` of the options
    dataclass whose fields are the keys a configuration may set under ``<slot>.options`` (checked by
    name, type and the class's own ``__post_init__`` before anything runs); ``role`` (a string or a
    tuple of them, see :data:`ROLES`) says which configuration slots accept the plugin, e.g.
    ``"stage2"`` or ``("stage1", "stage2")``; ``None`` accepts any slot of its kind. ``api`` is the
    plugin API version (``MAJOR.MINOR``) the plugin is written against; an incompatible one is refused
    when the plugin is listed or loaded (see :func:`api_problem`).
    """

    name: str
    target: str
    summary: str = ""
    options: str | None = None
    role: str | tuple[str, ...] | None = None
    api: str | None = None

    def __post_init__(self) -> None:
        if not self.name or ":" not in self.target:
            raise UserError(f"PluginSpec needs a name and a 'module:attribute' target, got {self!r}")
        if ":" in self.name:
            raise UserError(f"PluginSpec name {self.name!r} must not contain ':' (it qualifies a distribution)")
        if self.options is not None and ":" not in self.options:
            raise UserError(f"PluginSpec {self.name!r}: options={self.options!r} must be 'module:attribute'")
        bad = [r for r in self.roles if r not in ROLES]
        if bad:
            raise UserError(f"PluginSpec {self.name!r}: role {bad[0]!r} is unknown; allowed: {', '.join(ROLES)}")
        if self.api is not None and _version(self.api) is None:
            raise UserError(f"PluginSpec {self.name!r}: api={self.api!r} must be 'MAJOR.MINOR', e.g. {API_VERSION!r}")

    @property
    def roles(self) -> tuple[str, ...]:
        """The declared roles as a tuple (empty: any slot of its kind)."""
        if self.role is None:
            return ()
        return (self.role,) if isinstance(self.role, str) else tuple(self.role)


def _version(text: str) -> tuple[int, int] | None:
    """``"1.2"`` -> ``(1, 2)``; None for anything else."""
    major, dot, minor = str(text).partition(".")
    return (int(major), int(minor)) if dot and major.isdigit() and minor.isdigit() else None


def api_problem(required: str | None, provided: str = API_VERSION) -> str | None:
    """Why a plugin that needs API ``required`` cannot run on API ``provided`` (None: it can, or it declares none).

    Compatible: the same major version and a minor version at least the one required."""
    if required is None:
        return None
    need, have = _version(required), _version(provided)
    if need is None or have is None:
        return f"its plugin API {required!r} is not 'MAJOR.MINOR'"
    if need[0] != have[0] or need[1] > have[1]:
        return f"it needs plugin API {required}; this RodForesight provides {provided}"
    return None


@hookspec
def rodforesight_backends() -> list[PluginSpec]:
    """Return the rod physics backends (:class:`~rodforesight.core.backend.RodBackend` factories)."""


@hookspec
def rodforesight_policies() -> list[PluginSpec]:
    """Return the decision makers: Stage 1 controllers and Stage 2 action-chunk policies."""


@hookspec
def rodforesight_world_models() -> list[PluginSpec]:
    """Return action-conditioned world models that predict geometry for candidate chunks."""


@hookspec
def rodforesight_perception() -> list[PluginSpec]:
    """Return perception parts: renderers, segmenters and geometry estimators."""


@hookspec
def rodforesight_selectors() -> list[PluginSpec]:
    """Return Stage 2 chunk selectors (:class:`~rodforesight.core.policy.ChunkSelector` factories)."""


@hookspec
def rodforesight_materials() -> list[Any]:
    """Return rod materials (:class:`~rodforesight.core.materials.Material` objects) a case may name.

    A material whose name is built in is ignored with a warning (the built-in wins).
    """


@hookspec
def rodforesight_commands() -> list[Any]:
    """Return CLI subcommands: objects with ``register(subparsers)``, added after the built-in commands.

    ``register`` adds a parser with ``subparsers.add_parser(name, ...)`` and sets ``func`` (called with
    the parsed arguments; its return value is the exit status), as the built-in command modules do.
    """
