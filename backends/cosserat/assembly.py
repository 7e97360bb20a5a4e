"""The discrete rod: element forces and tangents, inertia, contact, and the banded system of a batch.

Unknowns per node: position r (3) and a spatial rotation increment θ (3), ordered node by node, so an
element couples 12 consecutive unknowns and the global matrix is banded (half bandwidth 11). A batch of
independent states is a block-diagonal system with the same bandwidth, solved in one banded call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rodforesight.core.errors import UserError

from ...core.materials import Material
from .contact import HoleGeometry, contact_forces, edge_closest, edge_gap, surface_gap
from .kernels import END_POINTS, band_matrix, contact, elements, end_contact, inertia
from .kinematics import element_strain, expm, logm, strain_matrix
from .section import SectionLaw

BW = 11  # half bandwidth of the nodal ordering


@dataclass
class Loads:
    """Per-member loads and constraints of one solve (arrays with a leading batch axis)."""

    fixed: np.ndarray  # [b, n_nodes] bool: node fully prescribed (position and rotation)
    tip_force: np.ndarray | None = None  # [b, 3] N, dead load at the distal node
    tip_moment: np.ndarray | None = None  # [b, 3] N·m, dead spatial moment at the distal node
    load_factor: np.ndarray | None = None  # [b] scales tip loads and gravity (statics load steps)
    node_force: np.ndarray | None = None  # [b, n, 3] N, dead nodal forces (not scaled)


@dataclass
class History:
    """Committed quantities a backward-Euler substep starts from (leading batch axis)."""

    x: np.ndarray  # [b, n, 3]
    R: np.ndarray  # [b, n, 3, 3]
    v: np.ndarray  # [b, n, 3]
    w: np.ndarray  # [b, n, 3] spatial angular velocity
    eps_p: np.ndarray  # [b, E, nf]
    stretch: np.ndarray  # [b, S, 3] friction spring stretch (contact point − anchor)
    normal_lag: np.ndarray  # [b, S]
    slipping: np.ndarray | None = None  # [b, S] bool: sliding at the last commit (dynamic friction)

    def take(self, idx: np.ndarray) -> History:
        """The members ``idx``."""
        return History(
            *(getattr(self, f)[idx] for f in ("x", "R", "v", "w", "eps_p", "stretch", "normal_lag")),
            None if self.slipping is None else self.slipping[idx],
        )


def _nsd_part(H: np.ndarray) -> np.ndarray:
    """The negative semidefinite part of symmetric 3×3 matrices [..., 3, 3] (positive eigenvalues dropped)."""
    w, V = np.linalg.eigh(0.5 * (H + np.swapaxes(H, -1, -2)))
    return np.einsum("...ij,...j,...kj->...ik", V, np.minimum(w, 0.0), V)


class RodModel:
    """Discretisation and parameters of one rod (material, diameter, mesh, holder)."""

    def __init__(
        self,
        material: Material,
        length_m: float,
        radius_m: float,
        nodes_s: np.ndarray,
        hole: HoleGeometry | None,
        contact_k: float = 1e4,
        activation_m: float = 1e-4,
        friction_k: float = 1e5,
        mu_s: float = 0.2,
        mu_d: float = 0.15,
        friction: bool = True,
        samples: int = 1,
        rings: int = 6,
        sectors: int = 16,
        plastic: bool = True,
        gravity=(0.0, 0.0, -9.81),
        damping: float = 20.0,
        end: str = "hemisphere",
        edge_radius_m: float = 0.0,
    ) -> None:
        self.material = material
        self.length = length_m
        self.radius = radius_m
        self.s = np.asarray(nodes_s, float)
        self.n = len(self.s)
        self.E = self.n - 1
        self.ell = np.diff(self.s)
        self.section = SectionLaw(material, radius_m, rings, sectors, plastic)
        self.nf = self.section.fibres.count
        rho, A, I = material.density, self.section.area, self.section.inertia
        lump = np.zeros(self.n)
        lump[:-1] += 0.5 * self.ell
        lump[1:] += 0.5 * self.ell
        self.mass = rho * A * lump
        self.rot_inertia = rho * np.outer(lump, [I, 2 * I, I])  # body frame, axis +y
        self.xi0 = np.tile([0.0, 1.0, 0.0, 0.0, 0.0, 0.0], (self.E, 1))
        self.hole = hole
        self.contact_k, self.ghat = contact_k, activation_m
        self.friction_k, self.mu_s, self.mu_d = friction_k, mu_s, mu_d
        self.friction = friction
        self.gravity = np.asarray(gravity, float)
        self.damping = damping
        # contact points: k per element at u = j/k (k = 1: the nodes), the distal node, and per element
        # the chord point closest to the entry edge
        k = samples
        u = np.tile(np.arange(k + 1) / k, (self.E, 1))
        valid = np.ones((self.E, k + 1), bool)
        valid[:-1, k] = False
        self.sample_u, self.sample_valid = u, valid
        self.S = int(valid.sum()) + self.E  # node samples, then one entry-edge point per element
        # rod end (kernels.end_contact): "hemisphere" = the distal node's sphere; "flat" = a flat end face
        # with a rim rounded by edge_radius_m, a rigid body on the distal node with END_POINTS contact
        # points (rim and entry-edge samples) after the others
        if end not in ("hemisphere", "flat"):
            raise UserError(f"end={end!r} is not a rod end of this model; allowed: hemisphere, flat")
        self.end = end
        self.flat_end = end == "flat"
        self.end_rim_radius = float(edge_radius_m)
        self.end_core_radius = radius_m - self.end_rim_radius
        self.end_core_length = 2.0 * radius_m
        self.end_u_last = max(0.0, 1.0 - radius_m / float(self.ell[-1])) if self.flat_end else 1.0
        if self.flat_end:
            if not (0 < self.end_rim_radius < radius_m):
                raise UserError(f"edge_radius_m={edge_radius_m!r} must lie in (0, rod radius {radius_m})")
            if samples != 1:
                raise UserError("a flat rod end needs contact_samples = 1 (the compiled contact kernel)")
            self.S += END_POINTS
        self.dofs = 6 * self.n
        # IPC-style projected Newton: in each contact point's barrier Hessian E''nnᵀ + E'∇²g only the
        # negative semidefinite part of ∇²g is kept (E' ≤ 0, E'' ≥ 0), so a rod pressed on the convex
        # entry edge (tangential stiffness −F/(r + g)) cannot make the Newton matrix indefinite; exact
        # when False (used by the consistency tests)
        self.project_contact_hessian = True
        self.use_numba = True  # compiled element kernel (kernels.py); False: the numpy reference
        # dynamics substeps solved entirely in numba (newton_kernel.py); False: the Python Newton loop
        self.compiled_newton = True

    # ------------------------------------------------------------------ helpers
    def sample_points(self, x: np.ndarray) -> np.ndarray:
        """Positions [b, S − E, 3] of the fixed-parameter contact samples from nodal positions [b, n, 3]."""
        u = self.sample_u[None, :, :, None]
        p = (1.0 - u) * x[:, :-1, None, :] + u * x[:, 1:, None, :]
        return p[:, self.sample_valid]

    def _scatter_samples(self, vec: np.ndarray) -> np.ndarray:
        """[b, S, ...] -> [b, E, k+1, ...] with zeros at invalid slots."""
        out = np.zeros((vec.shape[0], self.E, self.sample_u.shape[1]) + vec.shape[2:])
        out[:, self.sample_valid] = vec
        return out

    # ------------------------------------------------------------------ internal forces
    def element_state(self, x, R, eps_p):
        """Strains, stresses, section tangents and trial plastic strains of every element."""
        ell = np.broadcast_to(self.ell, x.shape[:1] + self.ell.shape)
        xi, psi, C, dr = element_strain(x[:, :-1], x[:, 1:], R[:, :-1], R[:, 1:], ell)
        strain = xi - self.xi0
        stress, D, eps_new = self.section.evaluate(strain, eps_p)
        B = strain_matrix(R[:, :-1], psi, C, dr, ell)
        return strain, stress, D, eps_new, B

    def element_tangent(self, x, R, strain, stress, D, h_r: float = 1e-6):
        """K_e = ∂(ℓ Bᵀ(σ + D Δξ))/∂q by central differences of the exact strain variation.

        The section tangent D is exact (consistent with the return mapping); only the geometric part
        is differentiated numerically, on kinematics alone (no section integration).
        """
        b, E = x.shape[0], self.E
        ell = self.ell
        h = np.concatenate([np.full(3, h_r * self.length), np.full(3, h_r)])
        pert = np.zeros((24, 12))
        for j in range(12):
            pert[j, j] = h[j % 6]
            pert[12 + j, j] = -h[j % 6]
        xa = x[:, :-1, None, :] + pert[None, None, :, 0:3]
        xb = x[:, 1:, None, :] + pert[None, None, :, 6:9]
        Ra = expm(pert[:, 3:6])[None, None] @ R[:, :-1, None]
        Rb = expm(pert[:, 9:12])[None, None] @ R[:, 1:, None]
        L = np.broadcast_to(ell[None, :, None], (b, E, 24))
        xi, psi, C, dr = element_strain(xa, xb, Ra, Rb, L)
        Bp = strain_matrix(Ra, psi, C, dr, L)
        sig = stress[:, :, None, :] + np.einsum("beij,bekj->beki", D, xi - self.xi0[None, :, None] - strain[:, :, None])
        f = np.einsum("bekji,bekj->beki", Bp, sig) * ell[None, :, None, None]  # [b, E, 24, 12]
        K = (f[:, :, :12] - f[:, :, 12:]) / (2.0 * h[np.arange(12) % 6])[None, None, :, None]
        return np.swapaxes(K, -1, -2)  # K[p, q] = ∂f_p/∂q_q

    # ------------------------------------------------------------------ full residual
    def evaluate(
        self,
        x,
        R,
        hist: History,
        loads: Loads,
        dt: float | None,
        tangent: bool = True,
        fixed_columns: bool = False,
        project: bool | None = None,
    ):
        """Residual [b, dofs], band matrix [2·BW+1, b·dofs] (or None) and diagnostics of one iterate.

        ``dt`` None means statics (no inertia, no damping). Prescribed nodes get identity rows; their
        columns are zeroed too unless ``fixed_columns`` (needed when Newton moves them to a target).
        ``project`` overrides ``project_contact_hessian`` for this call.
        """
        b = x.shape[0]
        project = self.project_contact_hessian if project is None else project
        Ke_num = None
        if self.use_numba:
            sec, mt = self.section, self.material
            fe, Ke_num, strain, stress, eps_new, e_el, scale = elements(
                np.ascontiguousarray(x),
                np.ascontiguousarray(R),
                self.ell,
                self.xi0,
                np.ascontiguousarray(hist.eps_p),
                sec.fibres.x,
                sec.fibres.z,
                sec.fibres.w,
                mt.young,
                mt.hardening_modulus,
                mt.yield_stress,
                sec.GA,
                sec.GJ,
                sec.plastic,
                tangent,
                1e-6 * self.length,
                1e-6,
            )
        else:
            strain, stress, D, eps_new, B = self.element_state(x, R, hist.eps_p)
            fe = np.einsum("beji,bej->bei", B, stress) * self.ell[None, :, None]  # [b, E, 12]
            scale = np.abs(fe[..., :3]).max((1, 2)) + np.abs(fe[..., 3:]).max((1, 2)) / np.mean(self.ell)
            e_el = (self.section.energy(strain, hist.eps_p, eps_new) * self.ell).sum(-1)
        F = np.zeros((b, self.n, 6))
        F[:, :-1] += fe[:, :, :6]
        F[:, 1:] += fe[:, :, 6:]
        lf = loads.load_factor if loads.load_factor is not None else np.ones(b)
        # incremental potential (merit of the line search)
        energy = e_el.copy()
        energy -= lf * np.einsum("n,bni,i->b", self.mass, x, self.gravity)
        if loads.tip_force is not None:
            energy -= lf * np.einsum("bi,bi->b", loads.tip_force, x[:, -1])
        if loads.tip_moment is not None:
            energy -= lf * np.einsum("bi,bi->b", loads.tip_moment, logm(R[:, -1]))
        if loads.node_force is not None:
            energy -= np.einsum("bni,bni->b", loads.node_force, x)
        # gravity and tip loads (dead loads)
        F[:, :, :3] -= lf[:, None, None] * self.mass[None, :, None] * self.gravity
        if loads.tip_force is not None:
            F[:, -1, :3] -= lf[:, None] * loads.tip_force
        if loads.tip_moment is not None:
            F[:, -1, 3:] -= lf[:, None] * loads.tip_moment
        if loads.node_force is not None:
            F[:, :, :3] -= loads.node_force
        diag = np.zeros((b, self.n, 6))
        Is_blocks = np.zeros((0, 1, 3, 3))
        if dt is not None:
            c = 1.0 / dt**2 + self.damping / dt
            diag[:, :, :3] += (self.mass * c)[None, :, None]
            if self.use_numba:
                Fi, ei, Is_blocks = inertia(
                    np.ascontiguousarray(x),
                    np.ascontiguousarray(R),
                    np.ascontiguousarray(hist.x),
                    np.ascontiguousarray(hist.R),
                    np.ascontiguousarray(hist.v),
                    np.ascontiguousarray(hist.w),
                    self.mass,
                    self.rot_inertia,
                    dt,
                    self.damping,
                )
                F += Fi
                energy += ei
            else:
                v_new = (x - hist.x) / dt
                F[:, :, :3] += self.mass[None, :, None] * ((v_new - hist.v) / dt + self.damping * v_new)
                dx = x - hist.x - dt * hist.v
                energy += 0.5 / dt**2 * np.einsum("n,bni,bni->b", self.mass, dx, dx)
                energy += 0.5 * self.damping / dt * np.einsum("n,bni,bni->b", self.mass, x - hist.x, x - hist.x)
                w_new = logm(R @ np.swapaxes(hist.R, -1, -2)) / dt
                Is = np.einsum("bnij,nj,bnkj->bnik", hist.R, self.rot_inertia, hist.R)
                F[:, :, 3:] += np.einsum("bnij,bnj->bni", Is, (w_new - hist.w) / dt + self.damping * w_new)
                th = w_new * dt
                energy += np.einsum("bni,bnij,bnj->b", th, Is, 0.5 * c * th - hist.w / dt)
                Is_blocks = Is * c
        # contact
        diag_info = {
            "min_gap": np.full(b, np.inf),
            "contact_force": np.zeros((b, 3)),
            "contact_count": np.zeros(b, int),
            "feasible": np.ones(b, bool),
            "force_scale": scale,
        }
        Kc = None
        if self.hole is not None and self.use_numba and self.sample_u.shape[1] == 2:
            h = self.hole
            nl = hist.normal_lag if self.friction else np.zeros_like(hist.normal_lag)
            slip = hist.slipping if hist.slipping is not None else np.zeros(hist.normal_lag.shape, bool)
            Fn, Kc_n, ec, gfree, fn, sliding, nrm, p, anchors, fsum, gmin, feas, count = contact(
                np.ascontiguousarray(x),
                np.ascontiguousarray(hist.x),
                np.ascontiguousarray(hist.stretch),
                np.ascontiguousarray(nl),
                np.ascontiguousarray(slip),
                np.ascontiguousarray(loads.fixed),
                h.hole_radius,
                h.depth,
                h.half_width,
                h.rod_radius,
                self.contact_k,
                self.ghat,
                self.friction_k,
                self.mu_s,
                self.mu_d,
                self.friction,
                project,
                tangent,
                self.flat_end,
                self.end_u_last,
            )
            energy = energy + ec
            F[:, :, :3] -= Fn
            if self.flat_end:
                s0 = self.S - END_POINTS
                pad = (b, END_POINTS)
                gfree = np.concatenate([gfree, np.full(pad, np.inf)], 1)
                fn = np.concatenate([fn, np.zeros(pad)], 1)
                sliding = np.concatenate([sliding, np.zeros(pad, bool)], 1)
                nrm, p, anchors = (np.concatenate([v, np.zeros(pad + (3,))], 1) for v in (nrm, p, anchors))
                fsum, gmin, feas, count = fsum.copy(), gmin.copy(), feas.copy(), count.copy()
                energy = np.array(energy, float)
                for ib in range(b):
                    out = end_contact(
                        np.ascontiguousarray(x[ib, -1]),
                        np.ascontiguousarray(R[ib, -1]),
                        np.ascontiguousarray(hist.x[ib, -1]),
                        np.ascontiguousarray(hist.R[ib, -1]),
                        np.ascontiguousarray(hist.stretch[ib]),
                        np.ascontiguousarray(nl[ib]),
                        np.ascontiguousarray(slip[ib]),
                        s0,
                        h.hole_radius,
                        h.depth,
                        h.half_width,
                        self.end_core_radius,
                        self.end_rim_radius,
                        self.end_core_length,
                        self.contact_k,
                        self.ghat,
                        self.friction_k,
                        self.mu_s,
                        self.mu_d,
                        self.friction,
                        project,
                        tangent,
                    )
                    F6, K6, ee, ge, fne, sle, nre, pe, ae, fse, gme, fee, cne = out
                    F[ib, -1] -= F6
                    energy[ib] += ee
                    gfree[ib, s0:], fn[ib, s0:], sliding[ib, s0:] = ge, fne, sle
                    nrm[ib, s0:], p[ib, s0:], anchors[ib, s0:] = nre, pe, ae
                    fsum[ib] += fse
                    gmin[ib] = min(gmin[ib], gme)
                    feas[ib] = feas[ib] and fee
                    count[ib] += cne
                    if tangent:
                        Kc_n[ib, -1, 6:, 6:] += K6
            diag_info.update(
                min_gap=gmin,
                g_free=gfree,
                feasible=feas,
                contact_count=count,
                contact_force=fsum,
                g=gfree,
                fn=fn,
                sliding=sliding,
                normal=nrm,
                points=p,
                anchors=anchors,
            )
            if tangent:
                Kc = Kc_n
        elif self.hole is not None:
            if self.flat_end:
                raise UserError("a flat rod end is modelled by the compiled contact kernel only (use_numba)")
            Sg = self.S - self.E
            pg = self.sample_points(x)
            ue = edge_closest(x[:, :-1], x[:, 1:], self.hole)  # [b, E]
            pe = (1 - ue[..., None]) * x[:, :-1] + ue[..., None] * x[:, 1:]
            gg, ng, Hgg = surface_gap(pg, self.hole)
            ge, ne, Hge = edge_gap(pe, self.hole)
            p = np.concatenate([pg, pe], 1)
            g = np.concatenate([gg, ge], 1)
            nrm = np.concatenate([ng, ne], 1)
            Hg = np.concatenate([Hgg, Hge], 1)
            # anchors: committed position of the same material points minus the committed spring stretch
            pn = np.concatenate(
                [
                    self.sample_points(hist.x),
                    (1 - ue[..., None]) * hist.x[:, :-1] + ue[..., None] * hist.x[:, 1:],
                ],
                1,
            )
            anchors = pn - hist.stretch
            fc, hc, fn, sliding, ec, d1 = contact_forces(
                p,
                g,
                nrm,
                _nsd_part(np.where(np.isfinite(Hg), Hg, 0.0)) if project else Hg,
                anchors,
                hist.normal_lag if self.friction else np.zeros_like(hist.normal_lag),
                hist.slipping,
                self.contact_k,
                self.ghat,
                self.friction_k,
                self.mu_s,
                self.mu_d,
            )
            free_sample = self._sample_free(loads.fixed)
            gm = np.where(free_sample, g, np.inf)
            diag_info["min_gap"] = gm.min(-1)
            diag_info["g_free"] = gm
            diag_info["feasible"] = np.all(gm > 0, -1)
            energy = energy + np.where(free_sample, ec, 0.0).sum(-1)
            active = (g < self.ghat) & free_sample
            diag_info["contact_count"] = active.sum(-1)
            diag_info["contact_force"] = np.where(free_sample[..., None], fc, 0.0).sum(1)
            diag_info.update(
                g=g, fn=np.where(free_sample, fn, 0.0), sliding=sliding, normal=nrm, points=p, anchors=anchors
            )
            fc = np.where(np.isfinite(fc), fc, 0.0)
            fs = self._scatter_samples(fc[:, :Sg])  # [b, E, k+1, 3]
            u = self.sample_u[None, :, :, None]
            F[:, :-1, :3] -= ((1 - u) * fs).sum(2)
            F[:, 1:, :3] -= (u * fs).sum(2)
            fe_c = fc[:, Sg:]
            F[:, :-1, :3] -= (1 - ue[..., None]) * fe_c
            F[:, 1:, :3] -= ue[..., None] * fe_c
            if tangent:
                hc = np.where(np.isfinite(hc), hc, 0.0)
                hs = self._scatter_samples(hc[:, :Sg])
                uu = self.sample_u[None, :, :, None, None]
                Kc = np.zeros((b, self.E, 12, 12))
                Kc[:, :, 0:3, 0:3] = ((1 - uu) ** 2 * hs).sum(2)
                Kc[:, :, 0:3, 6:9] = ((1 - uu) * uu * hs).sum(2)
                Kc[:, :, 6:9, 6:9] = (uu**2 * hs).sum(2)
                he = hc[:, Sg:]
                w = ue[..., None, None]
                Kc[:, :, 0:3, 0:3] += (1 - w) ** 2 * he
                Kc[:, :, 0:3, 6:9] += (1 - w) * w * he
                Kc[:, :, 6:9, 6:9] += w**2 * he
                # the closest point slides along the chord: −E'(g) c cᵀ / (tᵀ H_d t) (envelope of min over u)
                t = x[:, 1:] - x[:, :-1]
                Ht = np.einsum("beij,bej->bei", Hge, t)
                kap = np.einsum("bei,bei->be", t, Ht)
                d1e = np.where(free_sample[:, Sg:], d1[:, Sg:], 0.0)
                inner = (ue > 0) & (ue < 1) & (kap > 1e-12 * np.einsum("bei,bei->be", t, t)) & (d1e != 0)
                if np.any(inner):
                    c = np.concatenate([(1 - ue[..., None]) * Ht - ne, ue[..., None] * Ht + ne], -1)  # [b, E, 6]
                    coef = np.where(inner, -d1e / np.where(inner, kap, 1.0), 0.0)
                    corr = coef[..., None, None] * np.einsum("bei,bej->beij", c, c)
                    idx = np.r_[0:3, 6:9]
                    Kc[:, :, idx[:, None], idx[None, :]] += corr
                Kc[:, :, 6:9, 0:3] = np.swapaxes(Kc[:, :, 0:3, 6:9], -1, -2)
        diag_info["eps_p"] = eps_new
        diag_info["energy"] = energy
        fixed = loads.fixed
        F[fixed] = 0.0
        res = F.reshape(b, -1)
        if not tangent:
            return res, None, diag_info
        Ke = Ke_num if Ke_num is not None else self.element_tangent(x, R, strain, stress, D)
        if Kc is not None:
            Ke = Ke + Kc
        ab = band_matrix(np.ascontiguousarray(Ke), np.ascontiguousarray(fixed), diag, Is_blocks, fixed_columns, BW)
        return res, ab, diag_info

    def _sample_free(self, fixed: np.ndarray) -> np.ndarray:
        """[b, S] True where a sample's element has at least one free node (contact acts on it)."""
        fe = fixed[:, :-1] & fixed[:, 1:]
        fs = np.repeat(fe[:, :, None], self.sample_u.shape[1], 2)
        return np.concatenate([~fs[:, self.sample_valid], ~fe], 1)
