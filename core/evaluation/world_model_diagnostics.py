"""World-model diagnostics over a matched-branch store (``rodforesight diagnose world-model``).

A branch store (``rodforesight branches``) holds, per panel, the two latest side + wrist label frames, the
K candidate chunks the frozen policy proposed there and the TRUE geometry after every action of every
chunk, rolled out on the physics from the same committed state. Every requested world model predicts
``[K, H + 1, 5]`` from the panel's frames and chunks, and is scored two ways:

* **prediction error** after ``execute`` (4) actions, prediction index ``execute`` against the true
  geometry after action ``execute``: radial error ``‖(Δx, Δz)‖`` (mm) and tilt error ``‖(Δθx, Δθz)‖`` (°),
  MAE and RMSE over the branches valid through that action (transitions converged); overall, per
  material, contact vs free (any contact force in the first ``execute`` actions) and per phase, plus the
  same errors after each action 1..H (a branch counts at action s while it is valid through s);
* **selection**: on panels whose K branches are all valid through ``execute`` actions, the oracle pick
  is :func:`rodforesight.core.policy.select_chunk` applied to the TRUE geometry, the model's pick is the
  selector's (default ``paper``) on its prediction. With ``outcome(c) = φ(c)/tol_φ + r(c)/tol_r`` (true
  tilt error and radial error after ``execute`` actions of candidate c over the Stage 2 success
  tolerances, 2° and 0.5 mm by default), ``regret = outcome(selected) − outcome(oracle)``; the oracle
  follows the paper's lexicographic rule, not the outcome minimum, so a regret can be negative
  (``regret_to_best`` is measured against the outcome minimum instead and is never negative). The "no
  world model" baseline always takes candidate 0. Rates are given on all eligible panels and on the
  *diverse* ones, whose proposals differ by more than :data:`DIVERSE_MIN` (see :func:`action_diversity`).

Every panel's latest frame carries the perception estimate the controller had there (``frame.estimate``),
which ``static``, ``rigid-lever`` and the ``anchored`` model start from. A store without that column
(branched before it existed) gives the TRUE source geometry instead, which favours any model that reads
the estimate over one that sees only the frames (the GRU); the report says which.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rodforesight.core.config import Component, RunConfig, build, versions
from rodforesight.core.data.store import PHASES, SPLITS, DemoStore, DemoView
from rodforesight.core.errors import UserError
from rodforesight.core.geometry import radial_error, tilt_error
from rodforesight.core.policy import Frame, context_for, frames_for, select_chunk
from rodforesight.core.progress import progress_bar
from rodforesight.core.registry import get_registry
from rodforesight.core.rollout.components import create
from rodforesight.core.specs import parse_component
from rodforesight.core.task import ActionBounds, Stage2Spec, TaskSpec

#: A panel is *diverse* when its proposals' mean pairwise action distance (:func:`action_diversity`)
#: exceeds this: the RMS difference per action component over the first ``execute`` actions, each
#: component as a fraction of its Stage 2 bound range (0.10 = a tenth of the range). A fixed constant,
#: the same for every model and every store (on the first 487 panels of the compact policy's branches
#: the quartiles were 0.05, 0.08 and 0.11).
DIVERSE_MIN = 0.10
DEFAULT_MODELS = ("static", "rigid-lever", "gru")
BASELINE = "none (candidate 0)"
ESTIMATE_NOTE = ("Every panel's latest frame carries the perception estimate the controller had there as "
                 "frame.estimate, which static, rigid-lever and anchored start from.")
TRUE_SOURCE_NOTE = ("The branch store holds no perception estimate: every panel's latest frame carries the TRUE "
                    "source geometry as frame.estimate, which the references static and rigid-lever start from. "
                    "This favours them over a model that sees only the frames (gru).")
OUTCOME_FORMULA = ("outcome(c) = tilt_true(c, execute) / success_tilt_deg + radial_true(c, execute) / "
                   "success_radial_mm; regret = outcome(selected) - outcome(oracle), oracle = select_chunk on "
                   "the true geometry; regret_to_best = outcome(selected) - min_c outcome(c)")


@dataclass(frozen=True)
class ModelSpec:
    """A world model to diagnose: its label and registry component, or an instance built by the caller."""

    label: str
    component: dict | None = None  # {"type": NAME, "options": {...}}, built through the registry
    instance: Any = None  # or a ready WorldModel (tests, in-memory models)

    def __post_init__(self) -> None:
        if not self.label:
            raise UserError("a world model to diagnose needs a label")
        if (self.component is None) == (self.instance is None):
            raise UserError(f"world model {self.label!r}: give a component or an instance, not both or neither")


def parse_model_spec(spec: str) -> ModelSpec:
    """A world model from ``[LABEL=]NAME[:k=v,...]``: the paired command's variant syntax for one component
    (:func:`rodforesight.core.specs.parse_component`).

    E.g. ``static``, ``rigid-lever:lever_mm=70``, ``trained=gru:checkpoint=runs/wm/best.safetensors``; the
    label defaults to the spec itself.
    """
    text = spec.strip()
    label, sep, rest = text.partition("=")
    if not sep or ":" in label:
        label, rest = "", text
    if not rest.partition(":")[0].strip():
        raise UserError(f"world model {spec!r} names no world model; expected [LABEL=]NAME[:k=v,...]")
    component = parse_component(rest, f"world model {spec!r}")
    return ModelSpec(label.strip() or rest.strip(), component)


def parse_selector_spec(spec: str) -> dict:
    """A selector component ``{"type", "options"}`` from ``NAME[:k=v,...]``, e.g. ``paper:tol=0.01``."""
    m = parse_model_spec(spec)
    return m.component


# ---------------------------------------------------------------------------------------------- loading
@dataclass
class BranchPanels:
    """The panels of a branch store in memory (canonical order), with each trajectory's case facts."""

    frames: np.ndarray  # uint8 [N, T, 2, H, W]
    actions: np.ndarray  # [N, K, H, 6]
    g: np.ndarray  # [N, 5] true source geometry
    future_g: np.ndarray  # [N, K, H, 5] true geometry after each action
    valid: np.ndarray  # bool [N, K, H]
    contact_n: np.ndarray  # [N, K, H]
    phase: np.ndarray  # int [N] (index into PHASES)
    traj_key: np.ndarray  # object [N]
    traj_index: np.ndarray  # int [N]
    case_id: np.ndarray  # object [N]
    material: np.ndarray  # object [N] ("unknown" when it cannot be recovered)
    lever_mm: np.ndarray  # [N] grasp lever (tip to grasp centre), NaN when unknown
    diameter_mm: np.ndarray  # [N], NaN when unknown
    estimate: np.ndarray | None = None  # [N, 5] the perception estimate at the source (None: not stored)

    def __len__(self) -> int:
        return len(self.g)

    @property
    def true_g(self) -> np.ndarray:
        """The true geometry ``[N, K, H + 1, 5]`` (index 0: the source), the layout of a prediction."""
        k = self.future_g.shape[1]
        src = np.broadcast_to(self.g[:, None, None], (len(self), k, 1, 5))
        return np.concatenate([src, self.future_g], axis=2)

    def valid_through(self, steps: int) -> np.ndarray:
        """bool ``[N, K]``: the branch's first ``steps`` transitions all converged."""
        return self.valid[:, :, :steps].all(axis=-1)

    def frames_of(self, i: int) -> list[Frame]:
        """Panel ``i``'s history as ``branch_job`` builds it; the latest frame carries the stored perception
        estimate, or the TRUE source geometry where the store holds none."""
        frames = [Frame({"side": f[0], "wrist": f[1]}, True) for f in self.frames[i]]
        est = None if self.estimate is None else self.estimate[i]
        src = est if est is not None and np.isfinite(est).all() else self.g[i]
        frames[-1].estimate = np.asarray(src, dtype=float).copy()
        return frames

    @property
    def has_estimates(self) -> bool:
        """Whether every panel carries a stored perception estimate."""
        return self.estimate is not None and bool(np.isfinite(self.estimate).all())


