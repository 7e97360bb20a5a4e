"""InsertionEnv: Gymnasium conformance, stage rules, budgets and clipping over the cosserat backend."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rodforesight.core.cases import InsertionCase
from rodforesight.core.geometry import straight_pose
from rodforesight.core.rollout.env import InsertionEnv

FAR = InsertionCase("far", "aisi304", 4.0, 0, (-8.0, 6.0, 8.0), (10.0, -6.0, -70.0, 8.0, -5.0), 3)
NEAR = InsertionCase("near", "aisi304", 4.0, 1, (8.0, -6.0, -8.0), (0.5, -0.4, -10.3, 1.0, -1.2), 4)
ENTRY = InsertionCase("entry", "c11000", 4.0, 2, (24.0, 6.0, 24.0), (0.0, 0.0, -1.0, 0.0, 0.0), 5)


@pytest.fixture(scope="module")
def oracle_env():
    return InsertionEnv(segmenter="oracle", resolution=32)


def test_passes_the_gymnasium_env_checker():
    env = InsertionEnv(resolution=32)  # default noisy segmenter, cosserat backend
    check_env(env, skip_render_check=True)


def test_registered_with_gymnasium_and_rgb_array_render_passes_the_checker():
    import gymnasium

    from rodforesight.core.rollout.env import ENV_ID

    env = gymnasium.make(ENV_ID, segmenter="oracle", resolution=32, render_mode="rgb_array").unwrapped
    assert isinstance(env, InsertionEnv)
    check_env(env)
    env.reset(seed=0, options={"case": FAR})
    img = env.render()
    assert img.shape == (32, 64, 3) and img.dtype == np.uint8
    with pytest.raises(ValueError, match="render_mode"):
        InsertionEnv(render_mode="human")


def test_observation_and_info(oracle_env):
    obs, info = oracle_env.reset(seed=0, options={"case": FAR})
    assert oracle_env.observation_space.contains(obs)
    assert obs["valid"] == 1 and obs["side"].shape == (32, 32)
    assert set(np.unique(obs["side"])) >= {0, 1, 3}
    np.testing.assert_allclose(info["g"], FAR.initial_g, atol=1e-6)
    assert info["converged"] and not info["clipped"] and info["stage"] == 1 and info["case"] == "far"
    # the true geometry in info is the backend's, not the estimate
    np.testing.assert_allclose(info["g"], oracle_env.backend.geometry(oracle_env.state).g)


def test_actions_are_clipped_to_the_stage_bounds_and_reported(oracle_env):
    oracle_env.reset(seed=0, options={"case": FAR, "stage": 1})
    _, _, _, _, info = oracle_env.step(np.array([2.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    assert info["clipped"]
    np.testing.assert_allclose(info["action"], [1.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    # a free rigid translation moves the tip by the clipped amount (gravity sag aside)
    assert info["g"][0] == pytest.approx(FAR.initial[0] + 1.0, abs=0.05)
    assert info["g"][2] == pytest.approx(FAR.initial[2] + 0.5, abs=0.05)
    oracle_env.reset(seed=0, options={"case": FAR, "stage": 2})
    _, _, _, _, info = oracle_env.step(np.array([0.7, -0.3, 0.2, 0.0, 1.5, 0.0]))
    assert info["clipped"]
    np.testing.assert_allclose(info["action"], [0.5, 0.0, 0.2, 0.0, 1.0, 0.0])
    _, _, _, _, info = oracle_env.step(np.array([0.1, 0.1, 0.0, 0.0, 0.0, 0.0], dtype=np.float32))
    assert not info["clipped"]
    g = info["g"]  # a non-finite action is a recorded failed step (RodBackend contract), never an exception
    _, _, _, _, info = oracle_env.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert info["converged"] is False and np.array_equal(info["g"], g)


def test_stage1_handoff_needs_five_stationary_valid_frames(oracle_env):
    oracle_env.reset(seed=0, options={"case": NEAR, "stage": 1})
    # moving inside the tolerances does not count; five zero motions then hand off
    _, _, term, _, info = oracle_env.step(np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0]))
    assert not term and info["stationary"] == 0
    for k in range(1, 6):
        _, reward, term, trunc, info = oracle_env.step(np.zeros(6))
        assert info["stationary"] == k
        assert term == (k == 5) and not trunc
    assert info["success"] and info["failure"] is None and reward > 0.5


def test_stage1_zero_controls_are_not_motions_but_are_capped_at_twice_the_budget(oracle_env):
    oracle_env.reset(seed=0, options={"case": FAR, "stage": 1})
    for _ in range(201):
        _, reward, term, trunc, info = oracle_env.step(np.zeros(6))
        assert not term
        if trunc:
            break
    assert info["step"] == 200 and info["motions"] == 0
    assert trunc and info["failure"] == "control_budget" and reward < -0.5


def test_stage1_motion_budget_refuses_the_motion_after_the_hundredth(oracle_env):
    oracle_env.reset(seed=0, options={"case": FAR, "stage": 1})
    wiggle = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    for k in range(100):
        _, _, term, trunc, info = oracle_env.step(wiggle * (-1) ** k)
        assert not (term or trunc), info["failure"]
    _, _, term, trunc, info = oracle_env.step(np.zeros(6))  # holding is still allowed
    assert not (term or trunc) and info["motions"] == 100
    before = oracle_env.state.time
    _, reward, term, trunc, info = oracle_env.step(wiggle)
    assert trunc and not term and info["failure"] == "motion_budget" and reward < -0.5
    assert oracle_env.state.time == before and info["motions"] == 100  # the refused motion was not executed


def test_stage2_success_rule(oracle_env):
    oracle_env.reset(seed=0, options={"case": ENTRY, "stage": 2})
    for _ in range(160):
        _, _, term, trunc, info = oracle_env.step(np.array([0.0, 0.25, 0.0, 0.0, 0.0, 0.0]))
        if term or trunc:
            break
    assert term and info["success"]
    g = info["g"]
    assert g[2] >= 15.0 and np.hypot(g[0], g[1]) <= 0.5 and np.hypot(g[3], g[4]) <= 2.0
    assert g[2] < 15.0 + 0.25 + 1e-6  # it stopped at the first step past the depth


def test_stage2_recovery_budget_on_lost_tracking():
    env = InsertionEnv(
        segmenter="noisy", segmenter_options={"lose_prob": 1.0, "max_lost_frames": 1}, resolution=32, stage=2
    )
    obs, _ = env.reset(seed=1, options={"case": ENTRY})
    assert obs["valid"] == 0
    for _ in range(20):
        obs, _, term, _, info = env.step(np.zeros(6))
        assert obs["valid"] == 0 and not obs["side"].any()
        if term:
            break
    assert info["step"] == env.task.stage2.recovery_budget and info["failure"] == "recovery_budget"


def test_stage2_recovery_count_resets_on_a_valid_observation():
    env = InsertionEnv(
        segmenter="noisy", segmenter_options={"lose_prob": 0.3, "max_lost_frames": 3}, resolution=16, stage=2
    )
    env.reset(seed=2, options={"case": ENTRY})
    run = invalid = 0
    for _ in range(60):
        obs, _, term, _, info = env.step(np.zeros(6))
        run = run + 1 if obs["valid"] == 0 else 0
        invalid += obs["valid"] == 0
        assert info["invalid_count"] == run
        assert (info["failure"] == "recovery_budget") == (run >= env.task.stage2.recovery_budget)
        if term:
            break
    assert invalid > 10  # more invalid frames than the budget, but never ten in a row


def test_stage2_can_start_from_a_committed_state(oracle_env):
    oracle_env.reset(seed=0, options={"case": NEAR, "stage": 1})
    for _ in range(3):
        oracle_env.step(np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    state, g1 = oracle_env.state, oracle_env.geometry.g.copy()
    _, info = oracle_env.reset(seed=0, options={"case": NEAR, "stage": 2, "state": state})
    np.testing.assert_allclose(info["g"], g1)
    assert info["stage"] == 2 and info["step"] == 0
    assert oracle_env.state is not state  # a copy: the hand-off state stays reusable


def test_from_config_uses_the_run_config():
    from rodforesight.core.config import load_config

    cfg = load_config(overrides=["segmenter.type=oracle"])
    env = InsertionEnv.from_config(cfg, resolution=16, stage=2)
    assert env.names == {"backend": "cosserat", "segmenter": "oracle", "renderer": "raycast"}
    assert env.default_stage == 2 and env.observation_space["side"].shape == (16, 16)


def test_reset_is_deterministic_and_validates_options():
    env = InsertionEnv(resolution=32)
    a, ia = env.reset(seed=5)
    b, ib = env.reset(seed=5)
    assert ia["case"] == ib["case"]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(ValueError, match="unknown"):
        env.reset(options={"cases": "id-000"})
    with pytest.raises(ValueError, match="stage"):
        env.reset(options={"stage": 3})
    with pytest.raises(ValueError, match="stage"):
        InsertionEnv(stage=0)
    _, info = env.reset(options={"case": "id-007"})
    assert info["case"] == "id-007"


def test_wrist_camera_follows_the_gripper(oracle_env):
    oracle_env.reset(seed=0, options={"case": FAR})
    cam0 = oracle_env.observation.wrist.camera
    oracle_env.step(np.array([1.0, 0.0, -1.0, 0.0, 0.0, 0.0]))
    cam1 = oracle_env.observation.wrist.camera
    np.testing.assert_allclose(cam1.position - cam0.position, [1.0, 0.0, -1.0], atol=1e-9)
    side0 = oracle_env.observation.side.camera
    np.testing.assert_allclose(side0.position, oracle_env.renderer.side.position)
    # and the pose the env reports is the straight pose of the case at reset
    pose = straight_pose(FAR.initial_g, oracle_env.task.rod.length_mm)
    assert np.allclose(oracle_env.backend.geometry(oracle_env.backend.reset(FAR)).tip, pose.tip_mm, atol=1e-6)


def test_a_nonconverged_transition_ends_the_episode_as_a_failure():
    from rodforesight.core.backend import StepInfo

    env = InsertionEnv(segmenter="oracle", resolution=16)
    env.reset(seed=0, options={"case": FAR})
    before = env.state
    # the backend contract: a physical failure returns the input state and converged=False
    env.backend.step = lambda state, action, dt: (state, StepInfo(converged=False, reason="line search failed"))
    _, reward, term, trunc, info = env.step(np.ones(6) * 0.1)
    assert term and not trunc and info["failure"] == "nonconvergence" and not info["converged"]
    assert info["reason"] == "line search failed" and reward < -0.5
    assert env.state is before
    np.testing.assert_allclose(info["g"], FAR.initial_g, atol=1e-6)


def test_stage2_observes_after_each_executed_prefix_and_each_hold(oracle_env):
    renders = []
    render = oracle_env.renderer.render
    oracle_env.renderer.render = lambda *a, **k: renders.append(1) or render(*a, **k)
    oracle_env.reset(seed=0, options={"case": ENTRY, "stage": 2})
    push = np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    seen = [oracle_env.step(push)[4]["observed"] for _ in range(8)]
    execute = oracle_env.task.stage2.execute
    assert seen == [(i + 1) % execute == 0 for i in range(8)]
    assert oracle_env.step(np.zeros(6))[4]["observed"]  # a hold always observes
    assert oracle_env.step(push, observe=True)[4]["observed"]  # the caller names a prefix end
    assert not oracle_env.step(push, observe=False)[4]["observed"]
    assert len(renders) == 1 + sum(seen) + 2  # reset, prefix ends, the hold, the named end


def test_stage1_observes_after_every_control(oracle_env):
    oracle_env.reset(seed=0, options={"case": NEAR, "stage": 1})
    assert all(oracle_env.step(np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0]), observe=False)[4]["observed"]
               for _ in range(5))
