"""The two ends of a task (vs_mujoco.sim.views) on the paper scenes: joint angles and camera poses
against forward kinematics (Pinocchio and MuJoCo), the displacement against the scene file's,
and the in-view margins against brute-force projection of sampled 3-D outlines."""

import dataclasses
import re

import numpy as np
import pytest
from brute_force import circle_points, sphere_silhouette_rays
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import SceneError
from vs_mujoco.scene.settings import DesiredConfig
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import check_targets_in_view, resolve_views

SCENES = ["circles", "spheres"]


@pytest.fixture(scope="module")
def resolved(circles_scene, spheres_scene):
    out = {}
    for name, scene in (("circles", circles_scene), ("spheres", spheres_scene)):
        kin = Kinematics(scene.camera.T_hand_camera)
        out[name] = scene, kin, resolve_views(scene, kin)
    return out


def _outline_px(target, T_world_camera, intr, n=4000):
    """Pixels (n, 2) of the target's outline: sampled 3-D circle points, or the sphere's
    tangent rays, moved to the camera frame with numpy's inverse and projected through K."""
    T_cw = np.linalg.inv(T_world_camera)
    if target.kind == "circle":
        P = circle_points(target.center, target.normal, target.radius, n)
        P = P @ T_cw[:3, :3].T + T_cw[:3, 3]
        assert np.all(P[:, 2] > 0)
    else:
        o = T_cw[:3, :3] @ target.center + T_cw[:3, 3]
        P = sphere_silhouette_rays(o, target.radius, n)
    K = intr.matrix
    uvw = P @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def _brute_margin(target, T_world_camera, intr):
    """Smallest distance [px] of the sampled outline to the image's outer pixel edges."""
    uv = _outline_px(target, T_world_camera, intr)
    return min(uv[:, 0].min() + 0.5, intr.width - 0.5 - uv[:, 0].max(),
               uv[:, 1].min() + 0.5, intr.height - 0.5 - uv[:, 1].max())


@pytest.mark.parametrize("which", SCENES)
def test_views_are_the_forward_kinematics_of_their_joint_angles(which, resolved, request):
    """The poses are Kinematics.camera_pose of the joint angles (a fresh Pinocchio model) and
    MuJoCo's camera pose at those angles; the initial angles are the scene's, the desired
    ones inside the limits."""
    scene, kin, v = resolved[which]
    np.testing.assert_array_equal(v.q_initial, scene.initial_q)
    fresh = Kinematics(scene.camera.T_hand_camera)
    np.testing.assert_allclose(v.T_world_initial, fresh.camera_pose(v.q_initial), atol=1e-12)
    np.testing.assert_allclose(v.T_world_desired, fresh.camera_pose(v.q_desired), atol=1e-12)
    assert np.all(v.q_desired > kin.q_lower) and np.all(v.q_desired < kin.q_upper)
    sim, _ = request.getfixturevalue(f"{which}_sim")
    try:
        for q, T in ((v.q_initial, v.T_world_initial), (v.q_desired, v.T_world_desired)):
            sim.set_q(q)
            np.testing.assert_allclose(sim.camera_pose(), T, atol=1e-6)
    finally:
        sim.set_q(scene.initial_q)


@pytest.mark.parametrize("which", SCENES)
def test_T_initial_desired_is_the_scene_displacement(which, resolved):
    """For a displacement scene, inv(T_wi) T_wd is exp([r]x), t of the file (to the IK
    tolerance, 1e-5 m / 1e-5 rad)."""
    scene, _, v = resolved[which]
    R_ref = Rotation.from_rotvec(scene.desired.rotation_vector).as_matrix()
    T = v.T_initial_desired
    np.testing.assert_allclose(T, np.linalg.inv(v.T_world_initial) @ v.T_world_desired,
                               atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], scene.desired.translation, atol=1e-5)
    angle = Rotation.from_matrix(R_ref.T @ T[:3, :3]).magnitude()
    assert angle < 1e-5
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_desired_joint_angles_are_used_as_given(resolved):
    """A scene giving desired.q (no IK): q_desired is that q and its pose is its FK."""
    scene, kin, v = resolved["spheres"]
    q = v.q_desired + 0.01  # near the paper's desired view: targets still in view
    s2 = dataclasses.replace(scene, desired=DesiredConfig(q=q, rotation_vector=None,
                                                          translation=None))
    v2 = resolve_views(s2, kin)
    np.testing.assert_array_equal(v2.q_desired, q)
    np.testing.assert_allclose(v2.T_world_desired, kin.camera_pose(q), atol=1e-12)
    np.testing.assert_allclose(v2.T_world_initial, v.T_world_initial, atol=0)