@dataclass
class BranchSet:
    """A loaded split of a branch store: the panels and what was recovered from the store's meta."""

    path: Path
    split: str
    panels: BranchPanels
    task: TaskSpec
    config: RunConfig | None
    notes: list[str]
    meta: dict[str, Any]
    split_panels: int  # panels of the split before ``limit``

    @property
    def stage2(self) -> Stage2Spec:
        """The Stage 2 spec of the run that made the store (default spec when the meta has no config)."""
        return self.task.stage2


def open_branch_store(path: str | Path) -> DemoStore:
    """The branch store at ``path`` (a ``branches`` output folder or the zarr store itself), read-only.

    A missing store, a store that cannot be read and a demonstration store (one candidate per row) are
    errors whose message says which.
    """
    p = Path(path)
    p = p / "branches.zarr" if (p / "branches.zarr").exists() else p
    if not p.exists():
        raise UserError(f"branch store {str(path)!r}: no branch store there (expected DIR/branches.zarr, "
                         "written by `rodforesight branches`)")
    if not (p / "zarr.json").exists():
        raise UserError(f"branch store {str(path)!r}: no branch store there (no branches.zarr and no zarr.json; "
                         "expected the output folder of `rodforesight branches`)")
    store = DemoStore.open(p)
    k = int(store.schema.get("candidates", 1))
    if k < 2:
        store.close()
        raise UserError(f"branch store {str(path)!r} is a demonstration store (candidates={k}), not a matched-branch "
                         "store: make one with `rodforesight branches --data DIR --policy CKPT --out DIR`")
    return store


