"""Run configuration: plain dataclasses, read from TOML, overridden from the command line.

Each pluggable part is a :class:`Component` whose ``type`` names a registered implementation and
whose ``options`` table is handed to it. Errors name the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import tomllib
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from .cases import CaseSetSpec
from .errors import UserError
from .materials import Material, materials_from_obj, read_materials_file
from .registry import SLOT_ROLES, get_registry
from .schema import Component, ConfigError, build
from .specs import parse_value
from .task import TaskSpec

DEFAULT_CONFIG = Path(__file__).parent / "resources" / "default.toml"


@dataclass
class ExecutorConfig:
    """Where embarrassingly parallel jobs run: serial, a local process pool, or Ray."""

    type: str = "serial"
    workers: int = 2
    ray_address: str | None = None

    def __post_init__(self) -> None:
        if self.type not in ("serial", "process", "ray"):
            raise ConfigError(f"executor.type={self.type!r} is not allowed; allowed: serial, process, ray")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"executor.workers={self.workers!r} must be an integer >= 1")
        if self.ray_address is not None and not self.ray_address.strip():
            raise ConfigError(f"executor.ray_address={self.ray_address!r} must be an address or absent")


SENSING_PROFILES = ("clean", "realistic")  # perception/sensing.py PROFILES (a test keeps them equal)


@dataclass
class PerceptionConfig:
    """Renderer and geometry estimator (perception plugins), camera and policy-frame resolutions.

    The geometry estimator works at the camera resolution; learned policies and world models see
    the semantic frames downsampled to ``policy_resolution`` (the paper's 64 × 64 masks). ``sensing``
    names the sensing profile wrapped around the segmenter: ``clean`` (exact depth and calibration,
    the segmenter's own error model only) or ``realistic`` (datasheet depth noise, calibration bias,
    learned-mask boundary error, tracking drift; see ``perception/sensing.py``). ``sensing_options``
    overrides the profile's parameters per error source (a table of parameters, or ``false`` to switch
    the source off), e.g. ``perception.sensing_options.calibration.rotation_deg = 0.3``; the sensing
    wrapper validates it when the env is built.
    """

    renderer: str = "raycast"
    estimator: str = "geometry"
    resolution: int = 128
    policy_resolution: int = 64
    sensing: str = "realistic"
    sensing_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.sensing not in SENSING_PROFILES:
            raise ConfigError(f"perception.sensing={self.sensing!r} is not a sensing profile; "
                              f"allowed: {', '.join(SENSING_PROFILES)}")
        if not 8 <= self.resolution <= 1024:
            raise ConfigError(f"perception.resolution={self.resolution} must lie in [8, 1024]")
        if self.policy_resolution < 8 or self.resolution % self.policy_resolution:
            raise ConfigError(f"perception.policy_resolution={self.policy_resolution} must be >= 8 and divide "
                              f"perception.resolution={self.resolution}")

    @property
    def stride(self) -> int:
        """Downsampling factor from camera to policy frames."""
        return self.resolution // self.policy_resolution


@dataclass
class RunConfig:
    """Everything a run needs; written, resolved, beside its outputs."""

    seed: int = 0
    task: TaskSpec = field(default_factory=TaskSpec)
    cases: CaseSetSpec = field(default_factory=CaseSetSpec)
    backend: Component = field(default_factory=lambda: Component("cosserat"))
    segmenter: Component = field(default_factory=lambda: Component("noisy"))
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    stage1: Component = field(default_factory=lambda: Component("servo"))
    stage2: Component = field(default_factory=lambda: Component("diffusion"))  # the shipped policy
    world_model: Component = field(default_factory=lambda: Component("rigid-lever"))
    selector: Component = field(default_factory=lambda: Component("paper"))  # Stage 2 chunk selection
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    output_dir: str = "runs"
    materials_file: str | None = None
    materials: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed={self.seed!r} must be an integer >= 0")
        if not self.output_dir.strip():
            raise ConfigError(f"output_dir={self.output_dir!r} must be a folder name")
        known = self.own_materials() + plugin_materials()
        stray = [m.name for m in self.task.materials if m not in known]
        if stray:
            raise ConfigError(f"task.materials holds {stray[0]!r}: a run's materials come from its materials table "
                              f"(or materials_file, or a materials plugin); define it there")
        self.task = dataclasses.replace(self.task, materials=known)

    def own_materials(self) -> tuple[Material, ...]:
        """The config's own materials (``materials`` table, filled from ``materials_file`` on load), validated;
        errors name material, field, value. The task carries them, so a case may name them."""
        try:
            mats = tuple(materials_from_obj({"materials": self.materials}, "materials"))  # refuses built-in names
        except UserError as exc:
            raise ConfigError(str(exc)) from None
        return mats

    def to_dict(self) -> dict[str, Any]:
        """Plain-data view (tuples become lists); the task's materials are the ``materials`` table's and the
        plugins', so they are left out of the task table."""
        data = json.loads(json.dumps(dataclasses.asdict(self), default=list))
        data["task"].pop("materials", None)
        return data


