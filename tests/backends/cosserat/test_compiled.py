"""The compiled kernels agree with the numpy reference implementation."""

import numpy as np
import pytest

from rodforesight.backends.cosserat.assembly import History, Loads, RodModel
from rodforesight.backends.cosserat.contact import HoleGeometry
from rodforesight.backends.cosserat.kinematics import expm
from rodforesight.core.materials import get_material


@pytest.mark.parametrize("dt", [1e-3, None])
def test_numba_and_numpy_paths_give_the_same_residual_matrix_and_diagnostics(dt):
    m = get_material("aisi304")
    s = np.linspace(0.0, 15e-3, 5)
    model = RodModel(m, 15e-3, 2e-3, s, HoleGeometry(2.5e-3, 20e-3, 20e-3, 2e-3))
    rng = np.random.default_rng(7)
    t = np.array([0.0, np.cos(0.05), np.sin(0.05)])
    x = (np.array([0.0, 0.0, -0.45e-3]) + (s[:, None] - 9.5e-3) * t[None])[None].repeat(2, 0)
    x[1, :, 0] += 0.02e-3
    R = expm(rng.normal(size=(2, 5, 3)) * 0.01)
    eps = rng.normal(size=(2, 4, model.nf)) * 2e-3  # some fibres past yield
    hist = History(
        x.copy(),
        np.tile(np.eye(3), (2, 5, 1, 1)),
        rng.normal(size=(2, 5, 3)) * 1e-3,
        rng.normal(size=(2, 5, 3)) * 1e-2,
        eps,
        rng.normal(size=(2, model.S, 3)) * 1e-7,
        np.abs(rng.normal(size=(2, model.S))) * 0.1,
        rng.uniform(size=(2, model.S)) > 0.5,
    )
    x = x + rng.normal(size=x.shape) * 1e-6
    fixed = np.zeros((2, 5), bool)
    fixed[:, 0] = True
    loads = Loads(fixed, tip_force=np.array([[0.1, 0.2, 0.3]] * 2), tip_moment=np.array([[1e-3, 0, 2e-3]] * 2))
    outs = []
    for use in (True, False):
        model.use_numba = use
        outs.append(model.evaluate(x, R, hist, loads, dt))
    (r1, a1, i1), (r2, a2, i2) = outs
    assert i1["contact_count"].sum() > 0
    assert np.allclose(r1, r2, rtol=1e-9, atol=1e-9 * np.abs(r2).max())
    assert np.allclose(a1, a2, rtol=1e-7, atol=1e-7 * np.abs(a2).max())
    for k in ("energy", "min_gap", "contact_force", "fn", "eps_p", "anchors"):
        assert np.allclose(i1[k], i2[k], rtol=1e-9, atol=1e-12), k
    assert np.array_equal(i1["sliding"], i2["sliding"])
    assert np.array_equal(i1["feasible"], i2["feasible"])


@pytest.mark.parametrize("diag", [1e-3, 10.0])
def test_banded_solve_matches_lapack_with_pivoting(diag):
    from scipy.linalg import solve_banded

    from rodforesight.backends.cosserat.kernels import banded_solve

    rng = np.random.default_rng(3)
    n, bw = 60, 5
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - bw), min(n, i + bw + 1)):
            A[i, j] = rng.normal()
    A[np.arange(n), np.arange(n)] *= diag  # small diagonal: rows must be swapped; large: no exchanges needed
    ab = np.zeros((2 * bw + 1, n))
    for i in range(n):
        for j in range(max(0, i - bw), min(n, i + bw + 1)):
            ab[bw + i - j, j] = A[i, j]
    b = rng.normal(size=n)
    y, ok = banded_solve(ab, b, bw)
    assert ok
    assert np.allclose(y, solve_banded((bw, bw), ab, b), rtol=1e-9, atol=1e-12)
    ab[:, 7] = 0.0  # a zero column: singular
    assert not banded_solve(ab, b, bw)[1]