@pytest.mark.parametrize("which", SCENES)
def test_margins_equal_brute_force_projection(which, resolved):
    """check_targets_in_view's margins at both ends equal the sampled outlines' distance to
    the image border (4000 samples: within 1e-4 px)."""
    scene, _, v = resolved[which]
    intr = scene.camera.intrinsics
    for T, which_view in ((v.T_world_initial, "initial"), (v.T_world_desired, "desired")):
        m = check_targets_in_view(scene, T, which_view, "robot.initial_q")
        ref = [_brute_margin(t, T, intr) for t in scene.targets]
        assert len(m) == len(scene.targets)
        np.testing.assert_allclose(m, ref, atol=1e-4)
        assert min(ref) > 0


def _rotate_camera(T, rotvec):
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(rotvec).as_matrix()
    return out


@pytest.mark.parametrize("which", SCENES)
def test_a_target_cut_by_the_border_is_refused(which, resolved):
    """Pan the camera until the brute-force margin of some target is negative: the view is
    refused on that target's field, with the number of px outside."""
    scene, _, v = resolved[which]
    intr = scene.camera.intrinsics
    for k in range(1, 60):
        T = _rotate_camera(v.T_world_initial, [0.0, 0.01 * k, 0.0])  # pan about camera y
        ref = [_brute_margin(t, T, intr) for t in scene.targets]
        if min(ref) < -2:
            break
    else:
        pytest.fail("panning never cut a target")
    with pytest.raises(SceneError, match=r"px outside it") as e:
        check_targets_in_view(scene, T, "initial", "robot.initial_q")
    # the first target (in file order) found outside is the one reported, with its overshoot
    first = next(j for j, r in enumerate(ref) if r < 0)
    assert e.value.field == f"targets[{first}]"
    px = float(re.search(r"is (\d+\.\d) px outside", str(e.value)).group(1))
    assert px == pytest.approx(-ref[first], abs=0.051)


def test_a_target_behind_the_camera_is_refused(resolved):
    scene, _, v = resolved["spheres"]
    T = _rotate_camera(v.T_world_initial, [0.0, np.pi, 0.0])  # look the other way
    with pytest.raises(SceneError, match="targets\\[0\\]"):
        check_targets_in_view(scene, T, "desired", "desired.q")


def test_overlapping_spheres_are_refused(resolved):
    """A camera on the line through two sphere centres sees one in front of the other."""
    scene, _, v = resolved["spheres"]
    a, b = scene.targets[0], scene.targets[2]  # far, near
    u = (b.center - a.center) / np.linalg.norm(b.center - a.center)
    eye = b.center + 0.5 * u  # beyond the near sphere, looking back along -u
    z = -u
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    with pytest.raises(SceneError, match="overlap") as e:
        check_targets_in_view(scene, T, "initial", "robot.initial_q")
    assert "'far'" in str(e.value) and "'near'" in str(e.value)


def test_initial_angles_outside_the_limits_are_refused(resolved):
    """The limits are the URDF's (Pinocchio's): just past panda_joint4's upper limit."""
    scene, kin, _ = resolved["spheres"]
    q = scene.initial_q.copy()
    q[3] = kin.q_upper[3] + 1e-3
    with pytest.raises(SceneError, match="panda_joint4") as e:
        resolve_views(dataclasses.replace(scene, initial_q=q), kin)
    assert e.value.field == "robot.initial_q[3]"


def test_a_desired_view_the_ik_misses_from_afar_is_reached_by_continuation():
    """ur5_two_circles: Gauss-Newton from the UR5's initial configuration stalls short of
    the desired view (its joints move by up to 1.6 rad); the continuation along the straight
    camera path reaches it, inside the joint limits (forward kinematics to 1e-5 m, rad)."""
    from conftest import SCENES

    from vs_mujoco.exceptions import UnreachablePoseError
    from vs_mujoco.geometry.frames import pose_error
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.views import desired_configuration

    scene = load_scene(SCENES / "ur5_two_circles.toml")
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    T_wi = kin.camera_pose(scene.initial_q)
    T_wd = T_wi @ scene.desired.T_initial_desired
    with pytest.raises(UnreachablePoseError):
        kin.solve_ik(T_wd, scene.initial_q)
    q = desired_configuration(kin, T_wi, T_wd, scene.initial_q)
    dt, dr = pose_error(kin.camera_pose(q), T_wd)
    assert dt < 1e-5 and dr < 1e-5 and kin.limit_margin(q) >= 0.05 - 1e-9
    assert resolve_views(scene, kin).q_desired == pytest.approx(q)