def _config(meta: dict[str, Any], notes: list[str]) -> RunConfig | None:
    data = meta.get("config")
    if not isinstance(data, dict):
        notes.append("the store's meta has no run config: materials and grasp levers are unknown, default "
                     "Stage 2 spec used")
        return None
    try:
        return build(RunConfig, data)
    except (ValueError, TypeError) as exc:
        notes.append(f"the store's run config could not be rebuilt ({' '.join(str(exc).split())}): materials and "
                     "grasp levers are unknown, default Stage 2 spec used")
        return None


def _case_facts(cfg: RunConfig | None, traj_index: int, case_id: str) -> tuple[str, float, float]:
    """(material, grasp lever mm, diameter mm) of a trajectory, from ``demo_case`` of the store's config;
    ("unknown", NaN, NaN) when the case cannot be recovered (no config, or its id does not match)."""
    from rodforesight.core.data.collect import demo_case

    if cfg is None:
        return "unknown", math.nan, math.nan
    case = demo_case(int(traj_index), cfg.cases, cfg.seed)
    if case.id != case_id:
        return "unknown", math.nan, math.nan
    task = cfg.task if case.diameter_mm == cfg.task.rod.diameter_mm else cfg.task.with_diameter(case.diameter_mm)
    lever = task.rod.length_mm - task.grasp.centre(case.grasp, task.rod)
    return case.material, float(lever), float(case.diameter_mm)


def load_branches(path: str | Path, split: str | None = "val", limit: int | None = None) -> BranchSet:
    """Read one split (``None``: all panels) of a branch store into memory, the first ``limit`` panels in
    canonical order; each trajectory's material and grasp lever come from ``demo_case`` of the store's
    config. An empty selection is an error."""
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise UserError(f"limit={limit!r} must be an integer >= 1")
    if split is not None and split not in SPLITS:
        raise UserError(f"split={split!r} is not allowed; allowed: {', '.join(SPLITS)}")
    store = open_branch_store(path)
    try:
        view = store.view(split=split)
        n_split = len(view)
        if n_split == 0:
            counts = store.counts()["split"]
            have = ", ".join(f"{s} {n}" for s, n in counts.items())
            raise UserError(f"branch store {str(store.path)!r}: split {split!r} has no panels ({have}); "
                             "choose another split")
        view = DemoView(store, view.rows[:limit]).load()
        notes: list[str] = []
        meta = store.meta
        cfg = _config(meta, notes)
        task = cfg.task if cfg is not None else TaskSpec()
        s2 = task.stage2
        k, h = int(store.schema["candidates"]), int(store.schema["horizon"])
        if (s2.proposals, s2.horizon) != (k, h):
            notes.append(f"the store has K={k}, H={h}; its config says proposals={s2.proposals}, "
                         f"horizon={s2.horizon}: the store's shapes are used")
        keys, tidx, cids = view.column("traj_key"), view.column("traj_index"), view.column("case_id")
        facts: dict[str, tuple[str, float, float]] = {}
        for key, ti, cid in zip(keys, tidx, cids, strict=True):
            if key not in facts:
                facts[key] = _case_facts(cfg, int(ti), str(cid))
        unknown = sum(f[0] == "unknown" for f in facts.values())
        if cfg is not None and unknown:
            notes.append(f"{unknown} of {len(facts)} trajectories do not match demo_case of the store's config: "
                         "their material is 'unknown' and rigid-lever uses its default lever")
        f = [facts[key] for key in keys]
        panels = BranchPanels(
            frames=view.column("frames"),
            actions=view.column("actions").astype(float),
            g=view.column("g").astype(float),
            future_g=view.column("future_g").astype(float),
            valid=view.column("action_valid").astype(bool),
            contact_n=view.column("contact_n").astype(float),
            phase=view.column("phase").astype(int),
            traj_key=np.asarray(keys, dtype=object),
            traj_index=np.asarray(tidx, dtype=np.int64),
            case_id=np.asarray(cids, dtype=object),
            material=np.array([x[0] for x in f], dtype=object),
            lever_mm=np.array([x[1] for x in f], dtype=float),
            diameter_mm=np.array([x[2] for x in f], dtype=float),
            estimate=view.column("estimate").astype(float) if "estimate" in store.schema.get(
                "branch_columns", ()) else None,
        )
        if "lever_mm" in store.schema.get("branch_columns", ()):
            stored = view.column("lever_mm").astype(float)
            panels.lever_mm = np.where(np.isfinite(stored), stored, panels.lever_mm)
        keep = {k2: meta[k2] for k2 in ("kind", "demos", "policy", "seed") if k2 in meta}
        if isinstance(meta.get("summary"), dict) and "content_hash" in meta["summary"]:
            keep["content_hash"] = meta["summary"]["content_hash"]
        return BranchSet(store.path, split or "all", panels, task, cfg, notes, keep, n_split)
    finally:
        store.close()


