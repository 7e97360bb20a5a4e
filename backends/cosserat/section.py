"""Circular section law: fibre (polar Gauss) integration of a bilinear elastoplastic axial/bending law.

Strain order ξ = [Γx, Γy, Γz, κx, κy, κz] in the section frame, body +y along the rod axis. Γy is
extension, Γx/Γz shear, κy twist, κx/κz bending. A fibre at section point (x, z) strains
ε = Γy + κz·x − κx·z. Fibres follow linear kinematic hardening with plastic modulus H (slope of stress
over plastic strain): back stress H·εp, yield |σ − H·εp| ≤ σy, post-yield tangent E·H/(E + H). The
fibre plastic strains εp are the only history. Shear and torsion are elastic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.materials import Material


def shear_coefficient(poisson: float) -> float:
    """Timoshenko shear coefficient of a solid circle, 6(1 + ν)/(7 + 6ν)."""
    return 6.0 * (1.0 + poisson) / (7.0 + 6.0 * poisson)


@dataclass(frozen=True)
class Fibres:
    """Polar Gauss quadrature of a disc: positions (x, z) and area weights, exact for EA and EI."""

    x: np.ndarray
    z: np.ndarray
    w: np.ndarray

    @classmethod
    def disc(cls, radius: float, rings: int = 6, sectors: int = 16) -> Fibres:
        """``rings`` Gauss–Legendre radii (weight ρ dρ) × ``sectors`` equal angles."""
        g, gw = np.polynomial.legendre.leggauss(rings)
        rho = 0.5 * radius * (g + 1.0)
        wr = 0.5 * radius * gw * rho
        th = (np.arange(sectors) + 0.5) * 2.0 * np.pi / sectors
        R, T = np.meshgrid(rho, th, indexing="ij")
        W = np.repeat(wr[:, None], sectors, 1) * (2.0 * np.pi / sectors)
        return cls(np.ravel(R * np.cos(T)), np.ravel(R * np.sin(T)), np.ravel(W))

    @property
    def count(self) -> int:
        """Number of fibres."""
        return len(self.w)


class SectionLaw:
    """Resultants, consistent tangent and updated plastic strains of a circular section."""

    def __init__(
        self, material: Material, radius: float, rings: int = 6, sectors: int = 16, plastic: bool = True
    ) -> None:
        self.material = material
        self.radius = radius
        self.fibres = Fibres.disc(radius, rings, sectors)
        E, G = material.young, material.shear_modulus
        A = np.pi * radius**2
        self.area = A
        self.inertia = np.pi * radius**4 / 4.0
        self.EA, self.EI = E * A, E * self.inertia
        self.GA = shear_coefficient(material.poisson) * G * A
        self.GJ = G * np.pi * radius**4 / 2.0
        self.plastic = plastic
        f = self.fibres
        # b maps (Γy, κx, κz) to fibre strain
        self.b = np.stack([np.ones_like(f.x), -f.z, f.x], 0)  # [3, nf]
        self.elastic_D = np.diag([self.GA, self.EA, self.GA, self.EI, self.GJ, self.EI])

    def evaluate(self, strain: np.ndarray, eps_p: np.ndarray):
        """(stress [..., 6], tangent [..., 6, 6], trial plastic strain [..., nf]) at ``strain`` [..., 6].

        ``eps_p`` is the committed fibre plastic strain; the return value is the one this strain
        would commit (backward-Euler return mapping).
        """
        m = self.material
        E, H, sy = m.young, m.hardening_modulus, m.yield_stress
        f = self.fibres
        eps = strain[..., 1:2] + strain[..., 5:6] * f.x - strain[..., 3:4] * f.z
        sig_tr = E * (eps - eps_p)
        if self.plastic:
            xi = sig_tr - H * eps_p
            over = np.abs(xi) - sy
            yielded = over > 1e-9 * sy  # a fibre just on the yield surface (start of a step) is elastic
            dep = np.where(yielded, over / (E + H) * np.sign(xi), 0.0)
            sig = sig_tr - E * dep
            Et = np.where(yielded, E * H / (E + H), E)
            eps_p_new = eps_p + dep
        else:
            sig, Et, eps_p_new = sig_tr, np.full_like(sig_tr, E), eps_p
        sw = sig * f.w
        stress = np.empty(strain.shape)
        stress[..., 0] = self.GA * strain[..., 0]
        stress[..., 2] = self.GA * strain[..., 2]
        stress[..., 4] = self.GJ * strain[..., 4]
        stress[..., 1] = sw.sum(-1)
        stress[..., 3] = -(sw * f.z).sum(-1)
        stress[..., 5] = (sw * f.x).sum(-1)
        D = np.zeros(strain.shape + (6,))
        D[..., 0, 0] = D[..., 2, 2] = self.GA
        D[..., 4, 4] = self.GJ
        Dp = np.einsum("...f,if,jf->...ij", Et * f.w, self.b, self.b)
        idx = np.array([1, 3, 5])
        D[..., idx[:, None], idx[None, :]] = Dp
        return stress, D, eps_p_new

    def energy(self, strain: np.ndarray, eps_p_old: np.ndarray, eps_p_new: np.ndarray) -> np.ndarray:
        """Incremental potential per unit length [...]: stored energy plus plastic dissipation.

        Its strain derivative is the stress of :meth:`evaluate` (the return mapping minimises it), so it
        serves as the merit function of the Newton line search.
        """
        m = self.material
        f = self.fibres
        eps = strain[..., 1:2] + strain[..., 5:6] * f.x - strain[..., 3:4] * f.z
        e = 0.5 * m.young * (eps - eps_p_new) ** 2
        if self.plastic:
            e = e + 0.5 * m.hardening_modulus * eps_p_new**2 + m.yield_stress * np.abs(eps_p_new - eps_p_old)
        return (
            (e * f.w).sum(-1)
            + 0.5 * self.GA * (strain[..., 0] ** 2 + strain[..., 2] ** 2)
            + (0.5 * self.GJ * strain[..., 4] ** 2)
        )


def moment_curvature_closed_form(material: Material, radius: float, kappa: float) -> float:
    """Bending moment of a circular section under monotonic curvature, bilinear law (closed form).

    M = Et·I·κ + (1 − Et/E)·M_epp(κ), where M_epp is the elastic–perfectly-plastic moment: elastic
    core half-depth c = σy/(E κ); M_epp = 4σy[(1/c)∫₀ᶜ z²√(r²−z²)dz + (r²−c²)^{3/2}/3] for c < r.
    """
    E, sy = material.young, material.yield_stress
    Et = material.tangent_modulus
    r = radius
    k = abs(kappa)
    I = np.pi * r**4 / 4.0
    if k == 0:
        return 0.0
    c = sy / (E * k)
    if c >= r:
        m_epp = E * I * k
    else:
        core = (c * (2 * c * c - r * r) * np.sqrt(r * r - c * c) + r**4 * np.arcsin(c / r)) / 8.0
        m_epp = 4.0 * sy * (core / c + (r * r - c * c) ** 1.5 / 3.0)
    return float(np.sign(kappa) * (Et * I * k + (1.0 - Et / E) * m_epp))
