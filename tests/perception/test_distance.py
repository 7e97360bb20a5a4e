"""Signed distances: the window transform and the narrow band are identical to the full Euclidean
transform, and the boundary displacement built on them identical to the reference whole-image
computation on rendered, sensed frames and on hard synthetic label images."""

import numpy as np
import pytest
from perception_reference import sensing as reference
from scipy import ndimage

from rodforesight.core.task import TaskSpec
from rodforesight.perception.distance import band_signed_distance, window_d2, window_sdf
from rodforesight.perception.render import RayCastRenderer
from rodforesight.perception.sensing import (
    MaskBoundaryError,
    TrackingDrift,
    displace_boundaries,
    signed_distance,
)


def _blobs(seed: int, shape=(96, 128)) -> np.ndarray:
    """Random smooth blobs touching the border, with holes: a hard case for a band method."""
    rng = np.random.default_rng(seed)
    return ndimage.gaussian_filter(rng.standard_normal(shape), 4.0) > 0.05


@pytest.mark.parametrize("band", [1, 3, 7, 20])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_band_distance_equals_the_full_transform_clipped_to_the_band(seed, band):
    mask = _blobs(seed)
    full = signed_distance(mask)
    np.testing.assert_array_equal(band_signed_distance(mask, band), np.clip(full, -(band - 0.5), band - 0.5))


def test_window_distance_equals_the_full_transform():
    rng = np.random.default_rng(3)
    for seed in range(40):
        shape = tuple(int(n) for n in rng.integers(5, 60, 2))
        mask = rng.random(shape) < 0.15 if seed % 4 == 0 else _blobs(seed, shape)
        if not mask.any() or mask.all():
            continue
        h, w = shape
        full = signed_distance(mask)
        d2 = window_d2(mask, 0, h, 0, w)
        np.testing.assert_array_equal(np.where(mask, 0.5 - np.sqrt(d2), np.sqrt(d2) - 0.5), full)
        # a window holding the bounding box grown by 1 px is exact on the window
        r, c = np.nonzero(mask)
        r0, r1, c0, c1 = max(0, r.min() - 1), min(h, r.max() + 2), max(0, c.min() - 1), min(w, c.max() + 2)
        np.testing.assert_array_equal(window_sdf(mask, r0, r1, c0, c1), full[r0:r1, c0:c1])


def test_band_distance_refuses_an_empty_band():
    with pytest.raises(ValueError, match="band"):
        band_signed_distance(np.eye(8, dtype=bool), 0)


def _reference_full(labels, offsets, shifts, monkeypatch):
    """The reference displacement computed on the whole image (no band)."""
    with monkeypatch.context() as m:
        m.setattr(reference, "_decision_band", lambda *a: None)
        return reference.displace_boundaries(labels, offsets, shifts)


@pytest.mark.parametrize("sigma", [1.0, 3.0])
def test_displacement_is_identical_to_the_reference_on_rendered_frames(sigma, monkeypatch):
    from rodforesight.core.cases import load_cases
    from rodforesight.core.cli.arguments import cases_dir
    from rodforesight.core.evaluation.views import straight_geometry

    task = TaskSpec()
    renderer = RayCastRenderer(task, resolution=128)
    boundary, drift = MaskBoundaryError(sigma_px=sigma), TrackingDrift(sigma_px=sigma)
    rng = np.random.default_rng(5)
    checked = 0
    for case in load_cases(cases_dir() / "in_distribution.json")[:4]:
        frames = renderer.render(straight_geometry(task, case), case.hole_offset_mm)
        for name, view in (("side", frames.side), ("wrist", frames.wrist)):
            offsets = boundary.fields(view.labels.shape, rng)
            shifts = drift.step(name, view.labels.shape[1], rng)
            fast = displace_boundaries(view.labels, offsets, shifts)
            np.testing.assert_array_equal(fast, reference.displace_boundaries(view.labels, offsets, shifts))
            np.testing.assert_array_equal(fast, _reference_full(view.labels, offsets, shifts, monkeypatch))
            checked += int(np.any(fast != view.labels))
    assert checked == 8  # every view was actually changed by the displacement


def test_displacement_is_identical_to_the_reference_on_hard_label_images(monkeypatch):
    # four overlapping blob classes touching the border, fields and scalars, integer and large shifts,
    # absent classes, a class covering the whole image
    rng = np.random.default_rng(8)
    for case in range(60):
        shape = tuple(int(n) for n in rng.integers(8, 48, 2))
        labels = np.zeros(shape, np.uint8)
        for k in range(1, 5):
            labels[ndimage.gaussian_filter(rng.standard_normal(shape), rng.uniform(1, 4)) > rng.uniform(0.1, 0.6)] = k
        if case % 17 == 0:
            labels[:] = 2
        offsets = {
            k: ndimage.gaussian_filter(rng.standard_normal(shape), 2.0) * 8.0 if case % 5 else float(rng.normal(0, 2))
            for k in range(1, 5)
            if rng.random() < 0.8
        }
        shifts = {k: rng.normal(0.0, 3.0, 2) for k in range(1, 5) if rng.random() < 0.8}
        if case % 3 == 0:
            shifts = {k: np.round(v) for k, v in shifts.items()}
        if case % 7 == 0:
            shifts = None
        np.testing.assert_array_equal(
            displace_boundaries(labels, offsets, shifts), _reference_full(labels, offsets, shifts, monkeypatch)
        )


def test_fields_are_drawn_only_for_the_requested_classes():
    src = MaskBoundaryError()
    some = src.fields((64, 64), np.random.default_rng(1), classes=[1, 3])
    assert sorted(some) == [1, 3]
    again = src.fields((64, 64), np.random.default_rng(1), classes=[3, 1, 0])
    for k in some:
        np.testing.assert_array_equal(some[k], again[k])
    assert sorted(src.fields((32, 48), np.random.default_rng(1))) == [1, 2, 3, 4]
    assert src.fields((32, 48), np.random.default_rng(1))[2].shape == (32, 48)