# ---------------------------------------------------------------------------------------------- prediction
def _bar(total: int, desc: str, progress: bool):
    """The diagnostics' bar (:func:`~rodforesight.core.progress.progress_bar`), counting panels."""
    return progress_bar(total=total, desc=desc, enabled=progress, unit="panel")


def build_world_model(spec: ModelSpec) -> Any:
    """The world model of ``spec``: its instance, or built through the registry's ``world_models``."""
    if spec.instance is not None:
        return spec.instance
    comp = build(Component, spec.component, "world_model")
    if comp.type == "none":
        raise UserError(f"world model {spec.label!r}: 'none' predicts nothing; the baseline without a world "
                         "model (candidate 0) is always reported")
    return create("world_models", comp, "world_model", get_registry())


def predict_panels(model: Any, bs: BranchSet, *, label: str = "model", progress: bool = True) -> np.ndarray:
    """Every panel's prediction ``[N, K, H + 1, 5]``; the model is reset per trajectory with the public
    context (task, rod diameter, and the case's grasp lever when known; else the model's own ``lever_mm``,
    as it was built, if it has one)."""
    p = bs.panels
    n, k, h = p.actions.shape[:3]
    out = np.empty((n, k, h + 1, 5))
    own_lever = getattr(model, "lever_mm", None)  # a lever model's own setting, for trajectories of unknown case
    last = None
    with _bar(n, f"predict {label}", progress) as bar:
        for i in range(n):
            if p.traj_key[i] != last:
                last = p.traj_key[i]
                diameter = float(p.diameter_mm[i]) if np.isfinite(p.diameter_mm[i]) else bs.task.rod.diameter_mm
                task = bs.task if diameter == bs.task.rod.diameter_mm else bs.task.with_diameter(diameter)
                context: dict[str, Any] = {"task": task, "diameter_mm": diameter}
                if np.isfinite(p.lever_mm[i]):
                    context["lever_mm"] = float(p.lever_mm[i])
                elif isinstance(own_lever, int | float):
                    context["lever_mm"] = float(own_lever)  # not the previous trajectory's lever
                model.reset(context_for(model, context))
            y = np.asarray(model.predict(frames_for(model, p.frames_of(i)), p.actions[i].copy()), dtype=float)
            if y.shape != (k, h + 1, 5):
                raise UserError(f"world model {label!r} predicted shape {y.shape}, expected {(k, h + 1, 5)}")
            out[i] = y
            bar.update(1)
    return out


# ---------------------------------------------------------------------------------------------- metrics
def component_errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Radial error ``‖(Δx, Δz)‖`` (mm) and tilt error ``‖(Δθx, Δθz)‖`` (°) of predictions ``[..., 5]``."""
    d = np.asarray(pred, dtype=float) - np.asarray(true, dtype=float)
    return radial_error(d), tilt_error(d)


def _num(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def error_stats(radial: np.ndarray, tilt: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """``n``, radial MAE/RMSE (mm) and tilt MAE/RMSE (°) over the ``mask``-ed errors (None when n = 0)."""
    r, t = np.asarray(radial)[mask], np.asarray(tilt)[mask]
    n = int(r.size)
    if n == 0:
        return {"n": 0, "radial_mae": None, "radial_rmse": None, "tilt_mae": None, "tilt_rmse": None}
    return {"n": n, "radial_mae": _num(r.mean()), "radial_rmse": _num(np.sqrt(np.mean(r**2))),
            "tilt_mae": _num(t.mean()), "tilt_rmse": _num(np.sqrt(np.mean(t**2)))}


def prediction_errors(pred: np.ndarray, panels: BranchPanels, execute: int) -> dict[str, Any]:
    """Errors after ``execute`` actions over the branches valid through them: overall, per material,
    contact vs free (any contact force in the first ``execute`` actions) and per phase; ``source``: the
    prediction's index 0 against the true source geometry (all branches)."""
    radial, tilt = component_errors(pred[:, :, execute], panels.future_g[:, :, execute - 1])
    ok = panels.valid_through(execute)
    contact = (panels.contact_n[:, :, :execute] > 0).any(axis=-1)
    mat = np.broadcast_to(panels.material[:, None], ok.shape)
    phase = np.broadcast_to(panels.phase[:, None], ok.shape)
    r0, t0 = component_errors(pred[:, :, 0], panels.true_g[:, :, 0])
    # the action-conditioned part alone: predicted change against true change (source offsets cancel);
    # this is what the selection among candidates of one panel depends on
    rc, tc = component_errors(pred[:, :, execute] - pred[:, :, :1].squeeze(2),
                              panels.future_g[:, :, execute - 1] - panels.true_g[:, :, 0])
    return {
        "change": {"overall": error_stats(rc, tc, ok), "contact": error_stats(rc, tc, ok & contact),
                   "free": error_stats(rc, tc, ok & ~contact)},
        "overall": error_stats(radial, tilt, ok),
        "by_material": {m: error_stats(radial, tilt, ok & (mat == m)) for m in sorted(set(panels.material))},
        "by_contact": {"contact": error_stats(radial, tilt, ok & contact),
                       "free": error_stats(radial, tilt, ok & ~contact)},
        "by_phase": {name: error_stats(radial, tilt, ok & (phase == j)) for j, name in enumerate(PHASES)},
        "source": error_stats(r0, t0, np.ones_like(ok)),
    }


