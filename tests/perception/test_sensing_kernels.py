"""The compiled sensing path against the pure-numpy reference (``perception_reference.sensing``).

Deterministic parts are equal bit for bit (depth noise for the same draws, the field restricted to a
window, the one-step drift, the displacement: see also ``test_distance.py``); the parts that draw their
random numbers differently agree in distribution over many frames, with the tolerances stated."""

import numpy as np
import pytest
from perception_reference import segment as ref_segment
from perception_reference import sensing as ref

from rodforesight.core.task import TaskSpec
from rodforesight.perception.observation import Frames, View
from rodforesight.perception.render import RayCastRenderer
from rodforesight.perception.scene import straight_geometry
from rodforesight.perception.segment import NoisySegmenter, OracleSegmenter
from rodforesight.perception.sensing import (
    D405,
    D435,
    DepthDropout,
    MaskBoundaryError,
    SensedSegmenter,
    TrackingDrift,
    _field,
)

TASK = TaskSpec()
GS = ([1.0, -1.0, -10.0, 2.0, -1.0], [-2.0, 1.5, -25.0, -3.0, 2.0], [0.3, 0.2, 5.0, 0.5, -0.5])


@pytest.fixture(scope="module")
def frames64():
    renderer = RayCastRenderer(TASK, 64)
    return [renderer.render(straight_geometry(TASK, np.array(g), 1), (8.0, 6.0, -8.0)) for g in GS]


def _autocorr(f: np.ndarray, lag: int, axis: int) -> float:
    a = np.moveaxis(f, axis, -1)
    return float(np.mean(a[..., lag:] * a[..., :-lag]) / np.mean(a * a))


def test_boundary_field_has_the_reference_spread_and_correlation():
    # marginal std and autocorrelation at lags 1-6 px, along both axes, over 48 fields of each path
    rng = np.random.default_rng(0)
    new = np.stack([MaskBoundaryError().fields((128, 96), rng, [1])[1] for _ in range(48)])
    old = np.stack([ref.MaskBoundaryError().fields((128, 96), rng, [1])[1] for _ in range(48)])
    assert new.std() == pytest.approx(old.std(), rel=0.04)
    assert new.std() == pytest.approx(0.75, rel=0.04)  # σ = 1 px at 128 px, scaled to the 96 px width
    for axis in (1, 2):
        for lag in range(1, 7):
            c_new, c_old = _autocorr(new, lag, axis), _autocorr(old, lag, axis)
            # the Gaussian kernel's correlation exp(-d²/(4 corr²)), corr = 3 px · 96/128
            assert c_new == pytest.approx(np.exp(-(lag**2) / (4 * 2.25**2)), abs=0.03), (axis, lag)
            assert c_new == pytest.approx(c_old, abs=0.04), (axis, lag)


def test_field_on_a_window_is_the_whole_field_restricted_there():
    src = MaskBoundaryError()
    by, bx = src.bases((80, 100))
    a = np.random.default_rng(1).standard_normal((by.k.shape[1], bx.k.shape[1]))
    whole = np.zeros((80, 100))
    _field(a, by.k, by.lo, by.hi, bx.kt, bx.plo, bx.phi, 0, 80, 0, 100, 0, 0, whole)
    np.testing.assert_allclose(whole, by.k @ a @ bx.k.T, rtol=1e-12, atol=1e-12)
    r0, r1, c0, c1 = 17, 52, 40, 91
    i0, i1, j0, j1 = by.lo[r0], by.hi[r1 - 1], bx.lo[c0], bx.hi[c1 - 1]
    part = np.zeros((r1 - r0, c1 - c0))
    _field(a[i0:i1, j0:j1], by.k, by.lo, by.hi, bx.kt, bx.plo, bx.phi, r0, r1, c0, c1, i0, j0, part)
    np.testing.assert_array_equal(part, whole[r0:r1, c0:c1])
    # unit-norm kernel rows: the marginal variance is exactly σ² at every pixel
    np.testing.assert_allclose(np.sum(by.k**2, axis=1), 1.0, rtol=1e-12)


