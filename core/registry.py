"""The plugin registry: entry-point discovery, lazy loading and lookup by kind and name.

Modelled on pytest's plugin manager. Each kind has its own entry-point group; a broken plugin is
reported with a warning naming its distribution and skipped. Setting
``RODFORESIGHT_DISABLE_PLUGIN_AUTOLOAD=1`` loads only the entry points of the ``rodforesight``
distribution itself (the built-ins).
"""

from __future__ import annotations

import importlib
import os
import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

import pluggy

from . import hookspecs
from .hookspecs import PROJECT, PluginSpec

KINDS: dict[str, tuple[str, str]] = {
    "backends": ("rodforesight.backends", "rodforesight_backends"),
    "policies": ("rodforesight.policies", "rodforesight_policies"),
    "world_models": ("rodforesight.world_models", "rodforesight_world_models"),
    "perception": ("rodforesight.perception", "rodforesight_perception"),
}
DISABLE_ENV = "RODFORESIGHT_DISABLE_PLUGIN_AUTOLOAD"
BUILTIN_DIST = "rodforesight"


class PluginWarning(UserWarning):
    """A plugin could not be loaded; the rest keep working."""


class PluginError(LookupError):
    """An unknown name, or a selected plugin that fails to import."""


@dataclass(frozen=True)
class PluginEntry:
    """A registered implementation and where it came from."""

    kind: str
    name: str
    target: str
    distribution: str
    summary: str


class Registry:
    """All registered backends, policies, world models and perception parts."""

    def __init__(self, autoload: bool | None = None) -> None:
        self.pm = pluggy.PluginManager(PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self._dist: dict[str, str] = {}
        self._cache: dict[tuple[str, str], Any] = {}
        if autoload is None:
            autoload = os.environ.get(DISABLE_ENV, "").strip() not in ("1", "true", "yes")
        self._load_entry_points(third_party=autoload)

    def _load_entry_points(self, third_party: bool) -> None:
        for kind, (group, _) in KINDS.items():
            for ep in entry_points(group=group):
                dist = ep.dist.name if ep.dist is not None else "<unknown>"
                if not third_party and dist != BUILTIN_DIST:
                    continue
                plugin_name = f"{dist}:{group}:{ep.name}"
                if self.pm.has_plugin(plugin_name):
                    continue
                try:
                    module = ep.load()
                    self.register(module, plugin_name, dist)
                except Exception as exc:  # a broken plugin must not take the rest down
                    warnings.warn(
                        f"plugin {ep.name!r} ({kind}) from distribution {dist!r} failed to load "
                        f"and is skipped: {type(exc).__name__}: {exc}",
                        PluginWarning,
                        stacklevel=2,
                    )

    def register(self, plugin: Any, name: str, distribution: str = "<runtime>") -> None:
        """Register a plugin object (module or instance with hook implementations)."""
        if not self.pm.is_registered(plugin):
            self.pm.register(plugin, name=name)
        self._dist[name] = distribution

    def entries(self, kind: str) -> list[PluginEntry]:
        """Every implementation of a kind, in registration order, without importing any of them."""
        if kind not in KINDS:
            raise PluginError(f"kind={kind!r} is unknown; allowed: {', '.join(KINDS)}")
        hook = getattr(self.pm.hook, KINDS[kind][1])
        out: list[PluginEntry] = []
        for impl in reversed(hook.get_hookimpls()):
            dist = self._dist.get(impl.plugin_name, "<runtime>")
            try:
                specs = impl.function() or []
            except Exception as exc:
                warnings.warn(f"plugin {impl.plugin_name!r} from {dist!r} failed in its {kind} hook: {exc}",
                              PluginWarning, stacklevel=2)
                continue
            for spec in specs:
                if not isinstance(spec, PluginSpec):
                    warnings.warn(f"plugin {impl.plugin_name!r} returned {spec!r}, not a PluginSpec",
                                  PluginWarning, stacklevel=2)
                    continue
                out.append(PluginEntry(kind, spec.name, spec.target, dist, spec.summary))
        return out

    def names(self, kind: str) -> list[str]:
        """Registered names of a kind."""
        return [e.name for e in self.entries(kind)]

    def entry(self, kind: str, name: str) -> PluginEntry:
        """The entry for a name; the last registration of a name wins (plugins may override)."""
        found = [e for e in self.entries(kind) if e.name == name]
        if not found:
            allowed = ", ".join(self.names(kind)) or "none registered"
            raise PluginError(f"{kind[:-1] if kind.endswith('s') else kind} {name!r} is not registered; "
                              f"allowed: {allowed}")
        return found[-1]

    def load(self, kind: str, name: str) -> Any:
        """Import and return the implementation object (a class or factory)."""
        key = (kind, name)
        if key not in self._cache:
            e = self.entry(kind, name)
            module_name, _, attr = e.target.partition(":")
            try:
                obj = importlib.import_module(module_name)
                for part in attr.split("."):
                    obj = getattr(obj, part)
            except Exception as exc:
                raise PluginError(
                    f"{kind} {name!r} from distribution {e.distribution!r} ({e.target}) failed to import: "
                    f"{type(exc).__name__}: {exc}"
                ) from exc
            self._cache[key] = obj
        return self._cache[key]

    def create(self, kind: str, name: str, *args: Any, **kwargs: Any) -> Any:
        """Load a factory and call it."""
        return self.load(kind, name)(*args, **kwargs)


_REGISTRY: Registry | None = None


def get_registry(refresh: bool = False) -> Registry:
    """The process-wide registry, built on first use."""
    global _REGISTRY
    if _REGISTRY is None or refresh:
        _REGISTRY = Registry()
    return _REGISTRY
