"""Every robot description (vs_mujoco.scene.robots.ROBOTS) against its sources: the URDF,
Pinocchio's model, MuJoCo's model and rendered images. Each check runs for every robot; a
robot added without an entry in ROBOT_SCENES fails test_every_robot_has_a_scene."""

import dataclasses

import numpy as np
import pytest
from brute_force import central_difference
from conftest import marker_centroid_errors

from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec, pose_error
from vs_mujoco.scene.robots import ROBOTS
from vs_mujoco.sim.robot import Kinematics, find_robot_files, urdf_joint_limits

#: per robot, a scene of it whose initial view has the camera well above the floor
ROBOT_SCENES = {"panda": "three_spheres.toml", "ur5": "ur5_three_spheres.toml"}
NAMES = sorted(ROBOTS)


def test_every_robot_has_a_scene():
    assert set(ROBOT_SCENES) == set(ROBOTS)


@pytest.fixture(scope="module", params=NAMES)
def robot_scene(request):
    from conftest import SCENES

    from vs_mujoco.scene.loader import load_scene

    scene = load_scene(SCENES / ROBOT_SCENES[request.param])
    assert scene.robot is ROBOTS[request.param]
    return scene


@pytest.fixture(scope="module")
def robot_sim(robot_scene):
    from vs_mujoco.sim.simulation import Simulation

    sim = Simulation(robot_scene)
    yield sim, robot_scene
    sim.close()


@pytest.mark.parametrize("name", NAMES)
def test_description_matches_its_urdf(name):
    """The URDF is example-robot-data's; its <limit> joints include the arm joints, in the
    URDF's order with the revolute joints the description locks left out; the locked joints
    and the flange link exist; the default and base configurations lie inside the limits."""
    import xml.etree.ElementTree as ET

    r = ROBOTS[name]
    f = find_robot_files(r)
    assert f.urdf.is_file() and "example-robot-data" in str(f.share)
    root = ET.fromstring(f.urdf.read_text())
    moving = [j.get("name") for j in root.iter("joint") if j.get("type") in
              ("revolute", "continuous", "prismatic")]
    assert [j for j in moving if j not in r.locked_joints] == list(r.arm_joints)
    assert set(r.locked_joints) <= set(moving)
    assert r.flange in {link.get("name") for link in root.iter("link")}
    lim = urdf_joint_limits(r)
    lo = np.array([lim[j]["lower"] for j in r.arm_joints])
    hi = np.array([lim[j]["upper"] for j in r.arm_joints])
    for q in (r.initial_q, *r.base_configurations):
        assert np.all(lo < np.array(q)) and np.all(np.array(q) < hi)


def test_mujoco_joints_actuators_and_camera_are_the_descriptions(robot_sim):
    """Exactly the arm's hinges, limited to the ranges Pinocchio loads; one velocity servo per
    joint with the URDF's velocity and effort limits and the description's gain; the hand
    camera on the flange body at the hand-eye translation."""
    import mujoco

    sim, scene = robot_sim
    m, r = sim.model, scene.robot
    kin = Kinematics(scene.camera.T_hand_camera, r)
    lim = urdf_joint_limits(r)
    assert m.njnt == m.nq == m.nv == m.nu == r.dof == kin.nq
    assert tuple(m.joint(i).name for i in range(m.njnt)) == r.arm_joints
    for i, name in enumerate(r.arm_joints):
        j = m.joint(name)
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j.id]
        np.testing.assert_allclose(j.range, [kin.q_lower[i], kin.q_upper[i]], atol=1e-12)
        a = m.actuator(f"{name}_velocity")
        assert a.trnid[0] == j.id
        np.testing.assert_allclose(a.ctrlrange, [-lim[name]["velocity"], lim[name]["velocity"]])
        np.testing.assert_allclose(a.forcerange, [-lim[name]["effort"], lim[name]["effort"]])
        assert a.gainprm[0] == pytest.approx(r.servo_kv[i])
    c = sim.camera_id
    assert m.body(m.cam_bodyid[c]).name == r.flange
    np.testing.assert_allclose(m.cam_pos[c], scene.camera.T_hand_camera[:3, 3], atol=1e-12)


def test_pinocchio_and_mujoco_agree_on_camera_pose(robot_sim):
    """20 random configurations inside the limits: the two camera poses agree to 1e-9 m and
    1e-9 rad."""
    sim, scene = robot_sim
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(kin.q_lower, kin.q_upper)
        sim.set_q(q)
        dt, dr = pose_error(sim.camera_pose(), kin.camera_pose(q))
        assert dt < 1e-9 and dr < 1e-9
    sim.set_q(scene.initial_q)


