"""Decorations of the external view land where the external camera's projection says."""

import numpy as np
import pytest

from vs_mujoco.sim.decorations import Polyline, frustum_polylines, thin


@pytest.fixture(scope="module")
def view(quick_sim):
    from vs_mujoco.sim.simulation import ExternalView

    sim, scene = quick_sim
    v = ExternalView(scene, (320, 240))
    yield v, sim
    v.close()


def _project(T_world_camera, intr, p):
    """Pixel coordinates of world points p (N, 3) by the pinhole model, written out."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    c = (p - t) @ R  # camera frame, OpenCV axes
    return np.column_stack([intr.fx * c[:, 0] / c[:, 2] + intr.cx,
                            intr.fy * c[:, 1] / c[:, 2] + intr.cy])


def test_a_path_is_drawn_where_its_points_project(view):
    """A line between two points in front of the external camera, in its colour: the pixels
    that change are on the segment between the projected ends (within 2.5 px), and pixels
    along it all change to the line's colour."""
    v, sim = view
    T, intr = v.camera_matrix()
    # two points 1.2 m in front of the external camera, apart across the view
    ahead = T[:3, 2]
    p = np.array([T[:3, 3] + 1.2 * ahead - 0.15 * T[:3, 0] - 0.1 * T[:3, 1],
                  T[:3, 3] + 1.2 * ahead + 0.2 * T[:3, 0] + 0.05 * T[:3, 1]])
    rgba = (1.0, 0.0, 1.0, 1.0)
    bare = v.render(sim.data.qpos)
    drawn = v.render(sim.data.qpos, [Polyline(p, rgba, 3.0)])
    changed = np.argwhere(np.any(drawn != bare, axis=-1))[:, ::-1].astype(float)  # (u, v)
    assert len(changed) > 50
    a, b = _project(T, intr, p)
    d = b - a
    s = np.clip((changed - a) @ d / (d @ d), 0.0, 1.0)
    dist = np.linalg.norm(changed - (a + s[:, None] * d), axis=1)
    assert dist.max() < 2.5
    for f in np.linspace(0.1, 0.9, 9):
        u, w = np.round(a + f * d).astype(int)
        np.testing.assert_allclose(drawn[w, u], [255, 0, 255], atol=3)


def test_decorations_hidden_behind_the_arm(view):
    """A line through the arm's body: where the arm is in front, it is not drawn."""
    v, sim = view
    T, intr = v.camera_matrix()
    hand = sim.data.xpos[sim.model.body("panda_link4").id]
    toward = (T[:3, 3] - hand) / np.linalg.norm(T[:3, 3] - hand)
    side = np.cross(toward, [0, 0, 1.0])
    side /= np.linalg.norm(side)
    behind = hand - 0.3 * toward  # beyond the link, seen from the camera
    p = np.array([behind - 0.4 * side, behind + 0.4 * side])
    bare = v.render(sim.data.qpos)
    drawn = v.render(sim.data.qpos, [Polyline(p, (1.0, 0.0, 1.0, 1.0), 3.0)])
    (u, w), = np.round(_project(T, intr, hand[None])).astype(int)
    np.testing.assert_array_equal(drawn[w, u], bare[w, u])  # the link hides it there
    assert np.any(np.all(drawn == [255, 0, 255], axis=-1))  # drawn elsewhere


def test_frustum_edges_are_the_image_corner_rays(quick_sim):
    sim, scene = quick_sim
    intr = scene.camera.intrinsics
    T = sim.camera_pose()
    lines = frustum_polylines(T, intr, depth=0.2)
    assert len(lines) == 5
    corners = np.array([ln.points[1] for ln in lines[:4]])
    np.testing.assert_allclose([ln.points[0] for ln in lines[:4]], [T[:3, 3]] * 4)
    uv = _project(T, intr, corners)
    np.testing.assert_allclose(uv, [[-0.5, -0.5], [intr.width - 0.5, -0.5],
                                    [intr.width - 0.5, intr.height - 0.5],
                                    [-0.5, intr.height - 0.5]], atol=1e-9)
    depth = (corners - T[:3, 3]) @ T[:3, 2]
    np.testing.assert_allclose(depth, 0.2)
    np.testing.assert_allclose(lines[4].points[[0, -1]], corners[[0, 0]])


def test_thin_keeps_the_ends():
    p = np.cumsum(np.ones((1000, 3)), axis=0)
    t = thin(p, 60)
    assert len(t) <= 60
    np.testing.assert_array_equal(t[[0, -1]], p[[0, -1]])
    np.testing.assert_array_equal(thin(p[:10], 60), p[:10])


def test_decorations_never_reach_the_hand_camera(quick_sim):
    """Rendering a decorated external view leaves the hand camera's image unchanged."""
    sim, scene = quick_sim
    before = sim.render_camera()
    T = sim.camera_pose()
    sim.render_external((160, 120), frustum_polylines(T, scene.camera.intrinsics))
    np.testing.assert_array_equal(sim.render_camera(), before)


def test_render_joints_poses_the_arm_like_the_simulation(view, quick_sim):
    """Joint angles given directly pose the external view's arm as the simulation's qpos."""
    v, sim = view
    _, scene = quick_sim
    q = scene.initial_q + 0.2
    sim.set_q(q)
    try:
        np.testing.assert_array_equal(v.render_joints(q), v.render(sim.data.qpos))
        assert not np.array_equal(v.render_joints(q), v.render_joints(scene.initial_q))
    finally:
        sim.set_q(scene.initial_q)
