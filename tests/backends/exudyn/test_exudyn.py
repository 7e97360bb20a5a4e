"""Exudyn backend physics: hole distance, statics vs closed form, and agreement with MuJoCo in contact."""

import math

import numpy as np
import pytest

from rodforesight.backends.exudyn.backend import ExudynBackend, ExudynOptions
from rodforesight.backends.exudyn.hole import hole_distance
from rodforesight.core.backend import StaticsProblem
from rodforesight.core.cases import InsertionCase
from rodforesight.core.materials import MATERIALS

pytest.importorskip("exudyn")
R, D, W, B = 2.5, 20.0, 20.0, 30.0


@pytest.mark.parametrize(
    "p, dist, normal",
    [
        ((0.0, 5.0, 0.0), 2.5, (-1.0, 0.0, 0.0)),  # on the axis: the bore wall (any direction; +x chosen)
        ((1.0, 5.0, 0.0), 1.5, (-1.0, 0.0, 0.0)),
        ((0.0, 18.0, 0.3), 2.0, (0.0, -1.0, 0.0)),  # the bottom is nearer than the wall
        ((6.0, -1.5, 0.0), 1.5, (0.0, -1.0, 0.0)),  # in front of the face
        (
            (0.0, -4.0, -1.0),
            math.hypot(1.5, 4.0),
            (0.0, -4.0 / math.hypot(1.5, 4.0), 1.5 / math.hypot(1.5, 4.0)),
        ),
        ((0.0, 4.0, 3.0), -0.5, (0.0, 0.0, -1.0)),  # inside the block, 0.5 behind the wall
    ],
)
def test_hole_distance(p, dist, normal):
    d, n = hole_distance(np.asarray(p, dtype=float), R, D, W, B)
    assert d == pytest.approx(dist)
    assert np.allclose(n, normal, atol=1e-12)


@pytest.fixture(scope="module")
def backend():
    return ExudynBackend()


@pytest.mark.parametrize("material, force", [("aisi304", 1.0), ("pa66", 0.05)])
def test_statics_tip_force_within_a_tenth_of_a_percent(backend, material, force):
    mat = MATERIALS[material]
    r = backend.statics(StaticsProblem(material=mat, tip_force_n=(0.0, 0.0, -force)))
    EI = mat.young * np.pi * 0.002**4 / 4
    closed = force * 0.09**3 / (3 * EI) * 1e3
    assert r.converged
    assert -r.tip_displacement_mm[2] / closed == pytest.approx(1.0, abs=0.001)  # measured +0.034 % (shear)


def test_statics_tip_moment_rotation(backend):
    mat = MATERIALS["aisi304"]
    M = 0.05
    r = backend.statics(StaticsProblem(material=mat, tip_moment_nm=(M, 0.0, 0.0)))
    EI = mat.young * np.pi * 0.002**4 / 4
    assert r.tip_displacement_mm[2] == pytest.approx(M * 0.09**2 / (2 * EI) * 1e3, rel=0.002)
    assert r.tip_rotation_deg[0] == pytest.approx(math.degrees(M * 0.09 / EI), rel=0.002)


def test_wall_contact_agrees_with_mujoco(backend):
    """A tilted rod sliding along the bore: the lateral force and Coulomb ratio of MuJoCo.

    The lateral force depends on the contact compliance (the imposed interference is ~0.1 mm): with a
    1e5 N/m penalty Exudyn read 12 % less than MuJoCo; at the default 1e6 N/m, 0.8 %.
    """
    from rodforesight.backends.mujoco.backend import MujocoBackend

    case = InsertionCase("tilted", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (0.8, 0.3, -3.0, 2.0, -1.5), 0)
    out = {}
    # the round end, which both engines model alike here; a flat end's tilted entry differs between them
    # (backends/mujoco/README.md)
    task = _hemisphere_task()
    for b in (ExudynBackend(task), MujocoBackend(task)):
        s = b.reset(case)
        for _ in range(12):
            s, info = b.step(s, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
            assert info.converged, info.reason
        out[b.name] = (b.geometry(s).g, info.contact_force_n)
    (ge, fe), (gm, fm) = out["exudyn"], out["mujoco"]
    ne, nm = np.hypot(fe[0], fe[2]), np.hypot(fm[0], fm[2])
    assert ne == pytest.approx(nm, rel=0.03)
    assert -fe[1] / ne == pytest.approx(task.contact.mu_dynamic, rel=0.03)
    assert np.abs(ge[:2] - gm[:2]).max() < 0.02  # tip x, z (mm): measured 5 µm


def test_options_are_validated():
    with pytest.raises(ValueError, match="spectral_radius"):
        ExudynOptions(spectral_radius=2.0)
    with pytest.raises(ValueError, match="unknown exudyn option 'h'"):
        ExudynOptions.from_options({"h": 1e-3})


def test_a_run_requiring_plasticity_gets_capability_error():
    from rodforesight.core.backend import CapabilityError
    from rodforesight.core.registry import get_registry

    with pytest.raises(CapabilityError, match="plasticity"):
        get_registry().create("backends", "exudyn", require=["plasticity"])
    with pytest.raises(CapabilityError, match="barrier_contact"):
        ExudynBackend(require=["barrier_contact"])
    with pytest.raises(ValueError, match="exudyn.require"):
        ExudynOptions(require=("elasticity",))


def _stalled_contact_step():
    """A committed state in tight bore contact (carbon-epoxy rod, 6.65 s into a learned-controller run) and
    the control that modified Newton cannot solve to the tolerance, even at the minimum step."""
    from pathlib import Path

    from rodforesight.backends.exudyn.backend import ExudynState, ModelKey

    d = np.load(Path(__file__).parent / "data" / "stalled_contact_step.npz")
    key = ModelKey(str(d["material"]), float(d["diameter_mm"]), int(d["grasp"]))
    state = ExudynState(float(d["time"]), key, d["q"], d["v"], d["gripper_position_mm"], d["gripper_rotation"])
    return state, d["action"], float(d["dt"])


def _hemisphere_task():
    from dataclasses import replace

    from rodforesight.core.task import RodEndSpec, TaskSpec

    t = TaskSpec()
    return replace(t, rod=replace(t.rod, end=RodEndSpec(shape="hemisphere")))


def test_a_control_modified_newton_cannot_solve_is_solved_by_full_newton():
    """Recorded with a round end and friction regularised below 0.1 mm/s, where modified Newton stalls."""
    state, action, dt = _stalled_contact_step()
    task = _hemisphere_task()
    _, failed = ExudynBackend(task, full_newton_retry=False, friction_velocity=1e-4).step(state, action, dt)
    assert not failed.converged
    assert "modified Newton at the minimum step" in failed.reason
    new, info = ExudynBackend(task, friction_velocity=1e-4).step(state, action, dt)
    assert info.converged, info.reason
    assert info.extras["solver_attempts"] == 2
    assert np.all(np.isfinite(new.q)) and np.all(np.isfinite(new.v))
    # still in contact with the bore, penetrating far less than the penalty's 5 µm onset scale times ten
    assert info.contact_count > 0
    assert 0.0 < info.extras["max_penetration_mm"] < 0.05
    assert np.allclose(new.gripper_position_mm, state.gripper_position_mm + action[:3])


def test_the_default_friction_regularisation_solves_that_control_with_modified_newton():
    state, action, dt = _stalled_contact_step()
    new, info = ExudynBackend(_hemisphere_task()).step(state, action, dt)
    assert info.converged and info.extras["solver_attempts"] == 1
    assert info.contact_count > 0 and 0.0 < info.extras["max_penetration_mm"] < 0.05
