"""The compiled renderer against the exhaustive reference cast: labels and depth equal bit for bit."""

import numpy as np
import perception_reference.render as reference
import pytest

from rodforesight.core.geometry import Geometry
from rodforesight.core.labels import BACKGROUND, GRIPPER, HOLDER, HOLE, ROD
from rodforesight.core.task import TaskSpec
from rodforesight.perception import render
from rodforesight.perception.camera import Camera, Intrinsics, look_at
from rodforesight.perception.render import RayCastRenderer, render_view
from rodforesight.perception.scene import straight_geometry

TASK = TaskSpec()


def _bent(g, grasp, sag_mm, turn_deg=0.0):
    """A straight rod bent in the plane of its tangent and a normal: lateral sag growing as s²."""
    geom = straight_geometry(TASK, np.array(g), grasp)
    nodes = geom.centreline
    t = nodes[-1] - nodes[0]
    t /= np.linalg.norm(t)
    a = np.radians(turn_deg)
    n = np.cross(t, [np.cos(a), 0.0, np.sin(a)])
    n /= np.linalg.norm(n)
    s = np.linspace(0.0, 1.0, len(nodes))[:, None]
    return Geometry(geom.g, nodes + sag_mm * s**2 * n, geom.radius_mm, geom.gripper_position, geom.gripper_rotation)


def _geometries():
    """(geometry, hole offset): straight and bent rods, hand-off, inserted (tip hidden), gripper in view."""
    yield straight_geometry(TASK, np.array([0.0, 0.0, -10.0, 0.0, 0.0]), 0), (0.0, 0.0, 0.0)
    yield straight_geometry(TASK, np.array([0.6, -0.4, -9.2, 1.5, -2.0]), 1), (8.0, 6.0, -8.0)
    yield straight_geometry(TASK, np.array([12.0, -8.0, -70.0, 15.0, -10.0]), 1), (24.0, -6.0, -24.0)
    yield straight_geometry(TASK, np.array([0.1, 0.2, 12.0, 0.3, -0.5]), 2), (-15.0, 4.0, 10.0)
    yield straight_geometry(TASK, np.array([0.0, 0.0, 20.0, 0.0, 0.0]), 0), (5.0, -3.0, 0.0)
    yield straight_geometry(TASK, np.array([0.0, 0.0, -60.0, 0.0, 0.0]), 2), (0.0, 0.0, 0.0)
    yield straight_geometry(TASK, np.array([-20.0, 15.0, -40.0, -25.0, 20.0]), 0), (-24.0, 6.0, 24.0)
    yield _bent([2.0, -1.0, -15.0, 4.0, 3.0], 1, 6.0), (3.0, 0.0, -4.0)
    yield _bent([-5.0, 3.0, -35.0, -8.0, 6.0], 2, -14.0, turn_deg=60.0), (-10.0, 2.0, 12.0)
    yield _bent([0.0, 0.0, 4.0, 0.5, 0.0], 0, 2.5, turn_deg=120.0), (0.0, 0.0, 0.0)


def _assert_same(view, expected, what):
    np.testing.assert_array_equal(view.labels, expected.labels, err_msg=f"labels: {what}")
    assert view.depth.dtype == expected.depth.dtype == np.float32
    np.testing.assert_array_equal(view.depth.view(np.uint32), expected.depth.view(np.uint32), err_msg=f"depth: {what}")


def _seen(*views):
    return set().union(*(np.unique(v.labels).tolist() for v in views))


@pytest.mark.parametrize("resolution", [64, 128, (96, 64), (40, 72)])
def test_both_views_equal_the_reference(resolution):
    renderer = RayCastRenderer(TASK, resolution)
    seen = set()
    for n, (geom, offset) in enumerate(_geometries()):
        frames = renderer.render(geom, offset)
        scene = renderer.scene(geom, offset)
        for view in (frames.side, frames.wrist):
            _assert_same(view, reference.render_view(view.camera, scene), (resolution, n, view.camera.name))
            w, h = (resolution, resolution) if isinstance(resolution, int) else resolution
            assert view.labels.shape == view.depth.shape == (h, w)
        seen |= _seen(frames.side, frames.wrist)
    assert seen == {BACKGROUND, ROD, HOLE, HOLDER, GRIPPER}


def _camera(position, target, up=(0.0, 0.0, 1.0), size=(64, 48), fov=70.0):
    pos = np.asarray(position, dtype=float)
    return Camera("test", Intrinsics.from_fov(*size, fov), pos, look_at(pos, np.asarray(target, float), up))


