"""A declared experiment: named controllers and the rows that run them, read from a TOML file.

An experiment says, before anything runs, which controllers are compared (each a combination of
registered components), on which case sets and overrides, and the published numbers to put beside ours.
The paper's results table is ``experiments/paper.toml`` (``--experiment paper``); a user's own is a file of
the same schema. Nothing here knows a component by name: the registry says whether one is installed and
whether it takes weights (an option ``checkpoint`` or ``checkpoints``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from rodforesight.core.errors import UserError
from rodforesight.core.evaluation.paired import Stage2Variant
from rodforesight.core.registry import get_registry, singular

REFERENCES = ("straight", "expert")  # the trivial Stage 2 reference and the privileged expert, on every row
SLOTS = {"stage2": "policies", "world_model": "world_models", "selector": "selectors"}


class ExperimentError(UserError):
    """An experiment file that cannot be read or breaks its schema (names the file and the entry)."""


@dataclass(frozen=True)
class Controller:
    """A named controller: a Stage 2 policy, optionally a world model and a selector (registered names)."""

    name: str
    stage2: str
    world_model: str = "none"
    selector: str = ""  # "": the configuration's selector
    install: str = ""  # how to get a plugin component that is not installed
    note: str = ""

    def components(self) -> list[tuple[str, str, str]]:
        """``(slot, registry kind, name)`` of the components this controller names."""
        named = {"stage2": self.stage2, "world_model": self.world_model, "selector": self.selector}
        return [(slot, SLOTS[slot], name) for slot, name in named.items() if name and name != "none"]


@dataclass(frozen=True)
class Row:
    """One row of the results table: a case set, overrides, the controllers and the published overall rates."""

    name: str
    title: str
    cases: str  # a case file: beside the experiment file, else a committed case set
    controllers: tuple[str, ...]
    paper: dict[str, float] = field(default_factory=dict)  # controller -> the published overall success (%)
    target: dict[str, float] = field(default_factory=dict)  # controller -> our target overall success (%)
    overrides: tuple[str, ...] = ()
    limit: int | None = None
    degrade: tuple[float, float] = (0.0, 0.0)
    note: str = ""
    weight_set: str = ""  # shipped weights STEM-SET.safetensors beside each learned component's; "": compact


@dataclass(frozen=True)
class Experiment:
    """Controllers by name and the rows, as declared in ``source``."""

    source: Path
    controllers: dict[str, Controller]
    rows: tuple[Row, ...]

    def row_names(self) -> tuple[str, ...]:
        """The names ``--only`` accepts."""
        return tuple(r.name for r in self.rows)

    def case_file(self, row: Row, committed: Path) -> Path:
        """The case file of ``row``: beside the experiment file if there, else among the ``committed`` sets."""
        beside = self.source.parent / row.cases
        return beside if beside.exists() else committed / row.cases


def experiment_path(spec: str | Path) -> Path:
    """The file of an experiment: a shipped one by name (``paper``) or a path to a TOML file."""
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ExperimentError(f"experiment file {str(path)!r} does not exist")
        return path
    shipped = resources.files("rodforesight.experiments") / f"{spec}.toml"
    if not shipped.is_file():
        names = sorted(p.name[:-5] for p in resources.files("rodforesight.experiments").iterdir()
                       if p.name.endswith(".toml"))
        raise ExperimentError(f"experiment {str(spec)!r} is neither a file nor a shipped experiment; "
                              f"shipped: {', '.join(names)}")
    return Path(str(shipped))


_CONTROLLER_KEYS = {"stage2", "world_model", "selector", "install", "note"}
_ROW_KEYS = {"name", "title", "cases", "controllers", "paper", "target", "overrides", "limit", "degrade", "note",
             "weight_set"}


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise ExperimentError(f"{where} must be a list of non-empty strings, got {value!r}")
    return tuple(value)


def _rates(value: Any, where: str, known: dict[str, Controller]) -> dict[str, float]:
    if not isinstance(value, dict):
        raise ExperimentError(f"{where} must be a table controller = percent, got {value!r}")
    for k, v in value.items():
        if k not in known:
            raise ExperimentError(f"{where}.{k}: not a controller of this experiment")
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= 100:
            raise ExperimentError(f"{where}.{k} = {v!r}: an overall success in percent (0 to 100)")
    return {k: float(v) for k, v in value.items()}


def _controller(name: str, data: Any, where: str) -> Controller:
    if not isinstance(data, dict):
        raise ExperimentError(f"{where} must be a table, got {data!r}")
    unknown = set(data) - _CONTROLLER_KEYS
    if unknown:
        raise ExperimentError(f"{where}.{sorted(unknown)[0]}: unknown key; "
                              f"allowed: {', '.join(sorted(_CONTROLLER_KEYS))}")
    if not isinstance(data.get("stage2"), str) or not data["stage2"]:
        raise ExperimentError(f"{where}.stage2: a controller names its Stage 2 policy")
    for key in _CONTROLLER_KEYS - {"stage2"}:
        if key in data and not isinstance(data[key], str):
            raise ExperimentError(f"{where}.{key} must be a string, got {data[key]!r}")
    return Controller(name, **data)


def _row(data: Any, path: Path, i: int, known: dict[str, Controller]) -> Row:
    where = f"{path}: rows[{i}]"
    if not isinstance(data, dict):
        raise ExperimentError(f"{where} must be a table, got {data!r}")
    unknown = set(data) - _ROW_KEYS
    if unknown:
        raise ExperimentError(f"{where}.{sorted(unknown)[0]}: unknown key; allowed: {', '.join(sorted(_ROW_KEYS))}")
    for key in ("name", "title", "cases"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise ExperimentError(f"{where}.{key}: a row needs a non-empty {key}")
    where = f"{path}: rows.{data['name']}"
    names = _strings(data.get("controllers"), f"{where}.controllers")
    for n in names:
        if n not in known:
            raise ExperimentError(f"{where}.controllers: {n!r} is not declared; declared: {', '.join(known)}")
    missing = [r for r in REFERENCES if r not in names]
    if missing:
        raise ExperimentError(f"{where}.controllers: every row runs the references {' and '.join(REFERENCES)} "
                              f"beside its controllers; {missing[0]!r} is missing")
    limit = data.get("limit")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ExperimentError(f"{where}.limit = {limit!r}: a positive number of cases")
    degrade = data.get("degrade", [0.0, 0.0])
    if (not isinstance(degrade, list) or len(degrade) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) and v >= 0 for v in degrade)):
        raise ExperimentError(f"{where}.degrade = {degrade!r}: [radial mm, tilt degrees], both ≥ 0")
    for key in ("note", "weight_set"):
        if not isinstance(data.get(key, ""), str):
            raise ExperimentError(f"{where}.{key} must be a string")
    return Row(data["name"], data["title"], data["cases"], names,
               paper=_rates(data.get("paper", {}), f"{where}.paper", known),
               target=_rates(data.get("target", {}), f"{where}.target", known),
               overrides=_strings(data.get("overrides", []), f"{where}.overrides") if data.get("overrides") else (),
               limit=limit, degrade=(float(degrade[0]), float(degrade[1])), note=data.get("note", ""),
               weight_set=data.get("weight_set", ""))


def load_experiment(spec: str | Path = "paper") -> Experiment:
    """Read and check an experiment: every row's controllers declared, the references on every row, unique
    row names (an :class:`ExperimentError` naming the file and the entry otherwise)."""
    path = experiment_path(spec)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ExperimentError(f"experiment file {str(path)!r} cannot be read: {exc}") from exc
    unknown = set(data) - {"controllers", "rows"}
    if unknown:
        raise ExperimentError(f"{path}: unknown top-level key {sorted(unknown)[0]!r}; allowed: controllers, rows")
    table = data.get("controllers", {})
    if not isinstance(table, dict) or not table:
        raise ExperimentError(f"{path}: declares no [controllers.NAME] table")
    controllers = {n: _controller(n, c, f"{path}: controllers.{n}") for n, c in table.items()}
    rows_data = data.get("rows", [])
    if not isinstance(rows_data, list) or not rows_data:
        raise ExperimentError(f"{path}: declares no [[rows]]")
    rows = tuple(_row(r, path, i, controllers) for i, r in enumerate(rows_data))
    seen: set[str] = set()
    for r in rows:
        if r.name in seen:
            raise ExperimentError(f"{path}: row {r.name!r} is declared twice")
        seen.add(r.name)
    return Experiment(path, controllers, rows)


def _option_fields(reg: Any, kind: str, name: str) -> set[str]:
    """The option names a registered component declares (none without an options class)."""
    cls = reg.options_class(kind, name)
    return set(getattr(cls, "__dataclass_fields__", {})) if cls is not None else set()


def _weight_set_file(reg: Any, kind: str, name: str, weight_set: str) -> Path | None:
    """``STEM-SET.safetensors`` beside a component's shipped ``STEM.safetensors``, if it ships any."""
    shipped = getattr(reg.load(kind, name), "shipped", None)
    if not shipped:
        return None
    shipped = Path(shipped)
    return shipped.with_name(f"{shipped.stem}-{weight_set}{shipped.suffix}")