def error_curves(pred: np.ndarray, panels: BranchPanels) -> dict[str, list]:
    """Errors after each action s = 1..H over the branches valid through s (vectorised over all steps)."""
    radial, tilt = component_errors(pred[:, :, 1:], panels.future_g)  # [N, K, H]
    ok = np.logical_and.accumulate(panels.valid, axis=-1)
    n = ok.sum(axis=(0, 1))
    safe = np.maximum(n, 1)

    def masked(x: np.ndarray, power: int) -> np.ndarray:
        return (np.where(ok, x, 0.0) ** power).sum(axis=(0, 1)) / safe

    def listed(a: np.ndarray) -> list[float | None]:
        return [_num(v) if c else None for v, c in zip(a, n, strict=True)]

    return {"step": list(range(1, pred.shape[2])), "n": [int(v) for v in n],
            "radial_mae": listed(masked(radial, 1)), "radial_rmse": listed(np.sqrt(masked(radial, 2))),
            "tilt_mae": listed(masked(tilt, 1)), "tilt_rmse": listed(np.sqrt(masked(tilt, 2)))}


def action_diversity(actions: np.ndarray, bounds: ActionBounds, execute: int) -> np.ndarray:
    """Per panel, the mean over candidate pairs of the RMS difference of their first ``execute`` actions,
    each component as a fraction of its bound range (a degenerate component counts 0): ``[N]`` from
    chunks ``[N, K, H, 6]``. Compared with :data:`DIVERSE_MIN`."""
    a = np.asarray(actions, dtype=float)[:, :, :execute]
    lo, hi = bounds.low_array, bounds.high_array
    span = hi - lo
    u = np.where(span > 0, a / np.where(span > 0, span, 1.0), 0.0)
    n, k = u.shape[:2]
    u = u.reshape(n, k, -1)
    if k < 2:
        return np.zeros(n)
    d = np.sqrt(np.mean((u[:, :, None] - u[:, None]) ** 2, axis=-1))  # [N, K, K]
    i, j = np.triu_indices(k, 1)
    return d[:, i, j].mean(axis=1)


def outcomes(true_g: np.ndarray, stage2: Stage2Spec, execute: int) -> np.ndarray:
    """``[N, K]``: true tilt error / ``success_tilt_deg`` + true radial error / ``success_radial_mm`` after
    ``execute`` actions (true geometry ``[N, K, H + 1, 5]``)."""
    g = np.asarray(true_g)[:, :, execute]
    return tilt_error(g) / stage2.success_tilt_deg + radial_error(g) / stage2.success_radial_mm


def selection_stats(chosen: np.ndarray, oracle: np.ndarray, outcome: np.ndarray, eligible: np.ndarray,
                    diverse: np.ndarray) -> dict[str, Any]:
    """Exact-match rate and mean regret (to the oracle pick and to the best outcome) of per-panel picks,
    over the eligible panels and over the eligible diverse ones."""
    rows = np.arange(len(chosen))
    safe_c, safe_o = np.where(eligible, chosen, 0), np.where(eligible, oracle, 0)
    regret = outcome[rows, safe_c] - outcome[rows, safe_o]
    to_best = outcome[rows, safe_c] - outcome.min(axis=1)
    match = safe_c == safe_o

    def mean(x: np.ndarray, m: np.ndarray) -> float | None:
        return _num(x[m].mean()) if m.any() else None

    div = eligible & diverse
    return {"panels": int(eligible.sum()), "diverse_panels": int(div.sum()),
            "exact_match": mean(match.astype(float), eligible), "regret": mean(regret, eligible),
            "regret_to_best": mean(to_best, eligible), "exact_match_diverse": mean(match.astype(float), div),
            "regret_diverse": mean(regret, div), "regret_to_best_diverse": mean(to_best, div)}


