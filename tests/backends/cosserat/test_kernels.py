"""Kernels of the Cosserat backend against finite differences and closed forms."""

import numpy as np
import pytest

from rodforesight.backends.cosserat.assembly import BW, History, Loads, RodModel
from rodforesight.backends.cosserat.contact import HoleGeometry, barrier, surface_gap
from rodforesight.backends.cosserat.kinematics import element_strain, expm, logm, strain_matrix
from rodforesight.backends.cosserat.section import SectionLaw, moment_curvature_closed_form
from rodforesight.core.materials import get_material


def test_exp_log_roundtrip_and_strain_variation_matches_finite_differences():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    v *= (rng.uniform(0, 3.0, 50) / np.linalg.norm(v, axis=1))[:, None]  # angles up to 3 rad
    assert np.allclose(logm(expm(v)), v, atol=1e-12)
    xa, xb = rng.normal(size=3), rng.normal(size=3)
    Ra, Rb = expm(rng.normal(size=3)), expm(rng.normal(size=3) * 0.8)
    L = np.array(1.3)
    _, psi, C, dr = element_strain(xa, xb, Ra, Rb, L)
    B = strain_matrix(Ra, psi, C, dr, L)
    h, Bfd = 1e-6, np.zeros((6, 12))

    def f(d):
        return element_strain(xa + d[0:3], xb + d[6:9], expm(d[3:6]) @ Ra, expm(d[9:12]) @ Rb, L)[0]

    for j in range(12):
        d = np.zeros(12)
        d[j] = h
        Bfd[:, j] = (f(d) - f(-d)) / (2 * h)
    assert np.abs(B - Bfd).max() < 1e-8


def test_section_is_exact_for_elastic_stiffness_and_matches_moment_curvature_closed_form():
    m = get_material("aisi304")
    r = 2e-3
    s = SectionLaw(m, r)
    assert s.EI == pytest.approx(m.young * np.pi * r**4 / 4, rel=1e-12)
    st, D, _ = s.evaluate(np.array([0, 1e-5, 0, 0, 0, 0.0]), np.zeros(s.fibres.count))
    assert st[1] == pytest.approx(m.young * np.pi * r**2 * 1e-5, rel=1e-12)
    for fac in (1.5, 3.0, 10.0):  # curvature as a multiple of first-yield curvature
        k = fac * m.yield_stress / (m.young * r)
        st, D, ep = s.evaluate(np.array([0, 0, 0, k, 0, 0.0]), np.zeros(s.fibres.count))
        assert st[3] == pytest.approx(moment_curvature_closed_form(m, r, k), rel=0.01)
        # consistent tangent: D matches the finite-difference slope of the return mapping
        e = 1e-7 * k
        sp = s.evaluate(np.array([0, 0, 0, k + e, 0, 0.0]), np.zeros(s.fibres.count))[0][3]
        sm = s.evaluate(np.array([0, 0, 0, k - e, 0, 0.0]), np.zeros(s.fibres.count))[0][3]
        assert D[3, 3] == pytest.approx((sp - sm) / (2 * e), rel=1e-3)
        assert np.abs(ep).max() > 0


def test_plastic_strain_survives_elastic_unloading():
    m = get_material("aisi304")
    s = SectionLaw(m, 2e-3)
    k = 3 * m.yield_stress / (m.young * 2e-3)
    st, _, ep = s.evaluate(np.array([0, 0, 0, k, 0, 0.0]), np.zeros(s.fibres.count))
    st0, _, ep0 = s.evaluate(np.array([0, 0, 0, k - st[3] / s.EI, 0, 0.0]), ep)
    assert abs(st0[3]) < 1e-9 * abs(st[3]) + 1e-12  # elastic unloading to zero moment
    assert np.array_equal(ep0, ep)


@pytest.mark.parametrize(
    "p", [[0.3e-3, 5e-3, 0.1e-3], [0.2e-3, -1.8e-3, 0.3e-3], [3e-3, -2.05e-3, 1e-3], [0.1e-3, 17.95e-3, 0.0]]
)
def test_gap_gradient_and_hessian_match_finite_differences(p):
    h = HoleGeometry(2.5e-3, 20e-3, 20e-3, 2e-3)
    p = np.asarray(p)
    g, n, H = surface_gap(p, h)
    e = 1e-8
    I = np.eye(3)
    nfd = np.array([(surface_gap(p + e * I[i], h)[0] - surface_gap(p - e * I[i], h)[0]) / (2 * e) for i in range(3)])
    Hfd = np.array([(surface_gap(p + e * I[i], h)[1] - surface_gap(p - e * I[i], h)[1]) / (2 * e) for i in range(3)])
    assert np.abs(n - nfd).max() < 1e-6
    assert np.abs(H - Hfd).max() < 1e-2 * max(1.0, np.abs(H).max())


