"""The parts of an episode: plant (env + estimator), Stage 1, Stage 2, world model, chunk selector.

Built through the registry and cached per worker, so a process pool or Ray worker builds them once.
:func:`check_components` builds every part a run names once in the main process before any job is
dispatched, so a weight file that cannot load (missing, truncated, forged, of another model) or options a
component refuses stop the run there with one :class:`ComponentError`, instead of failing every case in
its worker.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

from rodforesight.core.config import COMPONENT_KINDS, Component, ConfigError, RunConfig, build
from rodforesight.core.errors import UserError
from rodforesight.core.registry import PluginError, get_registry
from rodforesight.core.weights import component_weights

_CACHE: dict[str, Any] = {}
_CHECKED: set[str] = set()

#: (registry kind, component as a Component or ``{"type", "options"}``, configuration slot)
ComponentRef = tuple[str, "Component | Mapping[str, Any]", str]


class ComponentError(UserError):
    """A configured component that cannot be built: a weight file that is missing, truncated, forged or
    made for another model, or options the component itself refuses; the message names the slot, the
    component and the cause (the loader's message names the file)."""


def create(kind: str, component: Component | Mapping[str, Any], slot: str, registry: Any = None,
           **context: Any) -> Any:
    """Build one configured component through :meth:`Registry.create_from`; a refusal at build time (a
    ``ValueError`` such as a checkpoint error, or an ``OSError``) becomes a :class:`ComponentError` naming
    ``slot`` and the component. Configuration and plugin errors pass unchanged, and so do programming
    errors (their tracebacks are kept)."""
    reg = registry or get_registry()
    comp = component if isinstance(component, Component) else build(Component, dict(component), slot)
    try:
        return reg.create_from(kind, comp, slot=slot, **context)
    except (ConfigError, PluginError, ComponentError):
        raise
    except (ValueError, OSError) as exc:
        raise ComponentError(f"{slot} {comp.type!r} cannot be built: "
                             f"{' '.join(str(exc).split()) or type(exc).__name__}") from exc


def components(cfg: RunConfig, diameter_mm: float) -> dict[str, Any]:
    """Env-backed plant, Stage 1 controller, Stage 2 policy, world model and chunk selector for a configuration."""
    from rodforesight.core.rollout.env import InsertionEnv
    from rodforesight.core.rollout.plant import EnvPlant

    reg = get_registry()
    data = cfg.to_dict()
    weights = {slot: component_weights(reg, kind, data[slot]) for slot, kind in COMPONENT_KINDS.items()}
    key = json.dumps([data, diameter_mm, weights], sort_keys=True)  # new weights at the same path: rebuilt
    if key in _CACHE:
        return _CACHE[key]
    task = cfg.task if diameter_mm == cfg.task.rod.diameter_mm else cfg.task.with_diameter(diameter_mm)
    try:
        env = InsertionEnv.from_config(cfg, task=task, registry=reg)
        plant = EnvPlant(env, cfg.perception.estimator, registry=reg)
    except (ConfigError, PluginError):
        raise
    except (ValueError, OSError) as exc:
        raise ComponentError(f"the plant (backend {cfg.backend.type!r}, segmenter {cfg.segmenter.type!r}, "
                             f"estimator {cfg.perception.estimator!r}) cannot be built: "
                             f"{' '.join(str(exc).split())}") from exc
    built = {
        "task": task,
        "plant": plant,
        "stage1": create("policies", cfg.stage1, "stage1", reg),
        "stage2": create("policies", cfg.stage2, "stage2", reg),
        "world_model": None if cfg.world_model.type == "none"
        else create("world_models", cfg.world_model, "world_model", reg),
        "selector": create("selectors", cfg.selector, "selector", reg),
    }
    _CACHE.clear()  # one configuration per worker at a time keeps memory bounded
    _CACHE[key] = built
    return built


def check_components(cfg: RunConfig, diameter_mm: float | None = None, extra: Iterable[ComponentRef] = ()) -> None:
    """Build every component a run names once, here, before any job is dispatched.

    ``cfg``'s own parts are built as a worker builds them (:func:`components`, at ``diameter_mm``, default
    the configured rod; the result stays cached, so a serial run reuses it), then each of ``extra`` (the
    further components the jobs build, e.g. the Stage 2 variants of a paired run; a ``none`` world model is
    skipped). A part that cannot be built raises :class:`ComponentError` naming it. An extra component
    already built by this process with the same weight-file contents is not built again.
    """
    reg = get_registry()
    components(cfg, cfg.task.rod.diameter_mm if diameter_mm is None else diameter_mm)
    for kind, component, slot in extra:
        comp = component if isinstance(component, Component) else build(Component, dict(component), slot)
        if comp.type == "none":
            continue
        spec = {"type": comp.type, "options": dict(comp.options)}
        key = json.dumps([kind, slot, spec, component_weights(reg, kind, spec)], sort_keys=True, default=str)
        if key in _CHECKED:
            continue
        create(kind, comp, slot, reg)
        _CHECKED.add(key)