def test_compiled_newton_commits_the_same_states_as_the_python_newton():
    from rodforesight.core.cases import InsertionCase
    from rodforesight.core.registry import get_registry

    be = get_registry().create("backends", "cosserat")
    c = be.reset(InsertionCase("t", "aisi304", 4.0, 2, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0, 4.0, 0.0)))
    for _ in range(40):  # lean on the entry edge and the bore
        c, info = be.step(c, np.array([0.0, 0.25, 0.0, 0.0, 0.0, 0.0]))
        assert info.converged
    assert info.contact_count > 0
    acts = np.array([[0.05, 0.3, -0.1, 0.2, -0.3, 0.1], [-0.1, 0.2, 0.1, -0.3, 0.2, -0.2]])
    model = be.model("aisi304", 4.0)
    outs = []
    for compiled in (True, False):
        model.compiled_newton = compiled
        outs.append([be.step(c, a) for a in acts] + be.step_batch([c, c], acts))
    model.compiled_newton = True
    for (s1, _), (s2, _) in zip(outs[0][:2], outs[0][2:], strict=True):  # matched branches share work: exact
        assert np.array_equal(s1.x, s2.x) and np.array_equal(s1.R, s2.R) and np.array_equal(s1.v, s2.v)
        assert np.array_equal(s1.stretch, s2.stretch) and np.array_equal(s1.normal_lag, s2.normal_lag)
    for (s1, i1), (s2, i2) in zip(*outs, strict=True):
        assert i1.converged and i2.converged
        assert i1.newton_iterations == i2.newton_iterations
        assert np.abs(s1.x - s2.x).max() < 1e-12  # m
        assert np.abs(s1.R - s2.R).max() < 1e-10
        assert np.abs(s1.normal_lag - s2.normal_lag).max() < 1e-6  # N
        assert np.abs(s1.stretch - s2.stretch).max() < 1e-12
        assert np.array_equal(s1.slipping, s2.slipping)
        assert np.allclose(i1.contact_force_n, i2.contact_force_n, atol=1e-6)


@pytest.mark.parametrize("fac", [0.3, 0.999, 1.001, 2.0])
def test_closed_form_elastic_section_matches_the_fibre_loop(fac):
    from rodforesight.backends.cosserat.kernels import _section_into, _section_sums, section
    from rodforesight.backends.cosserat.section import SectionLaw

    m = get_material("aisi304")
    s = SectionLaw(m, 2e-3)
    f = s.fibres
    d = np.array([0.3, 0.5, -0.8])  # axial strain and two curvatures, scaled so the outer fibre hits fac × yield
    peak = abs(d[0]) * 1e-4 + 2e-3 * np.hypot(d[1], d[2]) * 0.1
    scale = fac * m.yield_stress / m.young / peak
    st = np.array([1e-5, d[0] * 1e-4 * scale, -2e-5, d[1] * 0.1 * scale, 3e-3, d[2] * 0.1 * scale])
    args = (m.young, m.hardening_modulus, m.yield_stress, s.GA, s.GJ, True)
    for ep in (np.zeros(f.count), np.full(f.count, 1e-5)):
        sig, D, ep_new, en = section(st, ep, f.x, f.z, f.w, *args, True)
        sums, rmax = _section_sums(f.x, f.z, f.w)
        sig2, D2, ep2 = np.empty(6), np.empty((6, 6)), np.empty(f.count)
        en2 = _section_into(st, ep, f.x, f.z, f.w, *args, True, sums, rmax, sig2, D2, ep2)
        assert np.allclose(sig2, sig, rtol=1e-12, atol=1e-12 * np.abs(sig).max())
        assert np.allclose(D2, D, rtol=1e-12, atol=1e-12 * np.abs(D).max())
        assert np.array_equal(ep2 != 0, ep_new != 0) and np.allclose(ep2, ep_new, rtol=1e-12, atol=1e-15)
        assert en2 == pytest.approx(en, rel=1e-12)


def test_batch_on_two_threads_commits_the_same_states_as_serial():
    from rodforesight.core.cases import InsertionCase
    from rodforesight.core.registry import get_registry

    reg = get_registry()
    serial, threaded = reg.create("backends", "cosserat"), reg.create("backends", "cosserat", batch_threads=2)
    c = serial.reset(InsertionCase("t", "aisi304", 4.0, 2, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0, 4.0, 0.0)))
    for _ in range(40):
        c, info = serial.step(c, np.array([0.0, 0.25, 0.0, 0.0, 0.0, 0.0]))
    acts = np.random.default_rng(1).uniform(-0.3, 0.3, (4, 6))
    for (s1, i1), (s2, i2) in zip(serial.step_batch([c] * 4, acts), threaded.step_batch([c] * 4, acts), strict=True):
        assert i1.converged and i2.converged and i1.newton_iterations == i2.newton_iterations
        assert np.array_equal(s1.x, s2.x) and np.array_equal(s1.R, s2.R)
        assert np.array_equal(s1.stretch, s2.stretch) and np.array_equal(s1.normal_lag, s2.normal_lag)
