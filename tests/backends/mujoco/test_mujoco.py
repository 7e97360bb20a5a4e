"""MuJoCo backend physics: clamp placement, statics vs closed form, exact restore, clearance, friction."""

import numpy as np
import pytest

from rodforesight.backends.mujoco.backend import MujocoBackend, MujocoOptions
from rodforesight.backends.mujoco.discretisation import clamped_arc_lengths
from rodforesight.backends.mujoco.model import rod_path, state_spec
from rodforesight.core.backend import StaticsProblem
from rodforesight.core.cases import InsertionCase
from rodforesight.core.materials import MATERIALS

mujoco = pytest.importorskip("mujoco")
pytestmark = pytest.mark.skipif(rod_path() != "flexcomp", reason="flexcomp path needs mujoco >= 4")


@pytest.fixture(scope="module")
def backend():
    return MujocoBackend()


@pytest.mark.parametrize("band", [(0.0, 10.0), (15.0, 25.0), (30.0, 40.0)])
def test_last_held_edge_is_centred_on_the_band_end(band):
    s, held = clamped_arc_lengths(100.0, 20, band)
    assert len(s) == 21 and s[0] == 0 and s[-1] == 100
    k = held[-1]
    assert 0.5 * (s[k - 1] + s[k]) == pytest.approx(band[1])
    free = np.diff(s[k:])
    assert np.allclose(free, free[0])
    assert s[held[0]] == pytest.approx(band[0])


@pytest.mark.parametrize("material, force", [("aisi304", 1.0), ("pa66", 0.05)])
def test_statics_tip_force_within_half_a_percent(backend, material, force):
    mat = MATERIALS[material]
    r = backend.statics(StaticsProblem(material=mat, tip_force_n=(0.0, 0.0, -force)))
    EI = mat.young * np.pi * 0.002**4 / 4
    closed = force * 0.09**3 / (3 * EI) * 1e3
    assert r.converged
    assert -r.tip_displacement_mm[2] / closed == pytest.approx(1.0, abs=0.005)  # measured -0.07 %


def test_statics_tip_moment_rotation(backend):
    mat = MATERIALS["aisi304"]
    M = 0.05
    r = backend.statics(StaticsProblem(material=mat, tip_moment_nm=(M, 0.0, 0.0)))
    EI = mat.young * np.pi * 0.002**4 / 4
    assert r.converged
    assert r.tip_displacement_mm[2] == pytest.approx(M * 0.09**2 / (2 * EI) * 1e3, rel=0.01)


def test_state_includes_plastic_frames_and_restores_exactly_in_contact(backend):
    assert state_spec() & int(mujoco.mjtState.mjSTATE_PLASTIC)
    case = InsertionCase("tilted", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (0.8, 0.3, -3.0, 2.0, -1.5), 0)
    s = backend.reset(case)
    for _ in range(10):
        s, info = backend.step(s, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    assert info.contact_count > 0
    a, _ = backend.step(s.copy(), np.array([0.05, 0.25, 0.0, 0.0, 0.2, 0.0]))
    backend.step(s, np.array([-0.3, 0.0, 0.2, 0.5, 0.0, 0.0]))
    b, _ = backend.step(s, np.array([0.05, 0.25, 0.0, 0.0, 0.2, 0.0]))
    assert np.array_equal(a.physics, b.physics)


def test_centred_rod_enters_through_the_clearance_without_contact(backend):
    case = InsertionCase("centred", "aisi304", 4.0, 2, (0.0, 0.0, 0.0), (0.0, 0.0, -3.0, 0.0, 0.0), 0)
    s = backend.reset(case)
    for _ in range(12):
        s, info = backend.step(s, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
        assert info.converged and info.contact_count == 0
    assert backend.geometry(s).g[2] == pytest.approx(3.0, abs=0.01)


def test_sliding_along_the_bore_wall_obeys_coulomb():
    """The round end: a flat end's tilted entry at this offset jams here (open, backends/mujoco/README.md)."""
    from dataclasses import replace

    from rodforesight.core.task import RodEndSpec, TaskSpec

    t = TaskSpec()
    backend = MujocoBackend(replace(t, rod=replace(t.rod, end=RodEndSpec(shape="hemisphere"))))
    case = InsertionCase("tilted", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (0.8, 0.3, -3.0, 2.0, -1.5), 0)
    s = backend.reset(case)
    for _ in range(14):
        s, info = backend.step(s, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    f = info.contact_force_n
    normal = np.hypot(f[0], f[2])
    assert normal > 1.0
    assert -f[1] / normal == pytest.approx(backend.task.contact.mu_dynamic, rel=0.05)


def test_options_are_validated():
    with pytest.raises(ValueError, match="timestep"):
        MujocoOptions(timestep=-1.0)
    with pytest.raises(ValueError, match="friction"):
        MujocoOptions(friction="kinetic")
    with pytest.raises(ValueError, match="unknown mujoco option 'dt'"):
        MujocoOptions.from_options({"dt": 1e-3})


def test_peak_bending_strain_of_an_arc():
    from rodforesight.core.geometry import peak_bending_strain

    rho = 500.0  # mm
    ang = np.linspace(0.0, 100.0 / rho, 21)
    pts = np.stack([rho * (1 - np.cos(ang)), rho * np.sin(ang), 0 * ang], 1)
    assert peak_bending_strain(pts, 2.0) == pytest.approx(2.0 / rho, rel=1e-3)


def test_a_run_requiring_plasticity_gets_capability_error():
    from rodforesight.core.backend import CapabilityError
    from rodforesight.core.registry import get_registry

    with pytest.raises(CapabilityError, match="plasticity"):
        get_registry().create("backends", "mujoco", require=["plasticity"])
    with pytest.raises(ValueError, match="mujoco.require"):
        MujocoOptions(require=("elasticity",))
    assert MujocoBackend(require=["statics", "friction"]).options.require == ("statics", "friction")
