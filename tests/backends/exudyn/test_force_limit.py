"""The force-limited robot on Exudyn: the flat end jammed on the entry edge stops at 20 N, recorded."""

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("exudyn")

from force_limit_jam import DT, JAM, check_limited_jam, push, task  # noqa: E402

from rodforesight.backends.exudyn.backend import ExudynBackend  # noqa: E402


def test_jam_stalls_at_the_force_limit_recorded_and_converged():
    check_limited_jam(ExudynBackend(task()))


def test_displacement_mode_pushes_past_the_limit():
    _, _, infos = push(ExudynBackend(task(mode="displacement")), 4)
    assert max(i.grasp_force_n for i in infos) > 100.0 and all(i.limited is None for i in infos)


def test_below_the_limit_the_limited_run_is_the_displacement_run():
    _, a, _ = push(ExudynBackend(task()), 2)
    _, b, _ = push(ExudynBackend(task(mode="displacement")), 2)
    assert (a.q == b.q).all()


def test_the_band_holds_the_exact_gripper_pose_at_every_fraction_of_a_control():
    """A control cut at fraction f commits the gripper at c0 + f·a, rotvec(f·dR)·R0; the band must be there
    too, not at a linear blend of the start and end coordinates (off by second order in the rotation)."""
    from rodforesight.core.geometry import rotvec_to_matrix

    be = ExudynBackend(task())
    s = be.reset(replace(JAM, initial=(0.0, 0.0, -40.0, 0.0, 0.0)))
    m = be._model(s.key)
    a = np.array([0.5, 1.0, -0.3, 20.0, 0.0, 10.0])
    m.drive(s.gripper_position_mm, s.gripper_rotation, a, s.time, DT)
    start, end = m.drive_at(s.time), m.drive_at(s.time + DT)
    for f in (0.25, 0.5, 0.8):
        pose = (s.gripper_position_mm + f * a[:3], rotvec_to_matrix(np.radians(f * a[3:])) @ s.gripper_rotation)
        exact = m.band_targets(*pose)
        np.testing.assert_allclose(m.drive_at(s.time + f * DT), exact, atol=1e-12)
        assert np.abs(start + f * (end - start) - exact).max() > 1e-5  # a linear blend would be off
    after, info = be.step(s, a, DT)  # free space: the whole control, the band where the gripper ends
    assert info.converged and info.executed_fraction == 1.0
    band = np.array([after.q[m.mbs.GetNodeODE2Index(m.nodes[i]):][:6] for i in m.band])
    np.testing.assert_allclose(band, m.band_targets(after.gripper_position_mm, after.gripper_rotation), atol=1e-9)
