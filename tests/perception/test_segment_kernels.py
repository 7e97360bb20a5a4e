"""The compiled noisy segmenter against the pure-numpy reference (``perception_reference.segment``).

Components and the tracker are equal to the reference bit for bit given the same inputs; blob adds and
lost tracking consume the stream as the reference does (equal observations); the boundary jitter, blob
misses and swaps draw differently and agree in distribution (event rates per frame)."""

import numpy as np
import pytest
from perception_reference import segment as ref

from rodforesight.core.task import TaskSpec
from rodforesight.perception import segment as new_segment
from rodforesight.perception.render import RayCastRenderer
from rodforesight.perception.scene import straight_geometry
from rodforesight.perception.segment import NoisySegmenter, component_table, components, jitter_boundary

TASK = TaskSpec()
QUIET = dict(boundary_flip_prob=0.0, blob_miss_prob=0.0, blob_add_rate=0.0, swap_prob=0.0, lose_prob=0.0)
GS = ([1.0, -1.0, -10.0, 2.0, -1.0], [-2.0, 1.5, -25.0, -3.0, 2.0], [0.3, 0.2, 5.0, 0.5, -0.5])


@pytest.fixture(scope="module")
def frames64():
    renderer = RayCastRenderer(TASK, 64)
    return [renderer.render(straight_geometry(TASK, np.array(g), 1), (8.0, 6.0, -8.0)) for g in GS]


def _label_images(frames):
    rng = np.random.default_rng(0)
    images = [getattr(f, v).labels for f in frames for v in ("side", "wrist")]
    for _ in range(40):
        shape = tuple(int(n) for n in rng.integers(2, 40, 2))
        lab = np.zeros(shape, np.uint8)
        for k in range(1, 5):
            lab[rng.random(shape) < 0.2] = k
        images.append(lab)
    images.append(np.full((5, 7), 3, np.uint8))
    images.append(np.zeros((4, 4), np.uint8))
    return images


def test_components_equal_the_reference(frames64):
    for lab in _label_images(frames64):
        new, old = component_table(lab), ref.component_table(lab)
        assert [(c, k, n) for c, _, k, n in new] == [(c, k, n) for c, _, k, n in old]
        for (_, a, _, _), (_, b, _, _) in zip(new, old, strict=True):
            np.testing.assert_array_equal(a, b)
        for (ca, ma), (cb, mb) in zip(components(lab), ref.components(lab), strict=True):
            assert ca == cb
            np.testing.assert_array_equal(ma, mb)


def test_tracker_equals_the_reference_given_the_same_inputs(frames64):
    new, old = NoisySegmenter(), ref.NoisySegmenter()
    rng = np.random.default_rng(1)
    for i in range(240):
        lab = getattr(frames64[i % 3], ("side", "wrist")[i % 2]).labels
        cur = ref.NoisySegmenter(seed=i, swap_prob=0.5, blob_add_rate=2.0, blob_radius_px=(1, 1)).corrupt(lab)
        prev = ref.NoisySegmenter(seed=i + 1000, swap_prob=0.5, blob_add_rate=1.0).corrupt(lab)
        if i % 5 == 0:
            cur[lab == 2] = 0  # a small object vanishes: carried over
        if i % 7 == 0:
            cur[lab == 1] = 0
        carry = rng.integers(0, 3, 5)
        new._carry["v"], old._carry["v"] = carry.copy(), carry.copy()
        np.testing.assert_array_equal(new.track(cur, prev, "v"), old.track(cur, prev, "v"))
        np.testing.assert_array_equal(new._carry["v"], old._carry["v"])
    assert new.stats == old.stats
    assert min(new.stats["dropped"], new.stats["carried"], new.stats["reassigned"]) > 10  # every rule acted


def test_blob_adds_and_lost_tracking_draw_as_the_reference(frames64):
    # these sources consume the stream in the same order: the observations are equal
    cfg = {**QUIET, "blob_add_rate": 2.0, "lose_prob": 0.1}
    new, old = NoisySegmenter(**cfg, seed=3), ref.NoisySegmenter(**cfg, seed=3)
    for i in range(60):
        a, b = new.segment(frames64[i % 3]), old.segment(frames64[i % 3])
        assert a.valid == b.valid
        np.testing.assert_array_equal(a.side.labels, b.side.labels)
        np.testing.assert_array_equal(a.wrist.labels, b.wrist.labels)
    assert new.stats == old.stats and new.stats["added"] > 100 and new.stats["invalid"] > 3


def test_boundary_jitter_matches_the_reference_in_distribution(frames64):
    # changed pixels per frame: means within 4 standard errors, spreads within 15 %
    lab = frames64[0].wrist.labels
    rng = np.random.default_rng(2)
    a = np.array([np.sum(jitter_boundary(lab, 0.3, rng) != lab) for _ in range(400)], float)
    b = np.array([np.sum(ref.jitter_boundary(lab, 0.3, rng) != lab) for _ in range(400)], float)
    assert abs(a.mean() - b.mean()) < 4 * np.sqrt((a.var() + b.var()) / 400)
    assert a.std() == pytest.approx(b.std(), rel=0.15)
    # and the same pixels can change: only boundary pixels, to a neighbour's label
    changed = np.zeros(lab.shape, bool)
    for _ in range(50):
        changed |= jitter_boundary(lab, 0.5, rng) != lab
    ref_changed = np.zeros(lab.shape, bool)
    for _ in range(50):
        ref_changed |= ref.jitter_boundary(lab, 0.5, rng) != lab
    assert np.mean(changed != ref_changed) < 0.01


@pytest.mark.parametrize(
    "cfg",
    [{}, {"swap_prob": 0.3, "blob_miss_prob": 0.6, "blob_add_rate": 1.0, "lose_prob": 0.05}],
    ids=["default", "high-rates"],
)
def test_event_rates_match_the_reference(frames64, cfg):
    # per event, the counts over 300 frames differ by at most 4 Poisson standard deviations + 2 %
    def run(module):
        seg = module.NoisySegmenter(**cfg)
        stats, changed = {}, []
        for seed in range(3):
            seg.reset(seed)
            for i in range(100):
                f = frames64[i % 3]
                obs = seg.segment(f)
                if obs.valid:
                    changed.append(int(np.sum(obs.side.labels != f.side.labels)))
            stats = {k: stats.get(k, 0) + v for k, v in seg.stats.items()}
        return stats, np.array(changed, float)

    (s_new, c_new), (s_old, c_old) = run(new_segment), run(ref)
    assert s_new["frames"] == s_old["frames"] == 300
    for event in ("invalid", "missed", "added", "swapped", "dropped", "carried", "reassigned"):
        a, b = s_new[event], s_old[event]
        assert abs(a - b) <= 4 * np.sqrt(a + b + 1) + 0.02 * 300, (event, a, b)
    se = np.sqrt(c_new.var() / c_new.size + c_old.var() / c_old.size)
    assert abs(c_new.mean() - c_old.mean()) < 4 * se + 0.5, (c_new.mean(), c_old.mean())
