"""DART collection: the physics executes the noisy expert, samples keep the clean expert chunk as label."""

from __future__ import annotations

import numpy as np

from rodforesight.core.config import load_config
from rodforesight.core.data.collect import CollectJob, collect_job, demo_case, val_cells


def test_noisy_execution_clean_labels_and_off_nominal_counts():
    cfg = load_config(overrides=['stage2.type="noisy-expert"', "stage2.options.noise=0.3", 'world_model.type="none"'])
    case = demo_case(1, cfg.cases, cfg.seed)
    res = collect_job(CollectJob(1, case.to_dict(), cfg.to_dict(), val_cells(cfg.cases, cfg.seed)))
    assert res["success"], res["failure"]
    s = res["samples"]
    labels = s["actions"]
    assert np.all(s["action_valid"] == 1)
    b = cfg.task.stage2.bounds
    assert np.all(labels >= b.low_array - 1e-12) and np.all(labels <= b.high_array + 1e-12)
    # clean expert chunks are smooth: consecutive label actions change far less than the executed noise
    assert np.abs(np.diff(labels, axis=1)).max() < 0.5 * (b.high_array - b.low_array).max()
    info = s["info"]
    # the perturbed execution takes the rod off the axis and into contact (the clean expert never does)
    assert 0 < info["contact_samples"] <= len(labels) and 0 < info["off_nominal_samples"] <= len(labels)
