"""The simulated camera and arm: intrinsics against rendered markers, velocity tracking,
determinism of rendering."""

import dataclasses

import numpy as np
import pytest
from conftest import marker_centroid_errors

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.primitives import Sphere


@pytest.fixture(scope="module")
def marker_sim(spheres_scene):
    """A scene with one small marker sphere and an odd camera: fx != fy, principal point far
    off the centre."""
    from vs_mujoco.sim.simulation import Simulation

    intr = Intrinsics(430.0, 470.0, 350.3, 330.7, 800, 600)
    cam = dataclasses.replace(spheres_scene.camera, intrinsics=intr)
    marker = Sphere("marker", np.zeros(3), 0.004, (1.0, 0.0, 0.0))
    scene = dataclasses.replace(spheres_scene, camera=cam, targets=(marker,))
    sim = Simulation(scene)
    yield sim, scene
    sim.close()


def test_rendered_markers_land_where_K_says(marker_sim):
    """Markers at known world points: pixel centroid = K * projection within 0.3 px."""
    sim, scene = marker_sim
    errs = marker_centroid_errors(sim, scene.targets[0].color, (0.3, 0.6))
    assert max(errs) <= 0.3, errs


def test_constant_velocity_command_is_tracked(circles_sim):
    """A constant joint-velocity command held for 0.5 s moves each joint by v * 0.5 s to
    within 2 % (+ 1 mrad): the servo's start-up lag."""
    sim, scene = circles_sim
    sim.reset(scene.initial_q)
    v = np.array([0.2, -0.15, 0.1, 0.2, -0.3, 0.25, 0.4])
    q0 = sim.q
    for _ in range(15):  # camera-rate chunks, as the loop does
        sim.step(v, 1.0 / 30.0)
    moved = sim.q - q0
    expected = v * sim.time
    np.testing.assert_allclose(moved, expected, rtol=0.02, atol=1e-3)
    np.testing.assert_allclose(sim.qdot, v, rtol=0.01, atol=1e-3)
    sim.set_q(scene.initial_q)


def test_image_and_camera_pose_after_a_step_are_those_of_the_new_joints(circles_sim):
    """After a step, camera_pose() is Pinocchio's at the new q (not the pose before the last
    physics substep, which mj_step leaves behind), and the image is that of set_q(q)."""
    from vs_mujoco.sim.robot import Kinematics

    sim, scene = circles_sim
    kin = Kinematics(scene.camera.T_hand_camera)
    sim.reset(scene.initial_q)
    for _ in range(3):
        sim.step(np.array([0.3, -0.2, 0.2, 0.3, -0.3, 0.3, 0.4]), 1.0 / 30.0)
    q = sim.q
    np.testing.assert_allclose(sim.camera_pose(), kin.camera_pose(q), atol=1e-9)
    img = sim.render_camera()
    sim.set_q(q)
    np.testing.assert_array_equal(sim.render_camera(), img)
    sim.set_q(scene.initial_q)


def test_nan_command_is_refused(circles_sim):
    """A NaN never reaches the actuators."""
    sim, _ = circles_sim
    before = sim.data.ctrl.copy()
    from vs_mujoco.exceptions import ControlError

    with pytest.raises(ControlError):
        sim.step(np.full(7, np.nan), 0.01)
    np.testing.assert_array_equal(sim.data.ctrl, before)


def test_rendering_is_deterministic(spheres_sim):
    """The same state rendered twice (and by a second simulation) gives identical images."""
    from vs_mujoco.sim.simulation import Simulation

    sim, scene = spheres_sim
    sim.set_q(scene.initial_q)
    a, b = sim.render_camera(), sim.render_camera()
    with Simulation(scene) as other:
        c = other.render_camera()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_targets_are_in_their_colour_boxes_and_the_scene_grey(spheres_sim):
    """Many pixels of each target's colour (lit, vs_mujoco.scene.colours); everything else is grey
    (tests/test_colours.py checks the lighting factor itself)."""
    import cv2

    from vs_mujoco.scene.colours import pixel_box

    sim, scene = spheres_sim
    sim.set_q(scene.initial_q)
    img = sim.render_camera()
    for t in scene.targets:
        lo, hi = pixel_box(t.color)
        assert np.count_nonzero(cv2.inRange(img, lo, hi)) > 200
    img = img.astype(int)
    grey = np.abs(img - img.mean(-1, keepdims=True)).max(-1) < 8
    assert grey.mean() > 0.8


