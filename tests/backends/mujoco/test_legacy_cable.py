"""The legacy cable-plugin rod (MuJoCo < 4): chosen automatically, same statics, steps and branches.

Runs in the side environment of ``.ci/mujoco3.sh`` (newest MuJoCo 3.x); skipped under MuJoCo >= 4
unless ``RODFORESIGHT_REQUIRE_LEGACY=1`` demands it.
"""

import os

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
LEGACY = int(mujoco.__version__.split(".")[0]) < 4
if not LEGACY:
    if os.environ.get("RODFORESIGHT_REQUIRE_LEGACY") == "1":
        raise RuntimeError(f"legacy path required but mujoco {mujoco.__version__} is installed")
    pytest.skip("legacy cable path needs mujoco < 4 (run .ci/mujoco3.sh)", allow_module_level=True)

from rodforesight.backends.mujoco.backend import MujocoBackend  # noqa: E402
from rodforesight.backends.mujoco.model import rod_path  # noqa: E402
from rodforesight.core.backend import StaticsProblem  # noqa: E402
from rodforesight.core.cases import InsertionCase  # noqa: E402
from rodforesight.core.materials import MATERIALS  # noqa: E402


def test_cable_path_is_chosen():
    assert rod_path() == "cable"


def test_cable_statics_small_deflection_within_2_percent():
    mat = MATERIALS["aisi304"]
    p = StaticsProblem(material=mat, tip_force_n=(0.0, 0.0, -1.0))
    r = MujocoBackend().statics(p)
    EI = mat.young * np.pi * 0.002**4 / 4
    ref = 1.0 * (p.free_length_mm * 1e-3) ** 3 / (3 * EI) * 1e3
    assert r.converged, r.reason
    assert abs(-r.tip_displacement_mm[2] / ref - 1) < 0.02, (r.tip_displacement_mm, ref)


def test_cable_steps_and_branches_exactly():
    b = MujocoBackend()
    case = InsertionCase("legacy", "aisi304", 4.0, 0, (0.0, 0.0, 0.0), (0.5, 0.0, -8.0, 0.0, 0.0), 0)
    s0 = b.reset(case)
    g0 = b.geometry(s0)
    assert np.allclose(g0.g, case.initial_g, atol=1e-6)
    s1, info = b.step(s0, np.array([0.0, 0.25, 0.0, 0.0, 0.0, 0.0]))
    assert info.converged, info.reason
    assert b.geometry(s1).g[2] == pytest.approx(-7.75, abs=0.02)
    s2, _ = b.step(s0.copy(), np.array([0.0, 0.25, 0.0, 0.0, 0.0, 0.0]))
    assert np.array_equal(s1.physics, s2.physics)


def test_cable_sliding_in_the_bore_matches_the_flexcomp_rod():
    """The tilted rod pushed 6 mm along the bore ends where MuJoCo 4's flexcomp rod and Exudyn put it:
    tip (x, z) = (0.481, 0.179) mm (flexcomp, MuJoCo 4.0.1) and (0.476, 0.179) mm (Exudyn 1.13.6)."""
    b = MujocoBackend()
    case = InsertionCase("tilted", "aisi304", 4.0, 1, (0.0, 0.0, 0.0), (0.8, 0.3, -3.0, 2.0, -1.5), 0)
    s = b.reset(case)
    for _ in range(12):
        s, info = b.step(s, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
        assert info.converged, info.reason
    g = b.geometry(s).g
    assert info.contact_count > 0
    assert np.abs(g[:2] - [0.481, 0.179]).max() < 0.03  # measured 0.013 mm with MuJoCo 3.17.0
    assert g[2] == pytest.approx(3.0, abs=0.02)
