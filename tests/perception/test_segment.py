"""Segmenters: the oracle is exact; the noisy error model has the configured statistics; tracking keeps
identities; everything is reproducible from the seed."""

import numpy as np
import pytest

from rodforesight.core.registry import get_registry
from rodforesight.core.task import TaskSpec
from rodforesight.perception.render import RayCastRenderer
from rodforesight.perception.scene import straight_geometry
from rodforesight.perception.segment import NoisyConfig, NoisySegmenter, components, jitter_boundary

TASK = TaskSpec()
QUIET = dict(boundary_flip_prob=0.0, blob_miss_prob=0.0, blob_add_rate=0.0, swap_prob=0.0, lose_prob=0.0)


@pytest.fixture(scope="module")
def frames():
    geom = straight_geometry(TASK, np.array([1.0, -1.0, -10.0, 2.0, -1.0]), 1)
    return RayCastRenderer(TASK, 64).render(geom, (8.0, 6.0, -8.0))


def test_registered_by_name():
    reg = get_registry()
    assert {"noisy", "oracle", "raycast", "geometry"} <= set(reg.names("perception"))
    assert isinstance(reg.create("perception", "noisy", seed=3), NoisySegmenter)


def test_oracle_is_exact(frames):
    obs = get_registry().create("perception", "oracle").segment(frames)
    assert obs.valid
    np.testing.assert_array_equal(obs.side_labels, frames.side.labels)
    np.testing.assert_array_equal(obs.wrist_depth, frames.wrist.depth)


def test_no_error_model_is_exact(frames):
    seg = NoisySegmenter(**QUIET)
    for _ in range(3):
        obs = seg.segment(frames)
        assert obs.valid
        np.testing.assert_array_equal(obs.side_labels, frames.side.labels)
        np.testing.assert_array_equal(obs.wrist_labels, frames.wrist.labels)


def test_boundary_jitter_rate_matches_its_expectation(frames):
    # a boundary pixel changes when it flips (p) and the picked neighbour (1 of 4) differs:
    # E[changes] = p * sum over pixels of (#different 4-neighbours / 4)
    labels, p, rng = frames.wrist.labels, 0.3, np.random.default_rng(0)
    pad = np.pad(labels, 1, mode="edge")
    h, w = labels.shape
    diff = sum(
        (pad[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] != labels).astype(float)
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))
    )
    expected_per_frame = p * diff.sum() / 4.0
    trials = 200
    changed = sum(int(np.sum(jitter_boundary(labels, p, rng) != labels)) for _ in range(trials))
    mean = changed / trials
    sigma = np.sqrt(expected_per_frame * (1 - p) / trials)  # binomial spread of the mean (upper bound)
    assert abs(mean - expected_per_frame) < 5 * sigma + 0.02 * expected_per_frame, (mean, expected_per_frame)
    assert np.all(jitter_boundary(labels, 0.0, rng) == labels)


def test_lost_tracking_fraction_matches_the_renewal_rate(frames):
    # each valid frame starts a loss of U{1..3} frames with probability p: lost fraction = 2p / (1 - p + 2p)
    p, n = 0.05, 3000
    seg = NoisySegmenter(**{**QUIET, "lose_prob": p, "max_lost_frames": 3, "tracking": False}, seed=7)
    valid = np.array([seg.segment(frames).valid for _ in range(n)])
    expected = 2 * p / (1 - p + 2 * p)
    assert abs((~valid).mean() - expected) < 0.025, ((~valid).mean(), expected)
    assert seg.stats["invalid"] == int((~valid).sum())
    # invalid frames carry no labels
    seg.reset(0)
    for _ in range(200):
        obs = seg.segment(frames)
        if not obs.valid:
            assert not obs.side_labels.any() and not obs.wrist_labels.any()


def test_added_blob_count_is_poisson_with_the_configured_rate(frames):
    rate, n = 0.5, 400
    seg = NoisySegmenter(**{**QUIET, "blob_add_rate": rate, "tracking": False}, seed=1)
    for _ in range(n):
        seg.segment(frames)
    mean = 2 * n * rate  # two views per frame
    assert abs(seg.stats["added"] - mean) < 4 * np.sqrt(mean)


def test_small_blobs_are_missed_at_the_configured_rate(frames):
    labels = frames.side.labels
    small = [m for _, m in components(labels) if m.sum() <= 6]
    assert small, "the side view at 64 px has small components (the hole)"
    seg = NoisySegmenter(**{**QUIET, "blob_miss_prob": 0.4, "tracking": False}, seed=2)
    for _ in range(500):
        seg.corrupt(labels)
    expected = 500 * 0.4 * len(small)
    assert abs(seg.stats["missed"] - expected) < 4 * np.sqrt(500 * len(small) * 0.24)


def test_tracker_restores_swapped_identities(frames):
    # every frame one whole component gets a wrong class; with tracking the identities come back
    seg = NoisySegmenter(**{**QUIET, "swap_prob": 1.0}, seed=4)
    untracked = NoisySegmenter(**{**QUIET, "swap_prob": 1.0, "tracking": False}, seed=4)
    seg.segment(frames)  # first frame: accepted as segmented
    seg._prev = {"side": frames.side.labels.copy(), "wrist": frames.wrist.labels.copy()}  # clean memory
    wrong_tracked = wrong_untracked = 0
    for _ in range(30):
        a, b = seg.segment(frames), untracked.segment(frames)
        for name in ("side", "wrist"):
            truth = getattr(frames, name).labels
            wrong_tracked += int(np.sum(getattr(a, name).labels != truth))
            wrong_untracked += int(np.sum(getattr(b, name).labels != truth))
    big_swaps = seg.stats["reassigned"]
    assert big_swaps > 10
    assert wrong_untracked > 0
    assert wrong_tracked < 0.2 * wrong_untracked, (wrong_tracked, wrong_untracked)


def test_tracker_drops_new_spurious_blobs(frames):
    seg = NoisySegmenter(**{**QUIET, "blob_add_rate": 2.0}, blob_radius_px=(1, 1), seed=5)
    seg.segment(frames)
    seg._prev = {"side": frames.side.labels.copy(), "wrist": frames.wrist.labels.copy()}
    for _ in range(20):
        seg.segment(frames)
    assert seg.stats["dropped"] > 0


def test_same_seed_same_stream(frames):
    a, b = NoisySegmenter(seed=11), NoisySegmenter(seed=11)
    for _ in range(10):
        oa, ob = a.segment(frames), b.segment(frames)
        assert oa.valid == ob.valid
        np.testing.assert_array_equal(oa.side_labels, ob.side_labels)
    a.reset(3)
    b.reset(3)
    np.testing.assert_array_equal(a.segment(frames).wrist_labels, b.segment(frames).wrist_labels)


@pytest.mark.parametrize(
    "field,value",
    [
        ("boundary_flip_prob", 1.5),
        ("blob_add_rate", -1.0),
        ("max_lost_frames", 0),
        ("blob_radius_px", (3, 1)),
    ],
)
def test_config_errors_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        NoisyConfig(**{field: value})


def test_unknown_option_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="'jitter' is unknown; allowed: boundary_flip_prob"):
        get_registry().create("perception", "noisy", jitter=0.1)