def resolve(controller: Controller, *, profile: str = "compact", weights: dict[str, Any] | None = None,
            weight_set: str = "", threads: int = 1) -> Stage2Variant | str:
    """The paired-run variant of a controller, or the reason it cannot run.

    ``weights`` maps a component name (``"SET/NAME"`` for a weight set's) to a checkpoint, or a list for a
    component taking ``checkpoints``. Without one a learned component takes its shipped compact weights
    (``STEM-SET.safetensors`` beside them for ``weight_set``); under another ``profile`` it must be given.
    """
    reg = get_registry()
    weights = weights or {}
    slots: dict[str, dict[str, Any]] = {}
    for slot, kind, name in controller.components():
        if name not in reg.names(kind):
            hint = f" ({controller.install})" if controller.install else ""
            return f"{singular(kind)} {name!r} is not installed{hint}"
        fields = _option_fields(reg, kind, name)
        options: dict[str, Any] = {"threads": threads} if "threads" in fields else {}
        option = next((f for f in ("checkpoint", "checkpoints") if f in fields), None)  # how it takes weights
        if option is not None:
            key = f"{weight_set}/{name}" if weight_set else name
            given = weights.get(key)
            if weight_set and not given:
                path = _weight_set_file(reg, kind, name, weight_set) if option == "checkpoint" else None
                if path is None or not path.exists():
                    file = f" ({path.name})" if path is not None else ""
                    return f"no {weight_set!r} weights for {name!r}{file}: train it on that data set and pass them"
                given = str(path)
            if not given and profile != "compact":
                return f"profile {profile!r}: pass the trained weights of {name!r}"
            if not given and option == "checkpoint":
                shipped = getattr(reg.load(kind, name), "shipped", None)
                if shipped is not None and not Path(shipped).exists():
                    return f"no shipped compact weights for {name!r}: train them and pass them"
            if given:
                options[option] = list(given) if option == "checkpoints" else str(given)
        slots[slot] = {"type": name, "options": options}
    none = {"type": "none", "options": {}}
    return Stage2Variant(controller.name, slots["stage2"], slots.get("world_model", none), slots.get("selector"))


def available(experiment: Experiment, *, profile: str = "compact", weights: dict[str, Any] | None = None,
              weight_set: str = "", threads: int = 1) -> dict[str, Stage2Variant | str]:
    """Every controller of ``experiment`` resolved (:func:`resolve`): a variant, or why it cannot run."""
    return {name: resolve(c, profile=profile, weights=weights, weight_set=weight_set, threads=threads)
            for name, c in experiment.controllers.items()}
