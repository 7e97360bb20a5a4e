"""The plugin registry: entry-point discovery, lazy loading, validated creation by kind and name.

Modelled on pytest's plugin manager. Each kind has its own entry-point group; a broken plugin is
reported with a warning naming its distribution and skipped. Setting
``RODFORESIGHT_DISABLE_PLUGIN_AUTOLOAD=1`` loads only the entry points of the ``rodforesight``
distribution itself (the built-ins).

Name clashes: a name registered by more than one distribution is resolved, never silently. If one
of them is the built-in (distribution ``rodforesight``), the built-in wins and a
:class:`PluginWarning` names both distributions; a configuration selects the other explicitly with a
distribution qualifier, ``type = "<distribution>:<name>"``. A clash between two third-party
distributions is an error until the configuration qualifies the name.

Every component is built through :meth:`Registry.create_from`: it resolves the name, checks the
plugin's role against the configuration slot, validates the options against the plugin's options
dataclass (:attr:`PluginSpec.options`) and only then calls the factory.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import re
import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

import pluggy

from . import hookspecs
from .hookspecs import PROJECT, PluginSpec, api_problem
from .schema import Component, ConfigError, build

KINDS: dict[str, tuple[str, str]] = {
    "backends": ("rodforesight.backends", "rodforesight_backends"),
    "policies": ("rodforesight.policies", "rodforesight_policies"),
    "world_models": ("rodforesight.world_models", "rodforesight_world_models"),
    "perception": ("rodforesight.perception", "rodforesight_perception"),
    "selectors": ("rodforesight.selectors", "rodforesight_selectors"),
}
#: Entry-point groups of plugins that provide no components, only materials or CLI subcommands.
EXTRA_GROUPS: dict[str, tuple[str, str]] = {
    "materials": ("rodforesight.materials", "rodforesight_materials"),
    "commands": ("rodforesight.commands", "rodforesight_commands"),
}
DISABLE_ENV = "RODFORESIGHT_DISABLE_PLUGIN_AUTOLOAD"
BUILTIN_DIST = "rodforesight"
SINGULAR = {"backends": "backend", "policies": "policy", "world_models": "world model",
            "perception": "perception part", "selectors": "selector"}


class PluginWarning(UserWarning):
    """A plugin could not be loaded, or clashes with another; the rest keep working."""


class PluginError(LookupError):
    """An unknown name, an ambiguous name, or a selected plugin that fails to import."""


def normalise_dist(name: str) -> str:
    """A distribution name in PEP 503 normal form (``My_Dist`` and ``my-dist`` are the same)."""
    return re.sub(r"[-_.]+", "-", name).lower()


#: The role a plugin must have to fill each configuration slot (PluginSpec.role); plugins without a
#: declared role fit any slot of their kind.
SLOT_ROLES = {
    "backend": "backend",
    "segmenter": "segmenter",
    "stage1": "stage1",
    "stage2": "stage2",
    "world_model": "world_model",
    "selector": "selector",
    "perception.renderer": "renderer",
    "perception.estimator": "estimator",
}


def singular(kind: str) -> str:
    """``backends`` -> ``backend``, ``policies`` -> ``policy`` (for messages)."""
    return SINGULAR.get(kind, kind[:-1] if kind.endswith("s") else kind)


@dataclass(frozen=True)
class PluginEntry:
    """A registered implementation and where it came from."""

    kind: str
    name: str
    target: str
    distribution: str
    summary: str
    options: str | None = None
    role: tuple[str, ...] = ()
    api: str | None = None

    @property
    def problem(self) -> str | None:
        """Why this entry cannot run on this RodForesight (an incompatible plugin API), or None."""
        return api_problem(self.api)

    def check_api(self) -> None:
        """Raise :class:`PluginError` naming the entry, its distribution and both API versions if incompatible."""
        if self.problem:
            raise PluginError(f"{singular(self.kind)} {self.name!r} of distribution {self.distribution!r} cannot be "
                              f"used: {self.problem}")

    @property
    def qualified(self) -> str:
        """``distribution:name``, the spelling that selects this entry even when its name clashes."""
        return f"{self.distribution}:{self.name}"


class Registry:
    """All registered backends, policies, world models, perception parts, materials and commands."""

    def __init__(self, autoload: bool | None = None) -> None:
        self.pm = pluggy.PluginManager(PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self._dist: dict[str, str] = {}
        self._cache: dict[tuple[str, str, str], Any] = {}
        self._warned: set[tuple[str, str]] = set()
        if autoload is None:
            autoload = os.environ.get(DISABLE_ENV, "").strip() not in ("1", "true", "yes")
        self._load_entry_points(third_party=autoload)

    def _load_entry_points(self, third_party: bool) -> None:
        for kind, (group, _) in {**KINDS, **EXTRA_GROUPS}.items():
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

    def _hook_results(self, hook_name: str, what: str) -> list[tuple[Any, str]]:
        """(item, distribution) for every item every implementation of a hook returns, in registration order."""
        hook = getattr(self.pm.hook, hook_name)
        out: list[tuple[Any, str]] = []
        for impl in hook.get_hookimpls():  # pluggy keeps registration order (and calls LIFO)
            dist = self._dist.get(impl.plugin_name, "<runtime>")
            try:
                items = impl.function() or []
            except Exception as exc:
                warnings.warn(f"plugin {impl.plugin_name!r} from {dist!r} failed in its {what} hook: {exc}",
                              PluginWarning, stacklevel=3)
                continue
            out.extend((item, dist) for item in items)
        return out

    # ----------------------------------------------------------------------------------- components
    def entries(self, kind: str) -> list[PluginEntry]:
        """Every implementation of a kind, in registration order, without importing any of them."""
        if kind not in KINDS:
            raise PluginError(f"kind={kind!r} is unknown; allowed: {', '.join(KINDS)}")
        out: list[PluginEntry] = []
        for spec, dist in self._hook_results(KINDS[kind][1], kind):
            if not isinstance(spec, PluginSpec):
                warnings.warn(f"a {kind} plugin of distribution {dist!r} returned {spec!r}, not a PluginSpec",
                              PluginWarning, stacklevel=2)
                continue
            out.append(PluginEntry(kind, spec.name, spec.target, dist, spec.summary, spec.options, spec.roles,
                                   spec.api))
        return out

    def names(self, kind: str, role: str | None = None) -> list[str]:
        """Registered names of a kind (each once), optionally only those a slot of ``role`` accepts."""
        out: list[str] = []
        for e in self.entries(kind):
            if e.name not in out and (role is None or not e.role or role in e.role):
                out.append(e.name)
        return out

    def clashes(self, kind: str) -> dict[str, list[PluginEntry]]:
        """Names of a kind registered by more than one distribution, with every entry of each."""
        by_name: dict[str, list[PluginEntry]] = {}
        for e in self.entries(kind):
            by_name.setdefault(e.name, []).append(e)
        return {n: es for n, es in by_name.items() if len({normalise_dist(e.distribution) for e in es}) > 1}

    def entry(self, kind: str, name: str) -> PluginEntry:
        """The entry a (possibly ``distribution:``-qualified) name selects.

        Within one distribution the last registration of a name wins. Across distributions the
        built-in wins with a :class:`PluginWarning` naming both; two third-party distributions
        registering one name is an error until the name is qualified.
        """
        dist, _, bare = name.rpartition(":")
        entries = self.entries(kind)
        found = [e for e in entries if e.name == bare
                 and (not dist or normalise_dist(e.distribution) == normalise_dist(dist))]
        if not found:
            same = [e.qualified for e in entries if e.name == bare]
            if dist and same:
                raise PluginError(f"{singular(kind)} {bare!r} is not registered by distribution {dist!r}; "
                                  f"registered as: {', '.join(same)}")
            allowed = ", ".join(self.names(kind)) or "none registered"
            raise PluginError(f"{singular(kind)} {name!r} is not registered; allowed: {allowed}")
        dists = list(dict.fromkeys(e.distribution for e in found))
        if len({normalise_dist(d) for d in dists}) == 1:
            return found[-1]
        builtin = [e for e in found if e.distribution == BUILTIN_DIST]
        others = [d for d in dists if d != BUILTIN_DIST]
        if builtin:
            if (kind, bare) not in self._warned:
                self._warned.add((kind, bare))
                warnings.warn(
                    f"{singular(kind)} {bare!r} is registered by the built-in distribution {BUILTIN_DIST!r} and "
                    f"by {', '.join(repr(d) for d in others)}; the built-in is used. To use the other, select "
                    f"it explicitly: type = \"{others[0]}:{bare}\"",
                    PluginWarning,
                    stacklevel=3,
                )
            return builtin[-1]
        raise PluginError(
            f"{singular(kind)} {bare!r} is registered by several distributions ({', '.join(dists)}); "
            f"select one explicitly, e.g. type = \"{dists[0]}:{bare}\""
        )

    @staticmethod
    def _import(target: str) -> Any:
        module_name, _, attr = target.partition(":")
        obj = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
        return obj

    def load(self, kind: str, name: str) -> Any:
        """Import and return the implementation object (a class or factory)."""
        e = self.entry(kind, name)
        e.check_api()
        key = (kind, e.distribution, e.name)
        if key not in self._cache:
            try:
                self._cache[key] = self._import(e.target)
            except Exception as exc:
                raise PluginError(
                    f"{kind} {e.name!r} from distribution {e.distribution!r} ({e.target}) failed to import: "
                    f"{type(exc).__name__}: {exc}"
                ) from exc
        return self._cache[key]

    def options_class(self, kind: str, name: str) -> type | None:
        """The plugin's options dataclass (imported now), or None if its PluginSpec names none."""
        e = self.entry(kind, name)
        e.check_api()
        if e.options is None:
            return None
        key = (kind + ":options", e.distribution, e.name)
        if key not in self._cache:
            try:
                cls = self._import(e.options)
            except Exception as exc:
                raise PluginError(
                    f"{kind} {e.name!r} from distribution {e.distribution!r}: options class {e.options} failed "
                    f"to import: {type(exc).__name__}: {exc}"
                ) from exc
            if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
                raise PluginError(f"{kind} {e.name!r} from distribution {e.distribution!r}: options={e.options} "
                                  f"is not a dataclass")
            self._cache[key] = cls
        return self._cache[key]

    def check_role(self, kind: str, name: str, slot: str, role: str | None, field: str | None = None) -> PluginEntry:
        """The entry, after checking that a slot of ``role`` accepts it (ConfigError naming slot, plugin, role).

        ``field`` is the config key that named the plugin (default ``<slot>.type``).
        """
        e = self.entry(kind, name)
        if role is not None and e.role and role not in e.role:
            roles = " / ".join(e.role)
            raise ConfigError(
                f"{field or slot + '.type'}={name!r}: {singular(kind)} {e.name!r} ({e.distribution}) has role "
                f"{roles}, but the "
                f"{slot} slot needs a {role} plugin; allowed: {', '.join(self.names(kind, role)) or 'none'}"
            )
        return e

    def build_options(self, kind: str, name: str, options: dict[str, Any] | None, where: str) -> dict[str, Any]:
        """Validated keyword options for a plugin: unknown keys, wrong types and out-of-range values are a
        :class:`ConfigError` naming ``where.<field>``, the value and what is allowed.

        A plugin whose PluginSpec names no options class gets its options unchecked.
        """
        options = dict(options or {})
        cls = self.options_class(kind, name)
        if cls is None:
            return options
        built = build(cls, options, where)
        return {k: getattr(built, k) for k in options}

    def validate(self, kind: str, component: Component | str, slot: str, role: str | None = None) -> PluginEntry:
        """Check a configured component without building it: registered, right role, valid options."""
        field = f"{slot}.type" if isinstance(component, Component) else slot
        comp = component if isinstance(component, Component) else Component(component)
        try:
            self.entry(kind, comp.type)
        except PluginError as exc:
            if "is not registered" in str(exc) and ":" not in comp.type:
                names = self.names(kind, role) + (["none"] if slot == "world_model" else [])
                allowed = ", ".join(names) or "none registered"
                raise ConfigError(f"{field}={comp.type!r} is not registered; allowed: {allowed}") from None
            raise ConfigError(f"{field}={comp.type!r}: {exc}") from None
        e = self.check_role(kind, comp.type, slot, role, field)
        if comp.options and e.options is None and (kind, "options:" + e.qualified) not in self._warned:
            self._warned.add((kind, "options:" + e.qualified))
            warnings.warn(f"{slot}.options of {singular(kind)} {e.qualified!r} are not validated: its PluginSpec "
                          f"names no options class", PluginWarning, stacklevel=2)
        self.build_options(kind, comp.type, comp.options, f"{slot}.options")
        return e

    def create_from(self, kind: str, component: Component | str, *, slot: str | None = None,
                    role: str | None = None, **context: Any) -> Any:
        """Build a configured component: the one option-building path of RodForesight.

        ``component`` is a :class:`Component` (or a bare name: no options); ``slot`` names the
        configuration field in errors (e.g. ``backend``) and, with ``role`` (default: the slot's role
        from :data:`SLOT_ROLES`), the role check; ``context`` are the
        keyword arguments the caller supplies (``task``, ``resolution``, ...), never user options.
        """
        field = f"{slot}.type" if isinstance(component, Component) else slot
        comp = component if isinstance(component, Component) else Component(component)
        where = slot or f"{singular(kind)} {comp.type!r}"
        if role is None and slot is not None:
            role = SLOT_ROLES.get(slot)
        self.check_role(kind, comp.type, where, role, field)
        kwargs = self.build_options(kind, comp.type, comp.options, f"{where}.options" if slot else where)
        clash = sorted(set(kwargs) & set(context))
        if clash:
            raise ConfigError(f"{where}.options.{clash[0]} is set by RodForesight itself and cannot be an option")
        return self.load(kind, comp.type)(**context, **kwargs)

    def create(self, kind: str, name: str, *args: Any, **kwargs: Any) -> Any:
        """Load a factory and call it with these arguments as they are (no option validation)."""
        return self.load(kind, name)(*args, **kwargs)

    # ------------------------------------------------------------------------- materials, commands
    def materials(self) -> dict[str, tuple[Any, str]]:
        """Plugin materials by name, with the distribution of each (``rodforesight_materials`` hooks).

        A name that is built in, or given by two distributions, is skipped with a PluginWarning.
        """
        from .materials import MATERIALS, Material

        out: dict[str, tuple[Any, str]] = {}
        for mat, dist in self._hook_results("rodforesight_materials", "materials"):
            if not isinstance(mat, Material):
                warnings.warn(f"a materials plugin of distribution {dist!r} returned {mat!r}, not a Material",
                              PluginWarning, stacklevel=2)
                continue
            if mat.name in MATERIALS:
                self._warn_once(("materials", mat.name),
                                f"material {mat.name!r} of distribution {dist!r} has the name of a built-in of "
                                f"{BUILTIN_DIST!r}; the built-in is used")
                continue
            if mat.name in out and normalise_dist(out[mat.name][1]) != normalise_dist(dist):
                self._warn_once(("materials", mat.name),
                                f"material {mat.name!r} is defined by distributions {out[mat.name][1]!r} and {dist!r}; "
                                f"the first is used")
                continue
            out[mat.name] = (mat, dist)
        return out

    def commands(self) -> list[tuple[Any, str]]:
        """CLI subcommand objects (with ``register(subparsers)``) from plugins, with their distributions."""
        out = []
        for cmd, dist in self._hook_results("rodforesight_commands", "commands"):
            if not callable(getattr(cmd, "register", None)):
                warnings.warn(f"a commands plugin of distribution {dist!r} returned {cmd!r}, which has no "
                              f"register(subparsers)", PluginWarning, stacklevel=2)
                continue
            out.append((cmd, dist))
        return out

    def _warn_once(self, key: tuple[str, str], message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, PluginWarning, stacklevel=3)


_REGISTRY: Registry | None = None


def get_registry(refresh: bool = False) -> Registry:
    """The process-wide registry, built on first use."""
    global _REGISTRY
    if _REGISTRY is None or refresh:
        _REGISTRY = Registry()
    return _REGISTRY
