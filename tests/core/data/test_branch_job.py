"""Matched branches of a stored demonstration: the replay reproduces it, every panel has K rolled-out chunks."""

from __future__ import annotations

import numpy as np
import torch

from rodforesight.core.config import EXPERT_STAGE2, load_config
from rodforesight.core.data.branches import BranchJob, branch_job, sample_digest
from rodforesight.core.data.collect import CollectJob, collect_job, demo_case, val_cells
from rodforesight.core.learning.checkpoint import save_checkpoint
from rodforesight.policies.diffusion.configuration import DiffusionConfig
from rodforesight.policies.diffusion.modeling import DiffusionModel


def test_replay_is_bit_identical_and_branches_are_rolled_out(tmp_path):
    torch.manual_seed(0)
    tiny = DiffusionConfig.from_profile("compact", encoder_channels=(8, 8), feature_dim=16, cond_dim=32,
                                        unet_channels=(16, 32), step_embed_dim=16)
    ckpt = save_checkpoint(tmp_path / "policy.safetensors", DiffusionModel(tiny), {"epoch": 0})
    cfg = load_config(overrides=list(EXPERT_STAGE2))  # demonstrations are the expert's
    held = val_cells(cfg.cases, cfg.seed)
    case = demo_case(2, cfg.cases, cfg.seed).to_dict()
    stored = collect_job(CollectJob(2, case, cfg.to_dict(), held))["samples"]
    policy = {"type": "diffusion", "options": {"checkpoint": str(ckpt), "threads": 1}}
    digest = sample_digest(stored["frames"], stored["actions"])
    res = branch_job(BranchJob(2, case, cfg.to_dict(), held, policy, digest))
    assert res["success"], res
    p = res["samples"]
    n, k, h = len(stored["g"]), cfg.task.stage2.proposals, cfg.task.stage2.horizon
    assert p["actions"].shape == (n, k, h, 6) and p["future_g"].shape == (n, k, h, 5)
    assert np.array_equal(p["frames"], stored["frames"]), "frames once per panel, the demonstration's own"
    assert np.allclose(p["g"], stored["g"]), "each panel starts at the expert's committed state"
    assert p["action_valid"].mean() > 0.95
    # what a non-privileged model knows of the source: the perception estimate (typically within a mm and a
    # degree of the truth; a mask outlier can be far off) and the case's grasp lever
    assert np.isfinite(p["estimate"]).all() and np.median(np.abs(p["estimate"] - p["g"])) < 1.0
    task = cfg.task
    assert np.allclose(p["lever_mm"], task.rod.length_mm - task.grasp.centre(case["grasp"], task.rod))
    # the K proposals differ (each from its own noise) and so do their outcomes
    assert np.ptp(p["future_g"][:, :, -1, 0], axis=1).max() > 0
    wrong = branch_job(BranchJob(2, case, cfg.to_dict(), held, policy, "0" * 64))
    assert not wrong["success"] and "differs" in wrong["failure"]


def test_controller_branches_start_where_the_controller_went(tmp_path):
    """With a controller the panels are cut from its own episode (failed or not), not the demonstration's."""
    torch.manual_seed(0)
    tiny = DiffusionConfig.from_profile("compact", encoder_channels=(8, 8), feature_dim=16, cond_dim=32,
                                        unet_channels=(16, 32), step_embed_dim=16, num_inference_steps=2)
    ckpt = save_checkpoint(tmp_path / "policy.safetensors", DiffusionModel(tiny), {"epoch": 0})
    cfg = load_config(overrides=list(EXPERT_STAGE2))
    short = load_config(overrides=[*EXPERT_STAGE2, "task.stage2.budget=24"])  # the controller's episode, cut short
    held = val_cells(cfg.cases, cfg.seed)
    case = demo_case(2, cfg.cases, cfg.seed).to_dict()
    stored = collect_job(CollectJob(2, case, cfg.to_dict(), held))["samples"]
    policy = {"type": "diffusion", "options": {"checkpoint": str(ckpt), "threads": 1}}
    controller = {"stage2": policy, "world_model": {"type": "rigid-lever", "options": {}},
                  "selector": {"type": "paper", "options": {}}}
    res = branch_job(BranchJob(2, case, short.to_dict(), held, policy, "", controller=controller))
    assert res["success"], res
    p = res["samples"]
    info = p["info"]
    assert info["controller_success"] is False and info["controller_failure"]  # an untrained policy fails
    assert len(p["g"]) >= 2 and p["actions"].shape[1:] == (cfg.task.stage2.proposals, cfg.task.stage2.horizon, 6)
    assert np.allclose(p["g"][0], stored["g"][0], atol=1e-6), "both start at the same committed hand-off"
    n = min(len(p["g"]), len(stored["g"]))
    assert np.abs(p["g"][1:n] - stored["g"][1:n]).max() > 1e-3, "then the controller goes its own way"