def _displaced_stats(sensed_labels, frames, n_rounds):
    """Per class: area change and changed pixels (symmetric difference) per view and frame."""
    area, diff = {k: [] for k in range(1, 5)}, {k: [] for k in range(1, 5)}
    for _ in range(n_rounds):
        for f in frames:
            for name in ("side", "wrist"):
                lab = getattr(f, name).labels
                out = sensed_labels(name, lab)
                for k in range(1, 5):
                    if np.any(lab == k):
                        area[k].append(int(np.sum(out == k)) - int(np.sum(lab == k)))
                        diff[k].append(int(np.sum((out == k) != (lab == k))))
    return area, diff


def test_displaced_masks_match_the_reference_in_distribution(frames64):
    # realistic boundary field + drift (drawn afresh from its stationary law, so that the samples are
    # independent) on rendered 64 px views: per class, the mean and spread of the area change and of the
    # number of changed pixels agree (means within 4 standard errors + 1 px)
    seg_new = SensedSegmenter(OracleSegmenter(), "realistic")
    seg_new.reset(1)
    prof = ref.make_profile("realistic")
    rng = np.random.default_rng(2)

    def ref_labels(name, lab):
        prof.drift.reset()
        present = np.flatnonzero(np.bincount(lab.ravel(), minlength=5))
        offsets = prof.boundary.fields(lab.shape, rng, present)
        return ref.displace_boundaries(lab, offsets, prof.drift.step(name, lab.shape[1], rng))

    def new_labels(name, lab):
        seg_new.profile.drift.reset()
        return seg_new._sensed_labels(name, lab, 1)

    a_new, d_new = _displaced_stats(new_labels, frames64, 25)
    a_old, d_old = _displaced_stats(ref_labels, frames64, 25)
    for stats_new, stats_old in ((a_new, a_old), (d_new, d_old)):
        for k in range(1, 5):
            x, y = np.array(stats_new[k], float), np.array(stats_old[k], float)
            assert x.size == y.size > 0
            se = np.sqrt(x.var() / x.size + y.var() / y.size)
            assert abs(x.mean() - y.mean()) < 4 * se + 1.0, (k, x.mean(), y.mean(), se)
            assert x.std() == pytest.approx(y.std(), rel=0.25, abs=1.0), (k, x.std(), y.std())


def test_one_step_drift_and_depth_noise_are_the_reference_draw_for_draw(frames64):
    a, b = TrackingDrift(), ref.TrackingDrift()
    ra, rb = np.random.default_rng(3), np.random.default_rng(3)
    for _ in range(50):
        sa, sb = a.step("side", 64, ra), b.step("side", 64, rb)
        for k in range(1, 5):
            np.testing.assert_array_equal(sa[k], sb[k])
    for f in frames64:
        for src, old in ((D435, ref.D435), (D405, ref.D405)):
            for view in (f.side, f.wrist):
                np.testing.assert_array_equal(
                    src.apply(view.depth, np.random.default_rng(4)), old.apply(view.depth, np.random.default_rng(4))
                )


@pytest.mark.parametrize("k", [2, 4, 7])
def test_drift_over_k_frames_is_the_k_step_ar1_law(k):
    drift, rng = TrackingDrift(0.5, 0.9), np.random.default_rng(k)
    x = np.array([drift.step("side", 128, rng, frames=k)[2] for _ in range(12000)])
    assert x.std(axis=0) == pytest.approx([0.5, 0.5], rel=0.05)
    lag1 = np.mean(x[1:] * x[:-1], axis=0) / x.var(axis=0)
    assert lag1 == pytest.approx([0.9**k] * 2, abs=0.04)
    with pytest.raises(ValueError, match="frames"):
        drift.step("side", 128, rng, frames=0)


