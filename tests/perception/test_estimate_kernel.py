"""The compiled geometry estimator gives the reference implementation's estimates on real observations.

Same algorithm, same robust steps: only the floating-point order differs, so g agrees to 1e-6 mm / 1e-6 °
and validity, reason, hole source, tip state and point counts are identical.
"""

import numpy as np
import pytest
from perception_reference import estimate as reference

from rodforesight.core.cases import load_cases
from rodforesight.core.cli.arguments import cases_dir
from rodforesight.core.evaluation.perception import handoff_sample, insertion_sample
from rodforesight.core.evaluation.views import case_task, straight_geometry
from rodforesight.core.labels import BACKGROUND, HOLDER, HOLE, ROD
from rodforesight.core.task import TaskSpec
from rodforesight.perception import estimate as compiled
from rodforesight.perception.observation import Observation, View
from rodforesight.perception.render import RayCastRenderer
from rodforesight.perception.segment import NoisySegmenter
from rodforesight.perception.sensing import SensedSegmenter

TASK = TaskSpec()
TOL = 1e-6
# a segmenter that fails often: swaps, spurious blobs and lost tracking in many frames
STRESSED = {"swap_prob": 0.4, "blob_add_rate": 3.0, "lose_prob": 0.15, "blob_miss_prob": 0.6}


def _edited(obs: Observation, edit) -> Observation:
    """A copy of ``obs`` with ``edit(labels, depth)`` applied to both views' images in place."""
    views = [View(v.camera, v.labels.copy(), v.depth.copy()) for v in (obs.side, obs.wrist)]
    for v in views:
        edit(v.labels, v.depth)
    return Observation(views[0], views[1], obs.valid, obs.time_s, dict(obs.extras))