def select_with(selector: Any, pred: np.ndarray, actions: np.ndarray, eligible: np.ndarray, execute: int) -> np.ndarray:
    """The selector's pick on every eligible panel (-1 elsewhere), checked to be a candidate index."""
    k = actions.shape[1]
    out = np.full(len(pred), -1, dtype=np.int64)
    for i in np.flatnonzero(eligible):
        c = int(selector.select(pred[i], actions[i], execute))
        if not 0 <= c < k:
            raise UserError(f"the selector picked candidate {c}; expected 0..{k - 1}")
        out[i] = c
    return out


# ---------------------------------------------------------------------------------------------- the run
def diagnose_world_models(branches: str | Path, models: Sequence[ModelSpec], out: str | Path | None = None, *,
                          split: str | None = "val", limit: int | None = None, selector: dict | None = None,
                          execute: int | None = None, progress: bool = True, plots: bool = True) -> dict[str, Any]:
    """Prediction and selection diagnostics of ``models`` on a branch store (see the module docstring).

    Writes ``diagnostics.json``, ``diagnostics.md`` and, with matplotlib, ``error_vs_step.png`` and
    ``panels.png`` into ``out`` when given; returns the report (the JSON's content). The selector and every
    model are built before the branch store's panels are read, so one that cannot be built stops the run at once.
    """
    labels = [m.label for m in models]
    if not models:
        raise UserError("name at least one world model to diagnose")
    if len(set(labels)) != len(labels):
        raise UserError(f"world model labels must be unique, got {labels}; name them LABEL=SPEC")
    if BASELINE in labels:
        raise UserError(f"{BASELINE!r} is the baseline's label; choose another")
    selector = dict(selector or {"type": "paper", "options": {}})
    open_branch_store(branches).close()  # a missing or foreign store is named before any model loads
    sel = create("selectors", build(Component, selector, "selector"), "selector", get_registry())
    built = []  # every model first: one whose weights cannot load stops the run before any prediction
    for spec in models:
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model = build_world_model(spec)
        built.append((spec, model, list(caught), time.perf_counter() - t0))
    bs = load_branches(branches, split, limit)
    p, s2 = bs.panels, bs.stage2
    k, h = p.actions.shape[1:3]
    execute = s2.execute if execute is None else int(execute)
    if not 1 <= execute <= h:
        raise UserError(f"execute={execute} must lie in [1, horizon={h}]")
    true = p.true_g
    eligible = p.valid_through(execute).all(axis=1)
    oracle = np.full(len(p), -1, dtype=np.int64)
    for i in np.flatnonzero(eligible):
        oracle[i] = select_chunk(true[i], execute)
    outcome = outcomes(true, s2, execute)
    diversity = action_diversity(p.actions, s2.bounds, execute)
    diverse = diversity > DIVERSE_MIN

    report: dict[str, Any] = {
        "kind": "world-model diagnostics",
        "inputs": {"branches": str(bs.path), "split": bs.split, "limit": limit, "panels": len(p),
                   "split_panels": bs.split_panels, "trajectories": len(set(p.traj_key)), "candidates": int(k),
                   "horizon": int(h), "execute": execute, "selector": selector,
                   "world_models": [{"label": m.label, "component": m.component,
                                     "instance": None if m.instance is None else type(m.instance).__name__}
                                    for m in models],
                   "store": bs.meta, "config_recovered": bs.config is not None,
                   "tolerances": {"radial_mm": s2.success_radial_mm, "tilt_deg": s2.success_tilt_deg},
                   "diverse_min": DIVERSE_MIN},
        "versions": versions(),
        "notes": [ESTIMATE_NOTE if p.has_estimates else TRUE_SOURCE_NOTE, *bs.notes],
        "outcome": OUTCOME_FORMULA,
        "panels": {"by_material": {m: int((p.material == m).sum()) for m in sorted(set(p.material))},
                   "by_phase": {name: int((p.phase == j).sum()) for j, name in enumerate(PHASES)},
                   "lever_known": int(np.isfinite(p.lever_mm).sum()),
                   "eligible_for_selection": int(eligible.sum()), "diverse": int((eligible & diverse).sum()),
                   "action_diversity": {"median": _num(np.median(diversity)), "min": _num(diversity.min()),
                                        "max": _num(diversity.max())}},
        "models": {},
        "prediction": {},
        "curves": {},
        "selection": {BASELINE: selection_stats(np.where(eligible, 0, -1), oracle, outcome, eligible, diverse)},
    }
    preds: dict[str, np.ndarray] = {}
    for spec, model, caught, build_s in built:
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as more:
            warnings.simplefilter("always")
            pred = predict_panels(model, bs, label=spec.label, progress=progress)
        preds[spec.label] = pred
        picks = select_with(sel, pred, p.actions, eligible, execute)
        report["models"][spec.label] = {
            "component": spec.component, "class": type(model).__name__,
            "privileged": bool(getattr(model, "privileged", False) is True),
            "warnings": sorted({str(w.message) for w in caught + list(more)}),
            "nonfinite_predictions": int((~np.isfinite(pred)).any(axis=(2, 3)).sum()),
            "wall_s": round(build_s + time.perf_counter() - t0, 3),
        }
        report["prediction"][spec.label] = prediction_errors(pred, p, execute)
        report["curves"][spec.label] = error_curves(pred, p)
        report["selection"][spec.label] = selection_stats(picks, oracle, outcome, eligible, diverse)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        report["plots"] = _plots(report, preds, p, oracle, eligible, out) if plots else {"skipped": "not asked"}
        (out / "diagnostics.json").write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
        (out / "diagnostics.md").write_text(diagnostics_markdown(report))
    return report


