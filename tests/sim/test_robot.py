"""Kinematics of the Panda: IK to the paper displacements, branches, reach bounds (the camera
pose and Jacobian of every robot: tests/sim/test_robot_models.py)."""

import numpy as np
import pytest

from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec, pose_error
from vs_mujoco.sim.robot import Kinematics, find_robot_files
from vs_mujoco.sim.views import resolve_views


def test_urdf_comes_from_example_robot_data():
    """The URDF is read from the installed package, not from this repository."""
    f = find_robot_files()
    assert f.urdf.is_file() and "example-robot-data" in str(f.share)


@pytest.mark.parametrize("scene_fixture", ["circles_scene", "spheres_scene"])
def test_ik_reaches_paper_displacements(request, scene_fixture):
    """The paper's displacements are reached to 1e-4 m and 1e-4 rad, inside the limits."""
    scene = request.getfixturevalue(scene_fixture)
    kin = Kinematics(scene.camera.T_hand_camera)
    v = resolve_views(scene, kin)
    T = invert_transform(v.T_world_initial) @ kin.camera_pose(v.q_desired)
    assert np.linalg.norm(T[:3, 3] - scene.desired.translation) < 1e-4
    assert np.linalg.norm(matrix_to_rotvec(T[:3, :3]) - scene.desired.rotation_vector) < 1e-4
    assert kin.limit_margin(v.q_desired) > 0.3


def test_ik_branch_keeps_the_first_seed_away_from_singularities(spheres_scene):
    """solve_ik_branch: the first seed's solution when it is well conditioned; past a seed
    whose solution is too close to a singularity, the next seed's; when no solution meets the
    bound, the best-conditioned one with the reason; every solution poses the camera (checked
    by forward kinematics)."""
    from vs_mujoco.exceptions import UnreachablePoseError

    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    views = resolve_views(spheres_scene, kin)
    T = views.T_world_desired
    q1, s1, why = kin.solve_ik_branch(T, (views.q_desired,), limit_margin=0.0, smin_min=0.0)
    np.testing.assert_allclose(q1, views.q_desired, atol=1e-6)
    assert why == "" and s1 == pytest.approx(kin.jacobian_smin(views.q_desired))
    # a bound the first seed's solution misses but another's meets
    mid = 0.5 * (kin.q_lower + kin.q_upper)
    q_mid = kin.solve_ik(T, mid, limit_margin=0.0)
    s_mid = kin.jacobian_smin(q_mid)
    if abs(s_mid - s1) > 1e-3:
        lo, hi = sorted([(s1, views.q_desired), (s_mid, mid)], key=lambda x: x[0])
        bound = 0.5 * (lo[0] + hi[0])
        q, s, why = kin.solve_ik_branch(T, (lo[1], hi[1]), limit_margin=0.0, smin_min=bound)
        assert s == pytest.approx(hi[0], abs=1e-6) and why == ""
    q, s, why = kin.solve_ik_branch(T, (views.q_desired, mid), limit_margin=0.0, smin_min=10.0)
    assert s == pytest.approx(max(s1, s_mid), abs=1e-6) and "singular" in why
    for qq in (q1, q):
        assert np.linalg.norm(pose_error(kin.camera_pose(qq), T)[0]) < 1e-4
    far = T.copy()
    far[:3, 3] += [5.0, 0.0, 0.0]
    with pytest.raises(UnreachablePoseError):
        kin.solve_ik_branch(far, (views.q_desired,), limit_margin=0.0, smin_min=0.0)