def test_camera_jacobian_matches_finite_differences(robot_scene):
    """Pinocchio's camera Jacobian (6, n), LOCAL, against central differences of the camera
    pose at the scene's initial and two random configurations."""
    kin = Kinematics(robot_scene.camera.T_hand_camera, robot_scene.robot)
    rng = np.random.default_rng(2)
    for q in (robot_scene.initial_q, *rng.uniform(kin.q_lower, kin.q_upper, (2, kin.nq))):
        J = kin.camera_jacobian(q)
        assert J.shape == (6, robot_scene.robot.dof)
        T0 = kin.camera_pose(q)

        def body_offset(qq, T0=T0):
            T = kin.camera_pose(qq)
            return np.r_[T0[:3, :3].T @ (T[:3, 3] - T0[:3, 3]),
                         matrix_to_rotvec(T0[:3, :3].T @ T[:3, :3])]

        np.testing.assert_allclose(J, central_difference(body_offset, q, 1e-6), atol=1e-6)


def test_wrist_point_is_on_the_last_axis(robot_scene):
    """The wrist point's camera-frame coordinates are the same whatever the joints (the last
    joint turns the camera about it): 50 random configurations, Pinocchio's joint placement."""
    kin = Kinematics(robot_scene.camera.T_hand_camera, robot_scene.robot)
    w = kin.wrist_in_camera()
    rng = np.random.default_rng(3)
    for q in rng.uniform(kin.q_lower, kin.q_upper, (50, kin.nq)):
        T = kin.camera_pose(q)
        p = kin.data.oMi[kin.model.njoints - 1].translation
        np.testing.assert_allclose(T[:3, :3] @ w + T[:3, 3], p, atol=1e-12)


def test_rendered_marker_lands_where_K_says(robot_scene):
    """A 4 mm marker at 12 known points in front of the camera (initial view, principal
    point off the image centre): the centroid of its rendered pixels is K times its
    projection within 0.3 px."""
    from vs_mujoco.geometry.camera import Intrinsics
    from vs_mujoco.geometry.primitives import Sphere
    from vs_mujoco.sim.simulation import Simulation

    intr = Intrinsics(430.0, 470.0, 350.3, 330.7, 800, 600)
    cam = dataclasses.replace(robot_scene.camera, intrinsics=intr)
    marker = Sphere("marker", np.zeros(3), 0.004, (1.0, 0.0, 0.0))
    scene = dataclasses.replace(robot_scene, camera=cam, targets=(marker,))
    with Simulation(scene) as sim:
        errs = marker_centroid_errors(sim, marker.color, (0.3, 0.5))
    assert max(errs) <= 0.3, errs


def test_the_external_view_draws_the_visual_meshes(robot_scene):
    """The external view's model has the arm's converted visual meshes (group 2), one or more
    per URDF link with a <visual> mesh, and its render shows the arm: the pixels that change
    when the arm moves away are many."""
    from vs_mujoco.sim.meshes import urdf_visuals
    from vs_mujoco.sim.model import VISUAL_GROUP
    from vs_mujoco.sim.simulation import ExternalView

    view = ExternalView(robot_scene)
    try:
        a = view.render(np.r_[robot_scene.initial_q])
        assert view.visual
        m = view.model
        links = {m.body(m.geom_bodyid[g]).name for g in np.flatnonzero(
            m.geom_group == VISUAL_GROUP)}
        assert links == {link for link, _, _ in urdf_visuals(robot_scene.robot)}
        q = np.array(robot_scene.initial_q, dtype=float)
        q[0] += 1.5  # the arm turned away about its base
        b = view.render(q)
    finally:
        view.close()
    assert np.count_nonzero(np.any(a != b, axis=-1)) > 2000


def test_ik_reaches_the_paper_displacement(robot_scene):
    """The scene's desired displacement is reached to 1e-4 m and 1e-4 rad inside the
    limits."""
    from vs_mujoco.sim.views import resolve_views

    kin = Kinematics(robot_scene.camera.T_hand_camera, robot_scene.robot)
    v = resolve_views(robot_scene, kin)
    T = invert_transform(v.T_world_initial) @ kin.camera_pose(v.q_desired)
    d = robot_scene.desired
    assert np.linalg.norm(T[:3, 3] - d.translation) < 1e-4
    assert np.linalg.norm(matrix_to_rotvec(T[:3, :3]) - d.rotation_vector) < 1e-4
    assert kin.limit_margin(v.q_desired) > 0.05