def test_actuator_limits_are_the_urdf_limits_pinocchio_loads(circles_sim):
    """MuJoCo's servo control and force ranges equal Pinocchio's velocity and effort limits
    (both read from the same URDF, by different parsers)."""
    from vs_mujoco.sim.robot import Kinematics

    sim, scene = circles_sim
    kin = Kinematics(scene.camera.T_hand_camera)
    ctrl = sim.model.actuator_ctrlrange[sim.actuator_ids]
    force = sim.model.actuator_forcerange[sim.actuator_ids]
    np.testing.assert_allclose(ctrl[:, 1], kin.v_max)
    np.testing.assert_allclose(ctrl[:, 0], -kin.v_max)
    np.testing.assert_allclose(force[:, 1], kin.model.effortLimit)


@pytest.fixture(scope="module")
def quick_renderer(quick_sim):
    """An offscreen renderer of the quick scene's model at the hand camera's render size,
    beside the simulation's own."""
    import mujoco

    sim, _ = quick_sim
    intr = sim.sensor.render_intrinsics
    r = mujoco.Renderer(sim.model, height=intr.height, width=intr.width)
    yield r
    r.close()


def _full_render(sim, renderer):
    """The hand camera's image with every geom group drawn (no culling)."""
    import mujoco

    renderer.update_scene(sim.data, camera=sim.camera_id, scene_option=mujoco.MjvOption())
    return renderer.render()


def _arm_less_render(sim, renderer):
    import mujoco

    from vs_mujoco.sim.model import ARM_GROUP

    opt = mujoco.MjvOption()
    opt.geomgroup[ARM_GROUP] = 0
    renderer.update_scene(sim.data, camera=sim.camera_id, scene_option=opt)
    return renderer.render()


def test_culled_render_is_pixel_identical_along_a_run(quick_sim, quick_renderer):
    """Every frame of a closed-loop run, re-rendered from its recorded joints: the hand
    camera's image (arm culled when out of view) equals the full render."""
    from vs_mujoco.pipeline.run import run_pipeline

    sim, scene = quick_sim
    res = run_pipeline(scene, sim=sim).loop
    assert res is not None and res.frames > 20
    culled = 0
    for q in res.record["q"]:
        sim.set_q(q)
        culled += not sim.arm_may_be_in_view()
        np.testing.assert_array_equal(sim.render_camera(), _full_render(sim, quick_renderer))
    assert culled == res.frames  # the arm is never in this scene's view: always culled
    sim.set_q(scene.initial_q)


def test_a_link_in_view_is_rendered(quick_sim, quick_renderer):
    """Joint configurations where some link shows in the hand camera's image (found by
    comparing renders with and without the arm's geoms): the cull keeps the arm there."""
    sim, scene = quick_sim
    rng = np.random.default_rng(3)
    from vs_mujoco.scene.robots import PANDA

    lo, hi = sim.model.jnt_range[[sim.model.joint(n).id for n in PANDA.arm_joints]].T
    seen = 0
    for _ in range(300):
        q = rng.uniform(lo, hi)
        sim.set_q(q)
        full = _full_render(sim, quick_renderer)
        if np.array_equal(full, _arm_less_render(sim, quick_renderer)):
            continue  # no arm pixel in this view
        seen += 1
        assert sim.arm_may_be_in_view()
        np.testing.assert_array_equal(sim.render_camera(), full)
        if seen == 5:
            break
    assert seen == 5
    sim.set_q(scene.initial_q)


@pytest.mark.parametrize("value, expected", [("", "egl"), ("osmesa", "osmesa")])
def test_mujoco_gl_empty_counts_as_unset(value, expected):
    """MUJOCO_GL set but empty gets EGL (MuJoCo would take it for GLFW, which needs a
    display); a backend the user chose is kept."""
    import subprocess
    import sys

    env = {**__import__("os").environ, "MUJOCO_GL": value}
    out = subprocess.run([sys.executable, "-c", "import os, vs_mujoco; "
                          "print(os.environ['MUJOCO_GL'])"], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == expected
