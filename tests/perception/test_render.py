"""Renderer and cameras against hand-computed projections and analytic surface distances."""


import numpy as np
import pytest

from rodforesight.core.task import TaskSpec
from rodforesight.perception.camera import Camera, Intrinsics, look_at, side_camera, wrist_camera
from rodforesight.perception.render import render_view
from rodforesight.perception.scene import GRIPPER, HOLDER, HOLE, ROD, Scene, straight_geometry

TASK = TaskSpec()


def test_known_point_lands_on_hand_computed_pixel():
    # camera at the origin looking along world +z, image x = world +x, image down = world -y
    R = look_at(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(R, np.diag([-1.0, -1.0, 1.0]) @ np.eye(3), atol=1e-12)
    cam = Camera("t", Intrinsics(64, 64, 100.0, 100.0, 32.0, 32.0), np.zeros(3), R)
    # u = 100 * (-x) / z + 32 = 42.5, v = 100 * (-y) / z + 32 = 27.5 -> pixel (row 27, col 42)
    p = np.array([-10.5, 4.5, 100.0])
    uv, z = cam.project(p)
    np.testing.assert_allclose(uv, [42.5, 27.5])
    assert z == pytest.approx(100.0)
    assert tuple(cam.pixel_of(p)) == (27, 42)
    np.testing.assert_allclose(cam.back_project(np.array([27]), np.array([42]), np.array([100.0]))[0], p)


def test_intrinsics_from_fov_and_the_documented_calibration():
    assert side_camera(64).intrinsics.fx == pytest.approx(144.3, abs=0.05)
    assert side_camera(128).intrinsics.fx == pytest.approx(288.7, abs=0.05)
    assert wrist_camera(np.zeros(3), np.eye(3), 64).intrinsics.fx == pytest.approx(53.3, abs=0.05)
    assert wrist_camera(np.zeros(3), np.eye(3), 128).intrinsics.fx == pytest.approx(106.5, abs=0.05)
    assert np.linalg.norm(side_camera(64).position) == pytest.approx(491.0, abs=0.1)
    k = Intrinsics.from_fov(64, 64, 90.0)
    assert k.fx == pytest.approx(32.0) and k.cx == 32.0
    with pytest.raises(ValueError, match="fov_deg"):
        Intrinsics.from_fov(64, 64, 0.0)


def _scene(g=(0.0, 0.0, -10.0, 0.0, 0.0), grasp=0, offset=(0.0, 0.0, 0.0)):
    geom = straight_geometry(TASK, np.array(g), grasp)
    return geom, Scene.build(TASK, geom, offset)


def _dist_to_segments(p, nodes):
    a, b = nodes[:-1], nodes[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p[None] - a, ab) / np.sum(ab * ab, 1), 0, 1)
    return np.min(np.linalg.norm(p[None] - (a + t[:, None] * ab), axis=1))


TOL = 2e-3  # mm; depth is float32 at up to ~550 mm


