"""Narrow-band signed distance: identical to the full Euclidean transform inside the band, and the
boundary displacement built on it identical to the full computation on rendered, sensed frames."""

import numpy as np
import pytest
from scipy import ndimage

from rodforesight.core.task import TaskSpec
from rodforesight.perception import sensing
from rodforesight.perception.distance import band_signed_distance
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


def test_band_distance_refuses_an_empty_band():
    with pytest.raises(ValueError, match="band"):
        band_signed_distance(np.eye(8, dtype=bool), 0)


def _full_displace(labels, offsets, shifts, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(sensing, "_decision_band", lambda *a: None)
        return displace_boundaries(labels, offsets, shifts)


@pytest.mark.parametrize("sigma", [1.0, 3.0])
def test_displacement_with_band_is_identical_on_rendered_frames(sigma, monkeypatch):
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
            np.testing.assert_array_equal(fast, _full_displace(view.labels, offsets, shifts, monkeypatch))
            checked += int(np.any(fast != view.labels))
    assert checked == 8  # every view was actually changed by the displacement


def test_fields_of_absent_classes_are_skipped_without_changing_the_stream():
    src = MaskBoundaryError()
    all_fields = src.fields((64, 64), np.random.default_rng(1))
    some = src.fields((64, 64), np.random.default_rng(1), classes=[1, 3])
    assert sorted(some) == [1, 3]
    for k in some:
        np.testing.assert_array_equal(some[k], all_fields[k])