def plugin_materials() -> tuple[Material, ...]:
    """The materials of the installed materials plugins."""
    return tuple(mat for mat, _ in get_registry().materials().values())


#: ``--set`` assignments that put the privileged geometry expert, without a world model, in place of the
#: configured Stage 2 (what ``collect`` records demonstrations with; ``--stage2 expert`` on the command line)
EXPERT_STAGE2: tuple[str, ...] = ('stage2.type="expert"', 'world_model.type="none"')

COMPONENT_KINDS = {
    "backend": "backends",
    "segmenter": "perception",
    "stage1": "policies",
    "stage2": "policies",
    "world_model": "world_models",
    "selector": "selectors",
}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def apply_override(data: dict, assignment: str) -> dict:
    """Apply one ``key.sub=value`` assignment to plain config data."""
    key, sep, value = assignment.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {assignment!r} must look like key=value, e.g. backend.options.elements=40")
    parts = key.strip().split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {assignment!r}: {p!r} is not a table")
    node[parts[-1]] = parse_value(value.strip())
    return data


def load_config(
    path: str | Path | None = None,
    overrides: list[str] | None = None,
    backend: str | None = None,
    materials_file: str | Path | None = None,
) -> RunConfig:
    """Default config, merged with a TOML file, then ``--set`` overrides, ``--backend`` and ``--materials``.

    The materials of ``materials_file`` (the argument, else the config key) are read into the
    ``materials`` table, so the resolved config carries their definitions.
    """
    data = tomllib.loads(DEFAULT_CONFIG.read_text())
    if path is not None:
        p = Path(path)
        if not p.exists():
            raise ConfigError(f"config file {str(p)!r} does not exist")
        if not p.is_file():
            raise ConfigError(f"config file {str(p)!r} is not a file")
        try:
            data = _merge(data, tomllib.loads(p.read_text()))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {str(p)!r} cannot be read: {exc}") from None
    for o in overrides or []:
        data = apply_override(data, o)
    if backend is not None:
        data.setdefault("backend", {})["type"] = backend
        data["backend"].setdefault("options", {})
    if materials_file is not None:
        data["materials_file"] = str(materials_file)
    if data.get("materials_file") is not None:
        data["materials"] = _with_file_materials(data.get("materials") or {}, data["materials_file"])
    return build(RunConfig, data)


def _with_file_materials(inline: Any, file: Any) -> dict[str, Any]:
    if not isinstance(file, str):
        raise ConfigError(f"materials_file={file!r} must be a string (a TOML or JSON file)")
    if not isinstance(inline, dict):
        raise ConfigError(f"materials={inline!r} must be a table of materials by name")
    try:
        from_file = read_materials_file(file)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    both = sorted(set(from_file) & set(inline))
    if both:
        raise ConfigError(f"material {both[0]!r} is defined both in materials_file={file!r} and in the config's "
                          f"materials table")
    return {**inline, **from_file}


def validate_components(config: RunConfig, registry: Any) -> None:
    """Check every configured plugin before anything runs: its ``type`` is registered (a ``distribution:``
    qualifier picks one of clashing names), its role fits the slot, and its options pass the plugin's
    options dataclass (names, types, ranges). Errors name the slot, the value and what is allowed."""
    for attr, kind in COMPONENT_KINDS.items():
        comp: Component = getattr(config, attr)
        if comp.type == "none" and not comp.options:
            continue
        registry.validate(kind, comp, slot=attr, role=SLOT_ROLES.get(attr))
    for attr in ("renderer", "estimator"):
        slot = f"perception.{attr}"
        registry.validate("perception", getattr(config.perception, attr), slot=slot, role=SLOT_ROLES[slot])


def versions() -> dict[str, str]:
    """Python, platform and the versions of every package a run depends on."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("rodforesight", "numpy", "scipy", "torch", "mujoco", "exudyn", "numba", "pluggy", "zarr",
                "opencv-python-headless", "gymnasium"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def write_run_manifest(out_dir: str | Path, config: RunConfig | dict, command: str, **extra: Any) -> Path:
    """Write ``config.json`` (resolved config, versions, command) beside a run's outputs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = config.to_dict() if isinstance(config, RunConfig) else config
    doc = {"command": command, "config": cfg, "versions": versions(), **extra}
    path = out / "config.json"
    path.write_text(json.dumps(doc, indent=2, sort_keys=True, default=str) + "\n")
    return path
