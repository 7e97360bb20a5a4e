"""One conformance suite that every registered backend must pass.

Parametrised over the registry's backend names (a third-party backend is checked the same way). Each
check takes a few steps only: API shape, state copy semantics, determinism, the hole-frame and tilt
conventions, reported nonconvergence, declared capabilities, and the small-deflection cantilever
against F L^3 / (3 E I) within 2 % for the free length.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from rodforesight.core.backend import (
    Capabilities,
    CapabilityError,
    RodBackend,
    RodState,
    StaticsProblem,
    StaticsResult,
    StepInfo,
)
from rodforesight.core.cases import InsertionCase
from rodforesight.core.geometry import Geometry, rotvec_to_matrix, straight_pose
from rodforesight.core.materials import MATERIALS
from rodforesight.core.registry import get_registry
from rodforesight.core.task import TaskSpec

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    NAMES = get_registry().names("backends")

FAR = InsertionCase("conf-far", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (3.0, -2.0, -60.0, 4.0, -3.0), 7)


@pytest.fixture(scope="module", params=NAMES)
def backend(request) -> RodBackend:
    return get_registry().create("backends", request.param, task=TaskSpec())


def test_some_backends_are_registered():
    assert {"exudyn", "mujoco"} <= set(NAMES)


def test_api_shape(backend):
    assert isinstance(backend, RodBackend)
    assert isinstance(backend.name, str) and backend.name
    assert isinstance(backend.capabilities, Capabilities)
    s = backend.reset(FAR)
    assert isinstance(s, RodState)
    new, info = backend.step(s, np.zeros(6))
    assert isinstance(new, RodState) and isinstance(info, StepInfo)
    assert info.converged, info.reason
    assert new.time == pytest.approx(s.time + 0.05)
    g = backend.geometry(new)
    assert isinstance(g, Geometry)
    assert g.g.shape == (5,) and g.centreline.ndim == 2 and g.centreline.shape[1] == 3
    assert np.all(np.isfinite(g.centreline))
    d = backend.describe()
    assert d["name"] == backend.name
    out = backend.step_batch([s, s.copy()], np.zeros((2, 6)))
    assert len(out) == 2 and all(i.converged for _, i in out)


def test_reset_geometry_matches_case_conventions(backend):
    task = TaskSpec()
    g = backend.geometry(backend.reset(FAR))
    assert np.allclose(g.g, FAR.initial_g, atol=1e-6)
    pose = straight_pose(FAR.initial_g, task.rod.length_mm)
    assert np.allclose(g.centreline[0], pose.point(0.0), atol=1e-6)  # s = 0 is the proximal end
    assert np.allclose(g.tip, pose.tip_mm, atol=1e-6)
    assert np.allclose(g.gripper_position, pose.point(task.grasp.centre(FAR.grasp, task.rod)), atol=1e-6)
    assert np.allclose(g.gripper_rotation @ [0, 1, 0], pose.axis, atol=1e-9)
    assert g.radius_mm == pytest.approx(2.0)


def test_step_does_not_mutate_and_copies_are_independent(backend):
    s = backend.reset(FAR)
    before = backend.geometry(s).centreline.copy()
    c = s.copy()
    a = np.array([0.2, 0.1, -0.1, 0.3, 0.0, -0.2])
    n1, _ = backend.step(s, a)
    assert np.array_equal(backend.geometry(s).centreline, before)
    assert s.time == 0.0
    n2, _ = backend.step(c, a)
    assert np.array_equal(backend.geometry(n1).centreline, backend.geometry(n2).centreline)
    # a branch from the same committed state is unaffected by a different sibling branch
    backend.step(s, -a)
    n3, _ = backend.step(s, a)
    assert np.array_equal(backend.geometry(n1).centreline, backend.geometry(n3).centreline)


def test_deterministic_across_instances(backend):
    other = get_registry().create("backends", backend.name, task=TaskSpec())
    acts = np.random.default_rng(FAR.seed).uniform(-0.3, 0.3, (3, 6))
    sa, sb = backend.reset(FAR), other.reset(FAR)
    for a in acts:
        sa, _ = backend.step(sa, a)
        sb, _ = other.step(sb, a)
    assert np.array_equal(backend.geometry(sa).centreline, other.geometry(sb).centreline)


@pytest.mark.parametrize(
    "action, index, expected",
    [
        ([1.0, 0, 0, 0, 0, 0], 0, 1.0),  # dx moves the tip along x
        ([0, 0, 1.0, 0, 0, 0], 1, 1.0),  # dz moves it along z
        ([0, 1.0, 0, 0, 0, 0], 2, 1.0),  # dy advances the depth d
        ([0, 0, 0, 1.0, 0, 0], 3, 1.0),  # rx tilts the axis toward +z: θx grows
        ([0, 0, 0, 0, 0, 1.0], 4, 1.0),  # rz tilts the axis toward -x: θz grows
    ],
)
def test_action_frame_conventions(backend, action, index, expected):
    s = backend.reset(FAR)
    g0 = backend.geometry(s).g
    s1, info = backend.step(s, np.asarray(action, dtype=float))
    assert info.converged, info.reason
    g1 = backend.geometry(s1)
    assert g1.g[index] - g0[index] == pytest.approx(expected, abs=0.03)
    # the rotation acts about the band centre: the gripper point stays, the tip swings about it
    a = np.asarray(action, dtype=float)
    R = rotvec_to_matrix(np.radians(a[3:]))
    c0 = backend.geometry(s).gripper_position
    assert np.allclose(g1.gripper_position, c0 + a[:3], atol=1e-9)
    tip_rigid = c0 + a[:3] + R @ (backend.geometry(s).tip - c0)
    assert np.linalg.norm(g1.tip - tip_rigid) < 0.05  # steel: sag under gravity is microns


def test_nonconvergence_is_reported_not_raised(backend):
    """Driving the grasp band 80 mm into the holder block in one step cannot be resolved."""
    case = InsertionCase("conf-wall", "aisi304", 4.0, 2, (0.0, 0.0, 0.0), (10.0, 0.0, -1.0, 0.0, 0.0), 1)
    s = backend.reset(case)
    before = backend.geometry(s).centreline.copy()
    out, info = backend.step(s, np.array([0.0, 80.0, 0.0, 0.0, 0.0, 0.0]))
    assert info.converged is False
    assert isinstance(info.reason, str) and info.reason
    assert np.array_equal(backend.geometry(out).centreline, before)
    assert out.time == s.time


def test_capabilities_are_enforced(backend):
    caps = backend.capabilities
    for name in ("statics", "plasticity", "barrier_contact", "friction", "batch"):
        if not getattr(caps, name):
            with pytest.raises(CapabilityError, match=name):
                caps.require(backend.name, **{name: True})
    if not caps.statics:
        with pytest.raises(CapabilityError):
            backend.statics(StaticsProblem(material=MATERIALS["aisi304"]))


@pytest.mark.parametrize("material, force", [("aisi304", 1.0), ("pa66", 0.05)])
def test_statics_small_deflection_tip_load(backend, material, force):
    if not backend.capabilities.statics:
        pytest.skip(f"{backend.name} declares no statics")
    mat = MATERIALS[material]
    p = StaticsProblem(material=mat, tip_force_n=(0.0, 0.0, -force), clamp_mm=10.0)
    r = backend.statics(p)
    assert isinstance(r, StaticsResult) and r.converged, r.reason
    EI = mat.young * np.pi * (0.5e-3 * p.diameter_mm) ** 4 / 4
    closed = force * (p.free_length_mm * 1e-3) ** 3 / (3 * EI) * 1e3
    assert -r.tip_displacement_mm[2] / closed == pytest.approx(1.0, abs=0.02)
    assert abs(r.tip_displacement_mm[2]) < 0.02 * p.free_length_mm  # small deflection indeed


# -- cross-backend agreement (every registered backend against every other) -------------------------------
PRE_CONTACT_TOL_MM = 0.01  # steel, free motion: rigid transport plus micrometre sag (measured <= 0.3 µm)


def test_backends_agree_on_small_deflection_statics():
    reg = get_registry()
    mat = MATERIALS["aisi304"]
    p = StaticsProblem(material=mat, tip_force_n=(0.0, 0.0, -1.0))
    tips = {}
    for n in NAMES:
        b = reg.create("backends", n, task=TaskSpec())
        if b.capabilities.statics:
            tips[n] = -b.statics(p).tip_displacement_mm[2]
    ref = max(tips.values())
    assert all(v / ref > 0.98 for v in tips.values()), tips


def test_backends_agree_on_a_pre_contact_trajectory():
    reg = get_registry()
    acts = np.random.default_rng(3).uniform(-1.0, 1.0, (6, 6))
    tips = {}
    for n in NAMES:
        b = reg.create("backends", n, task=TaskSpec())
        s = b.reset(FAR)
        path = []
        for a in acts:
            s, info = b.step(s, a)
            assert info.converged, (n, info.reason)
            path.append(b.geometry(s).tip)
        tips[n] = np.asarray(path)
    names = list(tips)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            dev = np.linalg.norm(tips[a] - tips[b], axis=1).max()
            assert dev < PRE_CONTACT_TOL_MM, (a, b, dev)