def _no_hole_border(labels, depth):
    """Holder only on the left half and never within 2 px of the hole: no edge pairs, no whole face."""
    hole = labels == HOLE
    near = hole.copy()
    for _ in range(2):
        near[1:] |= near[:-1]
        near[:-1] |= near[1:]
        near[:, 1:] |= near[:, :-1]
        near[:, :-1] |= near[:, 1:]
    holder = labels == HOLDER
    holder[:, labels.shape[1] // 2 :] = False
    labels[(labels == HOLDER) & (near | ~holder)] = BACKGROUND


def _few_rod(labels, depth):
    rows, cols = np.nonzero(labels == ROD)
    labels[rows[10:], cols[10:]] = BACKGROUND


EDITS = {
    "nothing seen": lambda labels, depth: labels.fill(BACKGROUND),
    "no rod": lambda labels, depth: labels.__setitem__(labels == ROD, BACKGROUND),
    "no depth": lambda labels, depth: depth.fill(0.0),
    "hole as holder": lambda labels, depth: labels.__setitem__(labels == HOLE, HOLDER),
    "no hole border": _no_hole_border,
    "ten rod pixels": _few_rod,
    "rod as hole": lambda labels, depth: labels.__setitem__(labels == ROD, HOLE),
}


@pytest.fixture(scope="module")
def observations():
    """(tag, observation, diameter, grasp) over profiles, segmenters, regions, diameters and edits."""
    rng = np.random.default_rng(11)
    cases = load_cases(cases_dir() / "in_distribution.json")[:3] + load_cases(cases_dir() / "diameter_3mm.json")[:1]
    renderers, out = {}, []
    for profile, options, frames in (("realistic", {}, (1, 3)), ("clean", {}, (1,)), ("realistic", STRESSED, (0, 2))):
        seg = SensedSegmenter(NoisySegmenter(**options), profile)
        for case in cases:
            task = case_task(TASK, case)
            renderer = renderers.setdefault(case.diameter_mm, RayCastRenderer(task, 128))
            for region, g in (("initial", case.initial_g), ("handoff", handoff_sample(rng)),
                              ("inserted", insertion_sample(rng))):
                rendered = renderer.render(straight_geometry(task, case, g), case.hole_offset_mm)
                seg.reset(case.seed)
                for k in range(max(frames) + 1):
                    obs = seg.segment(rendered)
                    if k in frames:
                        out.append((f"{profile}/{region}/{k}", obs, case.diameter_mm, case.grasp))
    for tag, obs, d, grasp in out[: 3 * len(cases) : 2]:
        for name, edit in EDITS.items():
            out.append((f"{tag}/{name}", _edited(obs, edit), d, grasp))
    return out


def _same(a, b, tag):
    assert (a.valid, a.reason, a.hole_source, a.tip_hidden, a.counts) == (
        b.valid, b.reason, b.hole_source, b.tip_hidden, b.counts), tag
    if b.valid:
        assert np.max(np.abs(a.g - b.g)) <= TOL, (tag, a.g - b.g)
        for x, y in ((a.tip, b.tip), (a.hole_centre, b.hole_centre), (a.rod_axis, b.rod_axis)):
            assert np.max(np.abs(x - y)) <= TOL, tag
    else:
        assert np.all(np.isnan(a.g)), tag


def test_compiled_estimates_equal_the_reference(observations):
    est, ref = compiled.GeometryEstimator(TASK), reference.GeometryEstimator(TASK)
    outcomes = set()
    for tag, obs, d, grasp in observations:
        for g in (grasp, None) if "inserted" in tag else (grasp,):
            a = est.estimate(obs, rod_diameter_mm=d, grasp=g)
            b = ref.estimate(obs, rod_diameter_mm=d, grasp=g)
            _same(a, b, tag)
            outcomes |= {b.reason or b.hole_source, "hidden tip"} if b.tip_hidden else {b.reason or b.hole_source}
    # every branch of the estimator was compared
    assert outcomes >= {
        "entry circle", "holder face", "opening centroid", "hidden tip", "observation invalid (tracking lost)",
        "holder not visible", "too few rod pixels", "too few rod points in front of the holder",
    }, outcomes


def test_compiled_estimates_equal_the_reference_with_other_settings(observations):
    options = {"fit_length_mm": 12.0, "iterations": 3, "min_edge_points": 40, "plane_band_mm": 0.3}
    est, ref = compiled.GeometryEstimator(TASK, **options), reference.GeometryEstimator(TASK, **options)
    for tag, obs, d, grasp in observations[::3]:
        _same(est.estimate(obs, rod_diameter_mm=d, grasp=grasp), ref.estimate(obs, rod_diameter_mm=d, grasp=grasp),
              tag)


def test_tip_upper_bound_equals_the_reference(observations):
    est = compiled.GeometryEstimator(TASK)
    checked = 0
    for _, obs, d, _ in observations[:16]:
        e = est.estimate(obs, rod_diameter_mm=d)
        if not e.valid:
            continue
        views = [obs.side, obs.wrist]
        masks = [v.labels == ROD for v in views]
        for lower in (-30.0, -5.0, 0.0):
            q = e.tip + lower * e.rod_axis
            a = compiled.tip_upper_bound(views, masks, q, e.rod_axis, 0.5 * d, 0.0)
            b = reference.tip_upper_bound(views, masks, q, e.rod_axis, 0.5 * d, 0.0)
            assert a == pytest.approx(b, abs=TOL, rel=0) or (np.isinf(a) and np.isinf(b))
            checked += np.isfinite(b)
    assert checked >= 12


def _arc(rng, n, span, noise, radius=2.5, centre=(0.4, -1.1)):
    a = rng.uniform(0.0, span, n)
    uv = np.asarray(centre) + radius * np.stack([np.cos(a), np.sin(a)], -1)
    return uv + noise * rng.standard_normal(uv.shape)


def test_circle_fit_equals_the_reference_also_near_degenerate():
    rng = np.random.default_rng(3)
    sets = [_arc(rng, n, span, noise) for n in (3, 7, 60) for span in (0.05, 0.6, 2 * np.pi) for noise in (0, 0.05)]
    sets += [np.zeros((8, 2)), np.stack([np.linspace(0, 1, 9), np.zeros(9)], -1), np.ones((2, 2)) * [1.0, 2.0]]
    sets += [np.vstack([_arc(rng, 30, 2.0, 0.02), rng.uniform(-9, 9, (6, 2))])]
    for uv in sets:
        for robust in (True, False):
            a = compiled.fit_circle_known_radius(uv, 2.5, robust=robust)
            b = reference.fit_circle_known_radius(uv, 2.5, robust=robust)
            np.testing.assert_allclose(a, b, rtol=0, atol=TOL)


def test_cylinder_and_plane_fits_equal_the_reference_also_near_degenerate():
    rng = np.random.default_rng(5)
    t = np.array([0.1, 1.0, -0.05])
    t /= np.linalg.norm(t)
    e1 = np.cross(t, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(t, e1)
    # (points, length mm, arc rad, noise mm): a good mantle, then short arcs and few points (fewer than
    # the four unknowns: the least-squares solver's minimum-norm steps), all still determined
    for n, length, arc, noise in ((300, 30, np.pi, 0.02), (12, 30, 1.0, 0.0), (6, 8, 0.6, 0.0), (3, 10, 2, 0.0),
                                  (40, 0.01, np.pi, 0.01), (60, 25, 0.1, 0.001), (30, 3, 0.5, 0.0)):
        s, phi = rng.uniform(0, length, n), rng.uniform(-arc / 2, arc / 2, n)
        pts = s[:, None] * t + 2.0 * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        pts += noise * rng.standard_normal(pts.shape)
        axis0 = t + np.array([0.03, 0.0, 0.02])
        for a, b in ((compiled.fit_cylinder_ls(pts, 2.0, axis0), reference.fit_cylinder_ls(pts, 2.0, axis0)),
                     (compiled.fit_cylinder(pts, 2.0, axis0), reference.fit_cylinder(pts, 2.0, axis0))):
            np.testing.assert_allclose(a[0], b[0], rtol=0, atol=TOL)
            np.testing.assert_allclose(a[1], b[1], rtol=0, atol=TOL)
        c, normal = compiled.fit_plane(pts)
        c_ref, normal_ref = reference.fit_plane(pts)
        np.testing.assert_allclose(c, c_ref, rtol=0, atol=1e-12)
        if n > 3:
            assert abs(abs(normal @ normal_ref) - 1.0) < 1e-9