def test_cameras_inside_bounds_and_beside_the_rod_equal_the_reference():
    """Cameras whose screen bounds degenerate: next to the rod inside its bounding spheres, with the
    holder surrounding a camera axis, inside the bore, beside the gripper, looking away from everything."""
    geom = _bent([1.0, -1.0, -20.0, 3.0, 2.0], 1, 4.0)
    scene = RayCastRenderer(TASK).scene(geom, (2.0, 0.0, -3.0))
    nodes = scene.rod_nodes
    axis = nodes[-1] - nodes[-6]
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side *= 3.5 / np.linalg.norm(side)
    cameras = [
        _camera(nodes[-6] + side, nodes[-1] + 0.2 * side),
        _camera(nodes[8] + side, nodes[2], up=(1.0, 0.0, 0.0)),
        _camera((2.0, -5.0, -3.0), (2.0, 30.0, -33.0), up=(1.0, 0.0, 0.0)),
        _camera((2.0, 5.0, -3.0), (2.0, -30.0, -3.0), size=(32, 32), fov=120.0),
        _camera(scene.box_centres[0] + np.array([8.0, -12.0, 0.0]), scene.box_centres[1]),
        _camera((0.0, -50.0, 60.0), (0.0, -50.0, 200.0), up=(1.0, 0.0, 0.0)),
    ]
    views = []
    for n, cam in enumerate(cameras):
        view = render_view(cam, scene)
        _assert_same(view, reference.render_view(cam, scene), n)
        views.append(view)
    assert not np.any(views[-1].labels)
    assert {ROD, HOLDER}.issubset(_seen(views[0])) and GRIPPER in _seen(views[4]) and HOLE in _seen(views[2])


def test_kept_rays_and_holder_images_follow_the_camera_and_the_placement(monkeypatch):
    """With caches that hold two entries (evicted arrays reused) and with numpy's rays, repeated and
    alternating poses and hole placements still render as the reference does."""
    monkeypatch.setattr(render, "_RAYS", render._Cache(0))
    monkeypatch.setattr(render, "_HOLDERS", render._Cache(0))
    renderer = RayCastRenderer(TASK, 48)
    geoms = list(_geometries())
    order = [0, 1, 0, 0, 2, 1, 3, 0]
    for rays in ("kernel", "numpy"):
        if rays == "numpy":
            monkeypatch.setattr(render, "_kernel_rays_agree", lambda k: False)
            monkeypatch.setattr(render, "_RAYS", render._Cache(0))
        for n in order:
            geom, offset = geoms[n]
            frames = renderer.render(geom, offset)
            scene = renderer.scene(geom, offset)
            for view in (frames.side, frames.wrist):
                _assert_same(view, reference.render_view(view.camera, scene), (rays, n, view.camera.name))
    a, b = (renderer.render(geoms[0][0], off).side for off in ((0.0, 0.0, 0.0), (6.0, 0.0, 0.0)))
    assert np.any(a.labels != b.labels)


def test_the_kernel_rays_are_the_cameras_rays():
    # whichever path the renderer takes on this machine (kernel rays, or the camera's where they differ)
    cam = _camera((30.0, -80.0, 20.0), (0.0, 0.0, 0.0), size=(40, 24), fov=50.0)
    _, _, dirs = render._rays(cam)
    np.testing.assert_array_equal(dirs, cam.rays()[1].reshape(-1, 3))


def _reached(k, hit):
    """[H, W] mask of the pixels whose camera-frame ray (z-scaled) satisfies ``hit(d)`` for some t > 0."""
    j, i = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    d = np.stack([(j - k.cx) / k.fx, (i - k.cy) / k.fy, np.ones_like(j)], axis=-1)
    return hit(d)


def _inside(mask, rows, cols):
    r, c = np.nonzero(mask)
    return np.all((r >= rows[0]) & (r <= rows[1]) & (c >= cols[0]) & (c <= cols[1]))


def test_screen_bounds_hold_every_pixel_whose_ray_reaches_the_primitive():
    """Spheres and boxes in front of, around, beside and behind the camera: every pixel whose ray meets
    one at t > 0 lies in its pixel rectangle, and rectangles of primitives in front stay small."""
    rng = np.random.default_rng(7)
    k = Intrinsics.from_fov(40, 30, 100.0)
    areas = []
    for n in range(400):
        c = rng.normal(size=3) * 25.0 + ([0.0, 0.0, 60.0] if n % 2 else 0.0)
        rho = rng.uniform(0.5, 30.0)

        def sphere(d, c=c, rho=rho):
            dd, b = np.sum(d * d, -1), d @ c
            disc = b * b - dd * (c @ c - rho * rho)
            return (disc >= 0) & (b + np.sqrt(np.maximum(disc, 0.0)) > 0)

        cols = render._sphere_span(c[0], c[2], rho, k.fx, k.cx, k.width)
        rows = render._sphere_span(c[1], c[2], rho, k.fy, k.cy, k.height)
        assert _inside(_reached(k, sphere), rows, cols), (c, rho)
        if c[2] > 3 * rho:
            areas.append(max(0, cols[1] - cols[0] + 1) * max(0, rows[1] - rows[0] + 1) / (k.width * k.height))

        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        half = rng.uniform(0.5, 20.0, size=3)
        corners = np.array([c + rot @ (half * s) for s in np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T])

        def box(d, c=c, rot=rot, half=half):
            o, db = -c @ rot, d @ rot
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-half - o) / db, (half - o) / db
            tn = np.max(np.minimum(t1, t2), -1)
            tf = np.min(np.maximum(t1, t2), -1)
            return (tn <= tf) & (tf > 0)

        cols = render._corner_span(corners, 0, k.fx, k.cx, k.width)
        rows = render._corner_span(corners, 1, k.fy, k.cy, k.height)
        assert _inside(_reached(k, box), rows, cols), (c, rot, half)
    assert np.mean(areas) < 0.5