@pytest.mark.parametrize(
    "g,offset",
    [((0.0, 0.0, -10.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((12.0, -8.0, -70.0, 15.0, -10.0), (24.0, -6.0, -24.0))],
)
def test_every_pixel_lies_on_the_surface_it_is_labelled_with(g, offset):
    geom, scene = _scene(g, 1, offset)
    r_rod, r_hole = scene.rod_radius_mm, scene.hole_radius_mm
    w, depth, D = TASK.hole.holder_half_width_mm, TASK.hole.depth_mm, TASK.hole.holder_depth_mm
    for cam in (side_camera(96), wrist_camera(scene.gripper_position, scene.gripper_rotation, 96)):
        view = render_view(cam, scene)
        rows, cols = np.nonzero(view.labels)
        pts = cam.back_project(rows, cols, view.depth[rows, cols])
        lab = view.labels[rows, cols]
        assert {ROD, HOLDER, HOLE}.issubset(set(lab.tolist())), cam.name
        on_mantle = 0
        for p, k in zip(pts, lab, strict=True):
            q = p - scene.hole_centre
            rq = np.hypot(q[0], q[2])
            if k == ROD:  # on the cylinder chain (distance r from the centreline) or inside an end face
                d = _dist_to_segments(p, scene.rod_nodes)
                assert d <= r_rod + TOL, (cam.name, d)
                on_mantle += abs(d - r_rod) < TOL
            elif k == HOLE:  # bore wall or bottom
                on_wall = abs(rq - r_hole) < TOL and -TOL <= q[1] <= depth + TOL
                on_bottom = abs(q[1] - depth) < TOL and rq <= r_hole + TOL
                assert on_wall or on_bottom, q
            elif k == HOLDER:  # on the block's surface, not inside the opening
                inside = np.all(np.abs(q[[0, 2]]) <= w + TOL) and -TOL <= q[1] <= D + TOL
                on_face = min(abs(abs(q[0]) - w), abs(abs(q[2]) - w), abs(q[1]), abs(q[1] - D)) < TOL
                assert inside and on_face and not (abs(q[1]) < TOL and rq < r_hole - TOL), q
        assert on_mantle >= 0.9 * np.sum(lab == ROD)


def test_depth_equals_analytic_distance_to_the_holder_face():
    geom, scene = _scene((0.0, 0.0, -10.0, 0.0, 0.0), 0)
    cam = wrist_camera(scene.gripper_position, scene.gripper_rotation, 64)
    view = render_view(cam, scene)
    # a point on the entry face, 9 mm to the side of the hole: its pixel sees the face plane y = 0
    p = np.array([9.0, 0.0, 9.0])
    i, j = cam.pixel_of(p)
    assert view.labels[i, j] == HOLDER
    o, dirs = cam.rays()
    d = dirs[i, j]  # z-scaled: the plane hit parameter is the z-depth
    t_plane = (0.0 - o[1]) / d[1]
    assert view.depth[i, j] == pytest.approx(t_plane, rel=1e-6)
    # and the point itself projects within the footprint of that pixel's depth
    _, z = cam.project(p)
    assert abs(view.depth[i, j] - z) < 2.0


def test_hole_centre_and_tip_are_seen_where_projected():
    geom, scene = _scene((0.5, -0.5, -10.0, 1.0, -1.0), 2, (8.0, 6.0, -8.0))
    for cam in (side_camera(128), wrist_camera(scene.gripper_position, scene.gripper_rotation, 128)):
        view = render_view(cam, scene)
        i, j = cam.pixel_of(scene.hole_centre)  # the entry centre: its ray passes through the opening
        assert view.labels[i, j] == HOLE, cam.name
        i, j = cam.pixel_of(scene.rod_nodes[-2])  # an axis point 5 mm behind the tip
        assert view.labels[i, j] == ROD, cam.name
        _, z = cam.project(scene.rod_nodes[-2])
        assert view.depth[i, j] < z  # the surface in front of the axis point
        hit = cam.back_project(np.array([i]), np.array([j]), view.depth[[i], [j]])[0]
        assert _dist_to_segments(hit, scene.rod_nodes) == pytest.approx(scene.rod_radius_mm, abs=TOL)


def test_gripper_is_visible_in_the_side_view():
    geom, scene = _scene((0.0, 0.0, -60.0, 0.0, 0.0), 2)
    view = render_view(side_camera(128), scene)
    i, j = side_camera(128).pixel_of(scene.box_centres[2] + np.array([0.0, 0.0, 3.0]))  # palm top
    assert np.any(view.labels == GRIPPER)
    assert view.labels[i, j] == GRIPPER


def test_tip_hole_and_holder_in_view_for_every_committed_case():
    """Side camera: tip, hole centre and all holder corners project inside the image (1 px margin) for
    every initial configuration of every committed case set, and at the hand-off / full depth; the wrist
    camera always sees the tip."""
    from rodforesight.core.cases import load_cases
    from rodforesight.core.cli.arguments import cases_dir

    side = side_camera(64)
    w, D = TASK.hole.holder_half_width_mm, TASK.hole.holder_depth_mm
    corners = np.array([[x, y, z] for x in (-w, w) for y in (0.0, D) for z in (-w, w)])
    n = 0
    for path in sorted(cases_dir().glob("*.json")):
        for case in load_cases(path):
            off = np.asarray(case.hole_offset_mm)
            for g in (
                case.initial_g,
                np.array([0.0, 0.0, -10.0, 0.0, 0.0]),
                np.array([0.0, 0.0, 20.0, 0.0, 0.0]),
            ):
                geom = straight_geometry(TASK, g, case.grasp, case.diameter_mm)
                assert side.in_view(geom.tip + off, margin_px=1.0), (path.name, case.id, g)
                wrist = wrist_camera(geom.gripper_position + off, geom.gripper_rotation, 64)
                assert wrist.in_view(geom.tip + off, margin_px=1.0), (path.name, case.id, g)
            assert side.in_view(off, margin_px=1.0) and np.all(side.in_view(corners + off, margin_px=1.0))
            n += 1
    assert n >= 90 + 256