def test_follow_poses_stays_on_the_branch_and_stops_where_it_cannot(spheres_scene):
    """Kinematics.follow_poses: along the camera poses of a smooth joint motion (forward
    kinematics of a joint-space line, the reference) every pose is reached, each solution
    next to the last (no jump) and placing the camera there; a pose beyond the reach stops it
    at that index with the IK's reason; a step larger than ``max_step_rad`` stops it as a
    jump, naming the joint."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    views = resolve_views(spheres_scene, kin)
    s = np.linspace(0.0, 1.0, 41)[:, None]
    q_line = views.q_initial + s * (views.q_desired - views.q_initial)
    poses = np.array([kin.camera_pose(q) for q in q_line])
    qs, stop, why = kin.follow_poses(poses[1:], views.q_initial)
    assert stop is None and why == "" and qs.shape == (41, 7)
    assert np.abs(np.diff(qs, axis=0)).max() < 0.3
    for q, T in zip(qs, poses, strict=True):
        dp, dr = pose_error(kin.camera_pose(q), T)
        assert np.linalg.norm(dp) < 1e-4 and np.linalg.norm(dr) < 1e-4
        assert kin.limit_margin(q) >= 0.02 - 1e-9
    far = poses.copy()
    far[25, :3, 3] += [5.0, 0.0, 0.0]
    qs, stop, why = kin.follow_poses(far[1:], views.q_initial)
    assert stop == 24 and len(qs) == 25 and "no joint configuration" in why
    step = np.abs(np.diff(q_line, axis=0)).max()
    qs, stop, why = kin.follow_poses(poses[1:], views.q_initial, max_step_rad=0.2 * step)
    assert stop == 0 and len(qs) == 1 and "jump" in why and "joint" in why


def test_camera_reach_bounds_every_configuration_and_is_attained():
    """The camera's reach from the shoulder: no configuration of 5000 others (another seed)
    lies farther, it is below the triangle inequality over the links and the hand-eye offset,
    and the farthest sample comes within 5 cm of it (the maximum is real, not inflated)."""
    from vs_mujoco.studies.random_scenes import default_kinematics

    kin = default_kinematics()
    reach = kin.camera_reach_m()
    import pinocchio as pin

    c = kin.shoulder()
    for q in (kin.q_lower, kin.q_upper, 0.5 * (kin.q_lower + kin.q_upper)):
        # the shoulder does not move with the joints: joint 1's origin in the world
        pin.forwardKinematics(kin.model, kin.data, q)
        np.testing.assert_allclose(kin.data.oMi[1].translation, c, atol=1e-12)
    rng = np.random.default_rng(12345)
    d = [np.linalg.norm(kin.camera_pose(q)[:3, 3] - c)
         for q in rng.uniform(kin.q_lower, kin.q_upper, (5000, 7))]
    assert max(d) <= reach
    m = kin.model
    links = sum(np.linalg.norm(m.jointPlacements[j].translation) for j in range(2, m.njoints))
    hand = np.linalg.norm(m.frames[kin.camera_frame_id].placement.translation)
    assert reach <= links + hand
    assert max(d) >= reach - 0.05


def test_wrist_point_is_fixed_in_the_camera_frame_and_its_reach_bounds_it():
    """The wrist point (panda_link7's origin, Pinocchio's forward kinematics) has the same
    camera-frame coordinates at 200 random configurations; its distance from the shoulder
    over 5000 random configurations (another seed) stays below wrist_reach_m and comes
    within 5 cm of it; and it is shorter than the camera's reach."""
    import pinocchio as pin

    from vs_mujoco.studies.random_scenes import default_kinematics

    kin = default_kinematics()
    w = kin.wrist_in_camera()
    fid = kin.model.getFrameId("panda_link7")
    rng = np.random.default_rng(777)
    c = kin.shoulder()
    d = []
    for i, q in enumerate(rng.uniform(kin.q_lower, kin.q_upper, (5000, 7))):
        pin.framesForwardKinematics(kin.model, kin.data, q)
        p = kin.data.oMf[fid].translation
        d.append(np.linalg.norm(p - c))
        if i < 200:
            T = kin.data.oMf[kin.camera_frame_id].homogeneous
            np.testing.assert_allclose(T[:3, :3] @ w + T[:3, 3], p, atol=1e-12)
    reach = kin.wrist_reach_m()
    assert max(d) <= reach and max(d) >= reach - 0.05
    assert reach < kin.camera_reach_m()


def test_a_draw_whose_wrist_is_beyond_the_reach_is_refused_before_the_ik(tmp_path,
                                                                        monkeypatch):
    """A desired camera 0.9 m from the shoulder (within the camera's reach) looking at the
    shoulder: its wrist point, 22 cm behind it, is out of reach; refused without the IK."""
    from vs_mujoco.geometry.frames import invert_transform
    from vs_mujoco.studies.random_scenes import BASE_Q, default_kinematics

    kin = default_kinematics()
    T_wc = kin.camera_pose(BASE_Q[0])
    c = kin.shoulder()
    p = c + np.array([0.9, 0.0, 0.0])
    z = (c - p) / np.linalg.norm(c - p)  # the optical axis, towards the shoulder
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    T_des = np.eye(4)
    T_des[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T_des[:3, 3] = p
    assert np.linalg.norm(p - c) < kin.camera_reach_m()
    w = T_des[:3, :3] @ kin.wrist_in_camera() + p
    assert np.linalg.norm(w - c) > kin.wrist_reach_m() + 0.1
    _refused_without_ik(tmp_path, monkeypatch, "wrist", T_wc, invert_transform(T_wc) @ T_des,
                        "wrist point")


def _refused_without_ik(tmp_path, monkeypatch, name, T_wc, T_cd, match):
    """write_valid_scene refuses the draw (desired camera T_cd in the initial camera T_wc,
    one sphere) with a message matching ``match``, writes nothing, and never calls the IK."""
    from vs_mujoco.exceptions import SceneError
    from vs_mujoco.studies.random_scenes import BASE_Q, scene_draw, write_valid_scene

    targets = [{"kind": "sphere", "center": np.array([0.0, 0.0, 0.5]), "radius": 0.03}]

    def no_ik(*a, **k):
        raise AssertionError("the IK was called")

    monkeypatch.setattr(Kinematics, "solve_ik", no_ik)
    with pytest.raises(SceneError, match=match):
        write_valid_scene(name, "spheres", 0, tmp_path, (320, 240), 10.0, 3,
                          lambda: scene_draw(BASE_Q[0], T_wc, targets, T_cd))
    assert not (tmp_path / f"{name}.toml").exists()


def test_a_draw_beyond_the_reach_is_refused_before_the_ik(tmp_path, monkeypatch):
    """write_valid_scene refuses a desired camera 1.5 m beyond the initial one without
    calling the IK, and says why."""
    from vs_mujoco.studies.random_scenes import BASE_Q, default_kinematics

    kin = default_kinematics()
    T_wc = kin.camera_pose(BASE_Q[0])
    far = np.eye(4)
    far[2, 3] = 1.5
    _refused_without_ik(tmp_path, monkeypatch, "far", T_wc, far, "beyond its reach")