def test_gap_regions_are_the_bore_edge_face_and_bottom():
    h = HoleGeometry(2.5e-3, 20e-3, 20e-3, 2e-3)
    g = surface_gap(
        np.array([[0.3e-3, 5e-3, 0.0], [0, -3e-3, 0], [5e-3, -2.5e-3, 0], [0, 17.8e-3, 0], [3e-3, 1e-3, 0]]),
        h,
    )[0]
    assert g[0] == pytest.approx(2.5e-3 - 0.3e-3 - 2e-3)
    assert g[1] == pytest.approx(np.hypot(2.5e-3, 3e-3) - 2e-3)
    assert g[2] == pytest.approx(0.5e-3)
    assert g[3] == pytest.approx(0.2e-3)
    assert g[4] < 0  # inside the holder


def test_barrier_derivatives_and_limits():
    k, gh = 1e4, 1e-4
    g = np.array([3e-5])
    e = 1e-10
    _, d1, d2 = barrier(g, k, gh)
    assert d1[0] == pytest.approx((barrier(g + e, k, gh)[0] - barrier(g - e, k, gh)[0])[0] / (2 * e), rel=1e-5)
    assert d2[0] == pytest.approx((barrier(g + e, k, gh)[1] - barrier(g - e, k, gh)[1])[0] / (2 * e), rel=1e-5)
    assert barrier(np.array([gh * 1.01]), k, gh)[1][0] == 0.0
    assert np.isinf(barrier(np.array([0.0]), k, gh)[0][0])


def _dense(ab, n):
    A = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - BW), min(n, j + BW + 1)):
            A[i, j] = ab[BW + i - j, j]
    return A


def _fd_matrix(model, x, R, hist, loads, dt, e=1e-9):
    n = model.dofs
    Afd = np.zeros((n, n))
    nn = model.n
    for j in range(n):
        d = np.zeros(n)
        d[j] = e
        d = d.reshape(nn, 6)
        rp = model.evaluate(x + d[None, :, :3], expm(d[None, :, 3:]) @ R, hist, loads, dt, tangent=False)[0][0]
        rm = model.evaluate(x - d[None, :, :3], expm(-d[None, :, 3:]) @ R, hist, loads, dt, tangent=False)[0][0]
        Afd[:, j] = (rp - rm) / (2 * e)
    fr = np.repeat(loads.fixed[0], 6)
    Afd[fr] = 0
    Afd[:, fr] = 0
    Afd[fr, fr] = 1
    return Afd


@pytest.mark.parametrize("where", ["bore", "edge"])
def test_newton_matrix_is_the_derivative_of_the_residual_with_contact_and_inertia(where):
    m = get_material("aisi304")
    s = np.linspace(0.0, 15e-3, 5)
    model = RodModel(m, 15e-3, 2e-3, s, HoleGeometry(2.5e-3, 20e-3, 20e-3, 2e-3), plastic=False)
    model.project_contact_hessian = False  # the exact tangent; the default projects contact Hessians to PSD
    rng = np.random.default_rng(3)
    x = np.zeros((1, 5, 3))
    if where == "bore":
        x[0, :, 1] = 2e-3 + s
        x[0, :, 0] = 0.45e-3 + rng.normal(size=5) * 1e-5  # close to the bore wall: barrier active
    else:  # chord across the entry edge, tilted so that its middle leans on the edge
        t = np.array([0.0, np.cos(0.05), np.sin(0.05)])
        # crosses y = 0 at z = −0.45 mm: its underside leans on the bottom of the edge (gap ≈ 47 µm)
        x[0] = np.array([0.0, 0.0, -0.45e-3]) + (s[:, None] - 9.5e-3) * t[None]
    R = expm(rng.normal(size=(1, 5, 3)) * 0.01)
    hist = History(
        x.copy(),
        np.tile(np.eye(3), (1, 5, 1, 1)),
        np.zeros((1, 5, 3)),
        np.zeros((1, 5, 3)),
        np.zeros((1, 4, model.nf)),
        np.full((1, model.S, 3), 1e-7),
        np.full((1, model.S), 0.1),
        np.zeros((1, model.S), bool),
    )
    x = x + rng.normal(size=x.shape) * 1e-6
    fixed = np.zeros((1, 5), bool)
    fixed[0, 0] = True
    loads = Loads(fixed)
    res, ab, info = model.evaluate(x, R, hist, loads, 1e-3)
    assert info["contact_count"][0] > 0
    assert info["feasible"][0]
    A = _dense(ab, model.dofs)
    Afd = _fd_matrix(model, x, R, hist, loads, 1e-3)
    # rotary inertia uses the frozen-frame approximation I/dt²; it is tiny next to the stiffness
    assert np.abs(A - Afd).max() < 1e-5 * np.abs(A).max()