# ---------------------------------------------------------------------------------------------- output
def _f(v: float | None, nd: int = 3) -> str:
    return "–" if v is None else f"{v:.{nd}f}"


def _error_rows(name: str, groups: dict[str, dict[str, Any]], what: str) -> list[str]:
    lines = [f"| model | {what} | n | radial MAE (mm) | radial RMSE (mm) | tilt MAE (°) | tilt RMSE (°) |",
             "|---|---|---:|---:|---:|---:|---:|"]
    return lines + [f"| {name} | {g} | {s['n']} | {_f(s['radial_mae'])} | {_f(s['radial_rmse'])} | "
                    f"{_f(s['tilt_mae'])} | {_f(s['tilt_rmse'])} |" for g, s in groups.items() if s["n"]]


def diagnostics_markdown(report: dict[str, Any]) -> str:
    """The report as Markdown: prediction tables (overall, per material, contact/free, phase, source) and
    the selection table."""
    inp = report["inputs"]
    e = inp["execute"]
    lines = [f"# World-model diagnostics ({inp['split']} split)", "",
             f"Branch store `{inp['branches']}`: {inp['panels']} panels of {inp['split_panels']} in the split, "
             f"{inp['trajectories']} trajectories, K = {inp['candidates']}, H = {inp['horizon']}; errors after "
             f"{e} actions; selector `{inp['selector']['type']}`.", ""]
    lines += [f"- {n}" for n in report["notes"]] + [""]
    pred = report["prediction"]
    lines += [f"## Prediction error after {e} actions", "",
              "| model | n | radial MAE (mm) | radial RMSE (mm) | tilt MAE (°) | tilt RMSE (°) |",
              "|---|---:|---:|---:|---:|---:|"]
    for name, r in pred.items():
        s = r["overall"]
        lines.append(f"| {name} | {s['n']} | {_f(s['radial_mae'])} | {_f(s['radial_rmse'])} | {_f(s['tilt_mae'])} | "
                     f"{_f(s['tilt_rmse'])} |")
    lines += ["", f"### Change after {e} actions (predicted minus predicted source against true minus true source)",
              "", "What the choice among one panel's candidates depends on: a common offset of the source estimate "
              "cancels.", "",
              "| model | states | n | radial MAE (mm) | radial RMSE (mm) | tilt MAE (°) | tilt RMSE (°) |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for name, r in pred.items():
        for where in ("overall", "contact", "free"):
            c = r.get("change", {}).get(where)
            if c:
                lines.append(f"| {name} | {where} | {c['n']} | {_f(c['radial_mae'])} | {_f(c['radial_rmse'])} | "
                             f"{_f(c['tilt_mae'])} | {_f(c['tilt_rmse'])} |")
    for key, what, title in (("by_material", "material", "Per material"),
                             ("by_contact", "contact", "Contact vs free (contact force in the first actions)"),
                             ("by_phase", "phase", "Per phase"),
                             ("source", None, "Current geometry (prediction index 0 vs the true source)")):
        lines += ["", f"### {title}", ""]
        rows: list[str] = []
        for name, r in pred.items():
            groups = {"source": r[key]} if what is None else r[key]
            table = _error_rows(name, groups, what or "at")
            rows += table[2:] if rows else table
        lines += rows
    lines += ["", f"## Selection (panels whose {inp['candidates']} branches are all valid through {e} actions)", "",
              "| model | exact match | regret all | regret diverse | regret to best | panels (diverse) |",
              "|---|---:|---:|---:|---:|---:|"]
    for name, s in report["selection"].items():
        em = "–" if s["exact_match"] is None else f"{100 * s['exact_match']:.1f}%"
        lines.append(f"| {name} | {em} | {_f(s['regret'])} | {_f(s['regret_diverse'])} | {_f(s['regret_to_best'])} | "
                     f"{s['panels']} ({s['diverse_panels']}) |")
    lines += ["", f"Outcome and regret: {report['outcome']} (tolerances {inp['tolerances']['radial_mm']} mm, "
              f"{inp['tolerances']['tilt_deg']}°). Diverse: mean pairwise action distance of the first {e} actions "
              f"(RMS per component, as a fraction of the Stage 2 bound range) > {inp['diverse_min']}.", ""]
    warned = {n: m["warnings"] for n, m in report["models"].items() if m["warnings"]}
    for name, msgs in warned.items():
        lines += [f"Warnings of {name}: " + "; ".join(msgs), ""]
    plots = report.get("plots", {})
    if plots.get("files"):
        lines += [f"![{Path(f).stem}]({f})" for f in plots["files"]] + [""]
    elif plots.get("skipped"):
        lines += [f"Plots skipped: {plots['skipped']}.", ""]
    return "\n".join(lines)


def _plots(report: dict[str, Any], preds: dict[str, np.ndarray], panels: BranchPanels, oracle: np.ndarray,
           eligible: np.ndarray, out: Path, n_panels: int = 3) -> dict[str, Any]:
    """``error_vs_step.png`` (MAE after each action per model) and ``panels.png`` (true and predicted radial
    and tilt error over the horizon of the oracle's candidate on a few evenly spaced eligible panels)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return {"skipped": "matplotlib is not installed"}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, c in report["curves"].items():
        steps = c["step"]
        for ax, key in zip(axes, ("radial_mae", "tilt_mae"), strict=True):
            ax.plot(steps, [np.nan if v is None else v for v in c[key]], "o-", ms=3, label=name)
    for ax, unit in zip(axes, ("radial MAE (mm)", "tilt MAE (°)"), strict=True):
        ax.axvline(report["inputs"]["execute"], color="grey", ls=":", lw=1)
        ax.set_xlabel("actions executed")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"prediction error vs step ({report['inputs']['split']}, {report['inputs']['panels']} panels)")
    fig.tight_layout()
    fig.savefig(out / "error_vs_step.png", dpi=100)
    plt.close(fig)
    files = ["error_vs_step.png"]
    idx = np.flatnonzero(eligible)
    if idx.size:
        chosen = idx[np.unique(np.linspace(0, idx.size - 1, min(n_panels, idx.size)).round().astype(int))]
        true = panels.true_g
        fig, axes = plt.subplots(len(chosen), 2, figsize=(10, 2.8 * len(chosen)), squeeze=False)
        for row, i in enumerate(chosen):
            c = int(oracle[i])
            steps = np.arange(true.shape[2])
            for ax, fn, unit in zip(axes[row], (radial_error, tilt_error), ("radial error (mm)", "tilt error (°)"),
                                    strict=True):
                ax.plot(steps, fn(true[i, c]), "k-", lw=2, label="true")
                for name, pred in preds.items():
                    ax.plot(steps, fn(pred[i, c]), "--", label=name)
                ax.set_ylabel(unit)
                ax.set_title(f"{panels.case_id[i]} ({panels.material[i]}, {PHASES[panels.phase[i]]}), candidate {c}",
                             fontsize=9)
                ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel("actions executed")
        fig.tight_layout()
        fig.savefig(out / "panels.png", dpi=100)
        plt.close(fig)
        files.append("panels.png")
    return {"files": files}


__all__ = [
    "BASELINE",
    "DEFAULT_MODELS",
    "DIVERSE_MIN",
    "BranchPanels",
    "BranchSet",
    "ModelSpec",
    "action_diversity",
    "build_world_model",
    "component_errors",
    "diagnose_world_models",
    "diagnostics_markdown",
    "error_curves",
    "error_stats",
    "load_branches",
    "open_branch_store",
    "outcomes",
    "parse_model_spec",
    "parse_selector_spec",
    "predict_panels",
    "prediction_errors",
    "select_with",
    "selection_stats",
]
