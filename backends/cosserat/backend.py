"""CosseratBackend: the native reference physics behind the RodBackend interface.

One control applies the gripper motion linearly over ``dt`` in backward-Euler substeps; each substep is
a Newton solve for all free nodes with the grasp band prescribed. A substep that does not converge is
halved (adaptive step reduction, up to ``max_halvings`` times); the control commits only when every
substep converged, otherwise the input state is returned with ``StepInfo(converged=False, reason)``.

With a force-limited robot (``task.robot.mode = "limited"``) a substep whose grasp reaction would pass the
robot's force or torque limit is cut where the limit is reached (:mod:`rodforesight.core.physics.limit`):
that state is committed as the end of the control (the arm stalls there; the clock runs to the end of the
interval) and the step converges with ``StepInfo.limited`` set. By induction no committed state of a
limited run carries a grasp reaction above the limits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from rodforesight.core.errors import UserError

from ...core.backend import Capabilities, RodBackend, StaticsProblem, StaticsResult, StepInfo
from ...core.cases import InsertionCase
from ...core.geometry import Geometry, frame_from_tangent, g_from_tip, straight_pose
from ...core.physics.limit import limit_reason, stall_fraction
from ...core.task import TaskSpec
from .assembly import History, Loads, RodModel
from .config import CosseratOptions
from .contact import HoleGeometry
from .kinematics import expm
from .reaction import grasp_wrench
from .solver import committed_rates, compiled_supported, newton, newton_compiled


@dataclass
class CosseratState:
    """A committed rod state (SI units inside): everything the next control needs, nothing shared."""

    x: np.ndarray  # [n, 3] m, hole frame
    R: np.ndarray  # [n, 3, 3] section frames (body +y = rod axis)
    v: np.ndarray  # [n, 3] m/s
    w: np.ndarray  # [n, 3] rad/s, spatial
    eps_p: np.ndarray  # [E, fibres] plastic strain
    stretch: np.ndarray  # [S, 3] friction spring stretch of each contact point, m
    normal_lag: np.ndarray  # [S] normal force of the last committed substep, N
    slipping: np.ndarray  # [S] bool, sliding at the last committed substep
    gripper_pos: np.ndarray  # [3] m, band centre
    gripper_R: np.ndarray  # [3, 3]
    band_nodes: np.ndarray  # [k] int, nodes held by the gripper
    band_offset: np.ndarray  # [k, 3] node positions in the gripper frame, m
    band_frames: np.ndarray  # [k, 3, 3] node frames relative to the gripper frame
    material: str
    diameter_mm: float
    time: float = 0.0
    case_id: str = ""
    grasp_force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N the grasp applies, last substep
    grasp_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N·m about the band centre

    def copy(self) -> CosseratState:
        """A deep, independent copy."""
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            kw[f.name] = v.copy() if isinstance(v, np.ndarray) else v
        return CosseratState(**kw)

    @property
    def key(self) -> tuple[str, float]:
        """Which rod model this state belongs to."""
        return (self.material, float(self.diameter_mm))


def _stack(states: Sequence[CosseratState]) -> History:
    return History(
        *(
            np.stack([getattr(s, f) for s in states])
            for f in ("x", "R", "v", "w", "eps_p", "stretch", "normal_lag", "slipping")
        )
    )


class CosseratBackend(RodBackend):
    """Geometrically exact Cosserat rod with fibre elastoplasticity, barrier contact and friction."""

    name = "cosserat"
    capabilities = Capabilities(
        statics=True, plasticity=True, barrier_contact=True, friction=True, batch=True, exact_copy=True,
        force_limit=True,
    )

    def __init__(self, task: TaskSpec | None = None, **options) -> None:
        super().__init__(task)
        self.options = CosseratOptions.from_dict(options)
        self._models: dict[tuple[str, float], RodModel] = {}

    # ------------------------------------------------------------------ setup
    @property
    def elements(self) -> int:
        """Number of rod elements."""
        return self.options.elements or self.task.rod.elements

    def model(self, material: str, diameter_mm: float) -> RodModel:
        """The (cached) discrete rod for a material and diameter in this task's holder."""
        key = (material, float(diameter_mm))
        if key not in self._models:
            t, o = self.task, self.options
            if t.hole.entry_chamfer_mm != 0.0:
                raise UserError(
                    f"hole.entry_chamfer_mm={t.hole.entry_chamfer_mm!r}: the cosserat backend models a sharp entry "
                    "edge only; allowed: 0.0"
                )
            L = t.rod.length_mm * 1e-3
            r = 0.5e-3 * diameter_mm
            hole = (
                HoleGeometry(
                    0.5e-3 * t.hole.diameter_mm(diameter_mm),
                    t.hole.depth_mm * 1e-3,
                    t.hole.holder_half_width_mm * 1e-3,
                    r,
                )
                if o.contact
                else None
            )
            self._models[key] = RodModel(
                t.material(material),
                L,
                r,
                np.linspace(0.0, L, self.elements + 1),
                hole,
                contact_k=t.contact.stiffness_n_per_m,
                activation_m=t.contact.activation_mm * 1e-3,
                friction_k=o.friction_stiffness_n_per_m,
                mu_s=t.contact.mu_static,
                mu_d=t.contact.mu_dynamic,
                friction=o.friction,
                samples=o.contact_samples,
                rings=o.fibre_rings,
                sectors=o.fibre_sectors,
                plastic=o.plasticity,
                gravity=t.gravity_mps2 if o.gravity else (0.0, 0.0, 0.0),
                damping=o.mass_damping_per_s,
                end="hemisphere" if t.rod.end.shape == "hemisphere" else "flat",
                edge_radius_m=t.rod.end.rim_radius_mm() * 1e-3,
            )
        return self._models[key]

    def reset(self, case: InsertionCase) -> CosseratState:
        """The straight, unstrained rod at rest at the case's initial distal geometry."""
        model = self.model(case.material, case.diameter_mm)
        L_mm = self.task.rod.length_mm
        pose = straight_pose(case.initial_g, L_mm)
        x = pose.point(model.s * 1e3) * 1e-3
        Rn = frame_from_tangent(pose.axis)
        R = np.tile(Rn, (model.n, 1, 1))
        s0, s1 = self.task.grasp.band(case.grasp, self.task.rod)
        band = np.nonzero((model.s * 1e3 >= s0 - 1e-6) & (model.s * 1e3 <= s1 + 1e-6))[0]
        if len(band) < 2:
            raise UserError(f"grasp band [{s0}, {s1}] mm holds fewer than 2 nodes at {self.elements} elements")
        c = pose.point(self.task.grasp.centre(case.grasp, self.task.rod)) * 1e-3
        off = (x[band] - c) @ Rn
        frames = np.tile(np.eye(3), (len(band), 1, 1))
        n, S = model.n, model.S
        return CosseratState(
            x,
            R,
            np.zeros((n, 3)),
            np.zeros((n, 3)),
            np.zeros((model.E, model.nf)),
            np.zeros((S, 3)),
            np.zeros(S),
            np.zeros(S, bool),
            c,
            Rn.copy(),
            band,
            off,
            frames,
            case.material,
            float(case.diameter_mm),
            0.0,
            case.id,
        )

    # ------------------------------------------------------------------ stepping
    def _check_action(self, action) -> str | None:
        a = np.asarray(action, dtype=float)
        if a.shape != (6,):
            raise UserError(f"action must have shape (6,) [dx, dy, dz (mm), rx, ry, rz (deg)], got {a.shape}")
        if not np.all(np.isfinite(a)):
            return f"non-finite action {a.tolist()}"  # RodBackend contract: a recorded failure
        o = self.options
        if np.linalg.norm(a[:3]) > o.max_translation_mm or np.linalg.norm(a[3:]) > o.max_rotation_deg:
            return (
                f"action {a.tolist()} exceeds the per-control limit of {o.max_translation_mm} mm / "
                f"{o.max_rotation_deg} deg (cosserat.max_translation_mm / max_rotation_deg)"
            )
        return None

    def _substeps(self, a: np.ndarray) -> int:
        return max(
            self.options.substeps,
            math.ceil(np.linalg.norm(a[:3]) / 2.0),
            math.ceil(np.linalg.norm(a[3:]) / 3.0),
        )

    def step(self, state: CosseratState, action: np.ndarray, dt: float = 0.05) -> tuple[CosseratState, StepInfo]:
        """One control interval with adaptive substep halving; ``state`` is never modified."""
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise UserError(f"dt={dt!r} must be a positive finite number of seconds")
        bad = self._check_action(action)
        if bad:
            return state, StepInfo(False, 0, 0, reason=bad)
        a = np.asarray(action, dtype=float)
        model = self.model(*state.key)
        robot = self.task.robot
        limited = robot.limited and model.hole is not None
        base = self._substeps(a)
        frac_done, h = 0.0, 1.0 / base
        min_h = h / 2**self.options.max_halvings
        cur = state
        subs, iters, halvings = 0, 0, 0
        last, stop = None, None  # stop: (executed fraction, binding limit) once the arm stalled
        while frac_done < 1.0 - 1e-12:
            h = min(h, 1.0 - frac_done)
            out = self._substep_batch(model, [cur], a[None], frac_done, frac_done + h, dt * h)
            iters += out[0][2]
            if out[0][0] is None:
                if h <= min_h * (1 + 1e-9):
                    return state, StepInfo(
                        False,
                        subs,
                        iters,
                        reason=f"{out[0][1]} (after {halvings} step reductions, substep {h * dt:.3g} s)",
                        extras={"halvings": halvings},
                    )
                h *= 0.5
                halvings += 1
                continue
            new, diag = out[0][0], out[0][1]
            if limited and self._past_limit(cur, new):
                f_stop, cut, cut_diag, it, subs_cut = self._cut(model, cur, a, frac_done, frac_done + h, dt)
                iters += it
                subs += subs_cut
                binding = robot.binding(np.linalg.norm(new.grasp_force), np.linalg.norm(new.grasp_torque))
                stop = (f_stop, binding)
                if subs_cut:
                    cur, last = cut, cut_diag
                elif last is None:  # stalled at the control's start: its committed contact, the tried gap
                    last = {"contact_force": -cur.grasp_force, "contact_count": int(np.sum(cur.normal_lag > 0)),
                            "fn": cur.normal_lag, "min_gap": diag.get("min_gap", np.inf)}
                cur = cur.copy() if cur is state else cur
                cur.time = state.time + dt  # the arm stands where it stalled until the interval ends
                break
            cur, last = new, diag
            frac_done += h
            subs += 1
            h = min(2 * h, 1.0 / base)
        return cur, self._info(True, subs, iters, last, halvings, cur, a, stop)

    def _past_limit(self, before: CosseratState, after: CosseratState) -> bool:
        """Whether a substep drove the grasp reaction past the robot's limits (or, from a start already past
        them, further past)."""
        r = self.task.robot
        r0 = r.ratio(np.linalg.norm(before.grasp_force), np.linalg.norm(before.grasp_torque))
        r1 = r.ratio(np.linalg.norm(after.grasp_force), np.linalg.norm(after.grasp_torque))
        return r1 > max(1.0, r0)

    def _cut(self, model: RodModel, start: CosseratState, motion: np.ndarray, f0: float, f1: float, dt: float):
        """The substep over [f0, f1] cut where the grasp reaction reaches the limit
        (:func:`~rodforesight.core.physics.limit.stall_fraction`).

        Returns (executed fraction, its state, its diagnostics, Newton iterations, substeps committed: 1, or 0
        when the arm stalls at ``f0`` itself)."""
        r = self.task.robot
        r0 = r.ratio(np.linalg.norm(start.grasp_force), np.linalg.norm(start.grasp_torque))
        target = max(1.0, r0)
        if r0 >= target * (1.0 - r.limit_tolerance):  # already at the limit: the arm does not move on
            return f0, start, {}, 0, 0

        def trial(f: float):
            out = self._substep_batch(model, [start], motion[None], f0, f, dt * (f - f0))[0]
            if out[0] is None:
                return None, out[2]
            s = out[0]
            return (r.ratio(np.linalg.norm(s.grasp_force), np.linalg.norm(s.grasp_torque)), (s, out[1])), out[2]

        f, hit, iters = stall_fraction(trial, f0, f1, target, r.limit_tolerance)
        if hit is None:
            return f0, start, {}, iters, 0
        return f, hit[0], hit[1], iters, 1

    def step_batch(
        self, states: Sequence[CosseratState], actions: np.ndarray, dt: float = 0.05
    ) -> list[tuple[CosseratState, StepInfo]]:
        """Step independent states together: one block-diagonal banded solve per Newton iteration.

        Members share the substep schedule; a member that fails, or whose grasp reaction passes the robot's
        limits, is redone alone (:meth:`step`: step reduction, the cut at the limit).
        """
        actions = np.asarray(actions, dtype=float)
        if actions.ndim != 2 or actions.shape[1] != 6 or len(states) != len(actions):
            raise UserError(f"{len(states)} states need actions of shape ({len(states)}, 6), got {actions.shape}")
        results: list = [None] * len(states)
        groups: dict = {}
        for i, (s, a) in enumerate(zip(states, actions, strict=True)):
            if self._check_action(a) is not None:
                results[i] = self.step(s, a, dt)
            else:
                groups.setdefault((s.key, self._substeps(a)), []).append(i)
        for (key, base), idx in groups.items():
            model = self.model(*key)
            limited = self.task.robot.limited and model.hole is not None
            cur = [states[i] for i in idx]
            iters = np.zeros(len(idx), int)
            alive = list(range(len(idx)))
            lasts: list = [None] * len(idx)
            for k in range(base):
                out = self._substep_batch(
                    model,
                    [cur[j] for j in alive],
                    actions[[idx[j] for j in alive]],
                    k / base,
                    (k + 1) / base,
                    dt / base,
                )
                keep = []
                for j, (new, last, it) in zip(alive, out, strict=True):
                    iters[j] += it
                    if new is None or (limited and self._past_limit(cur[j], new)):
                        continue
                    cur[j], lasts[j] = new, last
                    keep.append(j)
                alive = keep
                if not alive:
                    break
            for j, i in enumerate(idx):
                if j in alive:
                    results[i] = (cur[j], self._info(True, base, int(iters[j]), lasts[j], 0, cur[j], actions[i]))
                else:
                    results[i] = self.step(states[i], actions[i], dt)
        return results

    def _substep_batch(
        self,
        model: RodModel,
        states: list[CosseratState],
        actions: np.ndarray,
        f0: float,
        f1: float,
        h: float,
    ):
        """Advance each state over the action fraction [f0, f1] in one backward-Euler substep of h seconds.

        Returns per member (new state or None, diagnostics or reason, Newton iterations).
        """
        hist = _stack(states)
        b = len(states)
        dp = actions[:, :3] * 1e-3
        dr = np.radians(actions[:, 3:])
        # the states hold the gripper at f0; it moves linearly in position and rotation vector to f1
        cs = np.stack([s.gripper_pos for s in states])
        Rg0 = np.stack([s.gripper_R for s in states])
        inc = expm(dr * (f1 - f0))  # incremental gripper rotation over the substep
        ce = cs + (f1 - f0) * dp
        Rge = inc @ Rg0
        fixed = np.zeros((b, model.n), bool)
        for i, s in enumerate(states):
            fixed[i, s.band_nodes] = True
        # start: the rod following the gripper rigidly (exact in free motion); a rod in contact, or one
        # that the rigid motion would push into the holder, starts from its committed state instead and
        # Newton carries the band to the gripper (its first iteration is the consistent predictor)
        xr = ce[:, None] + np.einsum("bij,bnj->bni", inc, hist.x - cs[:, None])
        Rr = inc[:, None] @ hist.R
        for i, s in enumerate(states):
            xr[i, s.band_nodes] = ce[i] + s.band_offset @ Rge[i].T
            Rr[i, s.band_nodes] = Rge[i] @ s.band_frames
        loads = Loads(fixed)
        contact = np.any(hist.normal_lag > 0, -1) if model.hole is not None else np.zeros(b, bool)
        rigid = ~contact
        kw = dict(x_target=xr, R_target=Rr)
        if compiled_supported(model, h, loads):
            solve = newton_compiled  # the rigid start's feasibility is checked inside the compiled solve
            kw["fallback"] = rigid if model.hole is not None else np.zeros(b, bool)
            kw["threads"] = self.options.batch_threads
        else:
            solve = newton
            if model.hole is not None and np.any(rigid):
                sub = np.nonzero(rigid)[0]
                feas = model.evaluate(xr[sub], Rr[sub], hist.take(sub), Loads(fixed[sub]), h, tangent=False)[2]
                rigid[sub] = feas["feasible"]
        x0 = np.where(rigid[:, None, None], xr, hist.x)
        R0 = np.where(rigid[:, None, None, None], Rr, hist.R)
        out = solve(model, x0, R0, hist, loads, h, self.options.max_newton, self.options.force_tol_n, **kw)
        ok = out.converged & np.all(np.isfinite(out.x), (1, 2)) & np.all(np.isfinite(out.R), (1, 2, 3))
        v_all, w_all, fr_all = committed_rates(model, hist, out, h)
        res = []
        for i, s in enumerate(states):
            if not out.converged[i]:
                reason = out.reason[i]
                if reason and "initial configuration penetrates" in reason:
                    reason = "the gripper drives the rod into the holder (grasp band or its element penetrates)"
                res.append((None, reason, int(out.iterations[i])))
                continue
            if not ok[i]:
                res.append((None, "non-finite configuration", int(out.iterations[i])))
                continue
            n = s.copy()
            n.v, n.w = v_all[i].copy(), w_all[i].copy()
            n.x, n.R = out.x[i].copy(), out.R[i].copy()
            n.eps_p = out.info["eps_p"][i].copy()
            if model.hole is not None:
                n.stretch, n.normal_lag, n.slipping = (fr_all[0][i].copy(), fr_all[1][i].copy(), fr_all[2][i].copy())
            n.gripper_pos, n.gripper_R = ce[i].copy(), Rge[i].copy()
            n.grasp_force, n.grasp_torque = grasp_wrench(out.info, i, ce[i]) if model.hole is not None else (
                np.zeros(3), np.zeros(3))
            n.time = s.time + h
            diag = {
                k: (v[i] if isinstance(v, np.ndarray) and v.shape[:1] == (b,) else v)
                for k, v in out.info.items()
                if k in ("min_gap", "contact_force", "contact_count", "fn", "sliding")
            }
            res.append((n, diag, int(out.iterations[i])))
        return res

    def _info(self, ok: bool, subs: int, iters: int, last: dict | None, halvings: int, state: CosseratState,
              action: np.ndarray, stop: tuple[float, str] | None = None) -> StepInfo:
        last = last or {}
        fn = last.get("fn")
        force, torque = float(np.linalg.norm(state.grasp_force)), float(np.linalg.norm(state.grasp_torque))
        fraction, limit = (1.0, None) if stop is None else stop
        extras, reason = {}, None
        if stop is not None:
            r = self.task.robot
            extras = {
                "lag_mm": float((1.0 - fraction) * np.linalg.norm(action[:3])),
                "lag_deg": float((1.0 - fraction) * np.linalg.norm(action[3:])),
            }
            reason = limit_reason(r, limit, fraction)
        return StepInfo(
            ok,
            subs,
            iters,
            contact_force_n=np.asarray(last.get("contact_force", np.zeros(3)), float).copy(),
            contact_count=int(last.get("contact_count", 0)),
            min_gap_mm=float(last.get("min_gap", np.inf)) * 1e3,
            reason=reason,
            extras={
                "halvings": halvings,
                "max_normal_force_n": float(np.max(fn)) if fn is not None and len(fn) else 0.0,
                "sliding_points": int(np.sum(last["sliding"])) if "sliding" in last else 0,
                **extras,
            },
            limited=limit,
            executed_fraction=float(fraction),
            grasp_force_n=force,
            grasp_torque_nm=torque,
        )

    # ------------------------------------------------------------------ outputs
    def geometry(self, state: CosseratState) -> Geometry:
        """Distal geometry g (tip position, tangent of the distal section) and the centreline, mm."""
        tip = state.x[-1] * 1e3
        t = state.R[-1][:, 1]
        return Geometry(
            g_from_tip(tip, t),
            state.x * 1e3,
            0.5 * state.diameter_mm,
            state.gripper_pos * 1e3,
            state.gripper_R.copy(),
            state.time,
            extras={"max_plastic_strain": float(np.abs(state.eps_p).max()) if state.eps_p.size else 0.0},
        )

    def statics(self, problem: StaticsProblem) -> StaticsResult:
        """Cantilever equilibrium (clamp over [0, clamp], free length = length − clamp)."""
        from .statics import solve_statics

        return solve_statics(problem, self.options)[0]

    def verification_cases(self) -> dict:
        """Cosserat-specific verification cases (plasticity, vibration, contact and friction)."""
        from .verification import CASES

        return {name: (lambda fn=fn: fn(self.options)) for name, fn in CASES.items()}

    def describe(self) -> dict:
        """Name, capabilities and solver options."""
        d = super().describe()
        d["options"] = {f.name: getattr(self.options, f.name) for f in fields(self.options)}
        d["friction"] = (
            "Coulomb, elastoplastic tangential spring with its stretch in the state; normal force "
            "lagged by one substep; static 0.20 bounds stick, sliding force at 0.15"
        )
        d["contact"] = (
            f"log barrier, k_c {self.task.contact.stiffness_n_per_m} N/m, activation "
            f"{self.task.contact.activation_mm} mm of surface gap"
        )
        end = self.task.rod.end
        d["rod_end"] = (
            "hemisphere of the rod radius on the distal node"
            if end.shape == "hemisphere"
            else f"{end.shape}: flat end face, rim rounded {end.rim_radius_mm():g} mm (rigid end body on the distal "
            "node; 32 rim + 128 entry-edge contact points, barrier and lagged friction)"
        )
        return d
