"""Task model: materials, bounds, success rule and hole-frame geometry conventions."""

from __future__ import annotations

import numpy as np
import pytest

from rodforesight.core.geometry import (
    frame_from_tangent,
    g_from_tip,
    matrix_to_rotvec,
    rotvec_to_matrix,
    straight_pose,
    tangent_from_tilt,
    tilt_from_tangent,
)
from rodforesight.core.materials import MATERIALS, Material, get_material
from rodforesight.core.task import ActionBounds, GraspSpec, RodSpec, Stage2Spec, TaskSpec


def test_material_table():
    assert {m: round(MATERIALS[m].young / 1e9, 1) for m in MATERIALS} == {
        "aisi304": 193.0, "c11000": 117.0, "carbon_epoxy": 142.0, "al6061_t6": 68.9, "pa66": 3.5}
    assert 117e9 <= MATERIALS["carbon_epoxy"].young <= 193e9
    steel = get_material("aisi304")
    assert steel.tangent_modulus == pytest.approx(steel.young * steel.hardening_modulus
                                                  / (steel.young + steel.hardening_modulus))
    assert all(m.source for m in MATERIALS.values())
    with pytest.raises(ValueError, match="material='wood' is unknown"):
        get_material("wood")
    with pytest.raises(ValueError, match="poisson"):
        Material("x", 1e9, 0.7, 1000, 1e6, 0)


def test_stage2_bounds_and_success():
    s2 = Stage2Spec()
    a, clipped = s2.bounds.clip(np.array([1.0, -0.1, 0.2, 2.0, 0.0, -3.0]))
    assert clipped and a.tolist() == [0.5, 0.0, 0.2, 1.0, 0.0, -1.0]
    enc = s2.bounds.encode(a)
    assert np.all(np.abs(enc) <= 1) and np.allclose(s2.bounds.decode(enc), a)
    with pytest.raises(ValueError, match="non-finite"):
        s2.bounds.clip(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert s2.success([0.3, 0.3, 15.0, 1.0, 1.0])
    assert not s2.success([0.4, 0.4, 15.0, 1.0, 1.0])  # radial 0.57 mm
    assert not s2.success([0.0, 0.0, 14.9, 0.0, 0.0])
    assert not s2.success([0.0, 0.0, 16.0, 1.5, 1.5])  # tilt 2.12°
    with pytest.raises(ValueError):
        ActionBounds((0,) * 6, (-1,) * 6)


def test_grasp_bands():
    rod, grasp = RodSpec(), GraspSpec()
    assert [grasp.band(i, rod) for i in range(3)] == [(0, 10), (15, 25), (30, 40)]
    assert grasp.centre(2, rod) == 35
    with pytest.raises(ValueError, match="grasp=3"):
        grasp.band(3, rod)
    assert TaskSpec().with_diameter(3.0).rod.diameter_mm == 3.0


def test_tilt_convention_round_trip():
    rng = np.random.default_rng(0)
    for tx, tz in rng.uniform(-40, 40, (20, 2)):
        t = tangent_from_tilt(tx, tz)
        assert np.allclose(tilt_from_tangent(t), [tx, tz])
        R = frame_from_tangent(t)
        assert np.allclose(R[:, 1], t) and np.allclose(R.T @ R, np.eye(3))
    # rotating +y about +x by θ tilts toward +z: θx = θ
    assert np.allclose(tilt_from_tangent(rotvec_to_matrix([np.radians(10), 0, 0])[:, 1]), [10, 0])
    assert np.allclose(tilt_from_tangent(rotvec_to_matrix([0, 0, np.radians(10)])[:, 1]), [0, 10])


def test_rotvec_log_exp_inverse():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    v *= (rng.uniform(0, np.pi - 1e-3, 50) / np.linalg.norm(v, axis=1))[:, None]
    assert np.allclose(matrix_to_rotvec(rotvec_to_matrix(v)), v, atol=1e-9)
    assert np.allclose(matrix_to_rotvec(np.eye(3)), 0)


def test_straight_pose_reproduces_initial_g():
    g0 = np.array([3.0, -5.0, -70.0, 12.0, -8.0])
    pose = straight_pose(g0, 100.0)
    assert np.allclose(g_from_tip(pose.point(100.0), pose.axis), g0)
    assert np.linalg.norm(pose.point(100.0) - pose.point(0.0)) == pytest.approx(100.0)