def test_sensed_segmenter_advances_the_drift_by_the_elapsed_frames(frames64):
    # observed every 4 frames, the drift between observations decorrelates as 0.9⁴
    seg = SensedSegmenter(OracleSegmenter(), "realistic")
    seg.reset(5)
    f = frames64[0]
    tiny = Frames(*(View(v.camera, v.labels[:16, :16], v.depth[:16, :16]) for v in (f.side, f.wrist)), f.time_s, {})
    xs = []
    for _ in range(3000):
        seg.segment(tiny, elapsed=4)
        xs.append(seg.profile.drift.state["side"][1].copy())
    x = np.array(xs)
    lag1 = np.mean(x[1:] * x[:-1], axis=0) / x.var(axis=0)
    assert lag1 == pytest.approx([0.9**4] * 2, abs=0.05)
    assert x.std(axis=0) == pytest.approx([0.0625, 0.0625], rel=0.08)  # 0.5 px at 128 px, 16 px wide
    # the default is one frame per observation, as before
    a, b = SensedSegmenter(NoisySegmenter(), "realistic"), SensedSegmenter(NoisySegmenter(), "realistic")
    a.reset(6)
    b.reset(6)
    for _ in range(5):
        oa, ob = a.segment(f), b.segment(f, elapsed=1)
        np.testing.assert_array_equal(oa.side.labels, ob.side.labels)
        np.testing.assert_array_equal(oa.wrist.depth, ob.wrist.depth)


def test_dropout_matches_the_reference_fraction_and_is_independent_per_pixel():
    depth = np.full((128, 128), 300.0, np.float32)
    rng = np.random.default_rng(7)
    new = np.stack([DepthDropout(0.01).apply(depth, rng) == 0 for _ in range(200)])
    old = np.stack([ref.DepthDropout(0.01).apply(depth, rng) == 0 for _ in range(200)])
    # fraction: binomial standard error of 200 x 16384 pixels is 1.7e-5
    assert new.mean() == pytest.approx(0.01, abs=1.2e-4)
    assert new.mean() == pytest.approx(old.mean(), abs=1.7e-4)
    # per frame count spread (binomial: sqrt(n p (1 - p)) = 12.7) and no spatial correlation
    assert new.sum(axis=(1, 2)).std() == pytest.approx(old.sum(axis=(1, 2)).std(), rel=0.25)
    pairs = np.mean(new[:, :, 1:] & new[:, :, :-1])
    assert pairs == pytest.approx(1e-4, abs=3e-5)


def test_realistic_observations_match_the_reference_in_distribution(frames64):
    # the whole observation (profile + noisy segmenter): per view, the mean number of pixels whose label
    # differs from the rendered one and the segmenter's event counts, over 240 frames per path
    def run(sensed, noisy):
        seg = sensed.SensedSegmenter(noisy.NoisySegmenter(), "realistic")
        changed, stats = [], {}
        for seed in range(2):
            seg.reset(seed)
            for _ in range(40):
                for f in frames64:
                    obs = seg.segment(f)
                    if obs.valid:
                        changed.append(int(np.sum(obs.side.labels != f.side.labels)))
            stats = {k: stats.get(k, 0) + v for k, v in seg.stats.items()}
        return np.array(changed, float), stats

    from rodforesight.perception import segment as new_segment
    from rodforesight.perception import sensing as new_sensing

    c_new, s_new = run(new_sensing, new_segment)
    c_old, s_old = run(ref, ref_segment)
    se = np.sqrt(c_new.var() / c_new.size + c_old.var() / c_old.size)
    assert abs(c_new.mean() - c_old.mean()) < 4 * se + 1.0, (c_new.mean(), c_old.mean(), se)
    n = s_new["frames"]
    assert n == s_old["frames"] == 240
    for event in ("invalid", "missed", "added", "swapped", "dropped", "carried", "reassigned"):
        a, b = s_new[event], s_old[event]
        assert abs(a - b) <= 4 * np.sqrt(a + b + 1) + 0.02 * n, (event, a, b)
