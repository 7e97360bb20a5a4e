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
