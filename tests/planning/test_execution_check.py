"""The kinematic dry run (vs_mujoco.planning.execution_check): a plan the arm can follow is
executed to its end
within the limits; with ``planner.check_execution`` one that stalls the arm at a joint limit
is planned infeasible, with the reason, instead of timing out."""

from pathlib import Path

import numpy as np
from conftest import slow_time_law

from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.planning.execution_check import END_TOL_M, END_TOL_RAD, dry_run
from vs_mujoco.planning.trajectory import time_law
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.records import Status
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views

DATA = Path(__file__).parents[1] / "data"



def test_a_followable_path_is_executed_to_its_end_within_the_limits(spheres_scene):
    """The three spheres' straight path to the true desired view: the dry run ends on the
    path's end (checked by forward kinematics of its last joints, against the true desired
    camera pose), never inside the controller's joint margin, and on the desired view."""
    scene = spheres_scene
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    path = PolynomialPath(views.T_initial_desired)
    law = time_law(path, scene.controller, kin, views.T_world_initial, views.q_initial,
                   q_hint=views.q_desired)
    run = dry_run(path, law, kin, views.T_world_initial, views.q_initial, scene.controller)
    assert run.reached and run.reason() == ""
    E = invert_transform(kin.camera_pose(run.q_end)) @ views.T_world_desired
    assert np.linalg.norm(E[:3, 3]) <= END_TOL_M
    assert np.linalg.norm(matrix_to_rotvec(E[:3, :3])) <= END_TOL_RAD
    assert run.min_limit_margin_rad >= 0.02 - 1e-9 and run.limit_joints == ()
    assert run.behind_w is None


def test_with_the_execution_check_a_plan_the_arm_stalls_on_is_refused():
    """rotation_circles_08523 (seeds 8500-8599) timed out after 30 s with 4.7 px left, on a
    feasible plan whose every pose the IK reaches: on the way to the estimated end of its
    165-degree roll, joint 7 reaches its margin, where the six joints left are near-singular
    (the kinematic arm, unlike the loop, then leaves it again to settle on the desired view).
    With ``planner.check_execution`` the plan and its four re-planned paths are refused, with
    the reason; the dry run of the refused plan stops short of its end with joint 7 held
    (aimed at the path's end, its last camera pose is 1.7 cm from it by forward kinematics,
    against END_TOL_M = 2 mm; the straight path's, 3 um).
    (The straight path to the *true* desired view is executed: the dry run does not refuse
    the task itself.)"""
    import dataclasses

    scene = load_scene(DATA / "rotation_circles_08523.toml")
    scene = dataclasses.replace(scene, planner=dataclasses.replace(scene.planner,
                                                                   check_execution=True))
    res = run_pipeline(scene, strategy="planned")
    assert res.status == Status.INFEASIBLE_PLAN
    notes = " ".join(res.record.plan.notes)
    assert "joint(s) 7 held at the limit margin" in notes
    assert res.plan is not None and res.plan.g_star > 0  # the image constraints hold
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    for path, reached in ((res.plan.path, False), (PolynomialPath(views.T_initial_desired),
                                                  True)):
        cfg = slow_time_law(scene.controller)
        law = time_law(path, cfg, kin, views.T_world_initial, views.q_initial,
                       q_hint=views.q_desired)
        run = dry_run(path, law, kin, views.T_world_initial, views.q_initial,
                      cfg, T_world_final=views.T_world_desired)
        assert run.reached == reached, run
        if not reached:  # joint 7 at its margin when the path ends
            assert 7 in run.held_at_path_end and "joint(s) 7 held" in run.reason()
        # aimed at the path's end itself, the arm stops short of it where it stalls (forward
        # kinematics of its last joints against the planned end: 1.7 cm on the refused plan,
        # joint 7 within 0.03 rad of its upper limit) and reaches it on the straight path
        run = dry_run(path, law, kin, views.T_world_initial, views.q_initial, cfg)
        E = invert_transform(kin.camera_pose(run.q_end)) @ views.T_world_initial \
            @ path.pose(1.0)
        stopped = np.linalg.norm(E[:3, 3]) > END_TOL_M or \
            np.linalg.norm(matrix_to_rotvec(E[:3, :3])) > END_TOL_RAD
        assert stopped != reached, (E, run)
        assert (kin.q_upper[6] - run.q_end[6] < 0.03) != reached


def test_a_plan_the_arm_stalls_on_is_executed_towards_another_end_configuration(
        tmp_path, monkeypatch):
    """fov family, spheres, seed 8512 (a tuning scene, as built before the family required
    that the arm follow the straight camera path): on the time law's chain towards the
    desired view's configuration the arm would stop short of the planned end with joint 7
    held at its margin. Led towards another configuration at the path's end (IK from the
    desired view's with joint 7 turned), the dry run reaches the end, the plan keeps it, and
    the loop converges on it. Without the other configurations the plan is refused. (The
    arm's joint path by continuation, tried first, executes this plan too: it is taken away
    here, to test the other configurations.)"""
    from vs_mujoco.planning import scene_planner

    scene = load_scene(Path(__file__).parents[1] / "data" / "fov_spheres_08512.toml")
    monkeypatch.setattr(Kinematics, "follow_poses",
                        lambda self, T, q0, **kw: (np.asarray(q0)[None], 0, "taken away"))
    res = run_pipeline(scene, strategy="planned")
    assert res.status == Status.CONVERGED, res.record.message
    assert res.plan is not None and res.plan.arm_end is not None
    notes = " ".join(res.record.plan.notes)
    assert "another configuration at the path's end" in notes and "joint(s) 7 held" in notes
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    # the other end configuration places the camera at the planned end (forward kinematics)
    E = invert_transform(kin.camera_pose(res.plan.arm_end)) @ views.T_world_initial \
        @ res.plan.path.pose(1.0)
    assert np.linalg.norm(E[:3, 3]) < 1e-4 and np.linalg.norm(res.plan.arm_end
                                                               - views.q_desired) > 0.1
    monkeypatch.setattr(scene_planner, "arm_end_candidates", lambda *a, **k: [])
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.status == Status.INFEASIBLE_PLAN
    assert "joint(s) 7 held" in " ".join(rec.plan.notes)


def test_the_dry_run_settles_on_the_desired_view_beyond_the_paths_end(spheres_scene):
    """The planned end is the VVS estimate, a few cm from the desired view; the loop's last
    reference row is the desired image itself. A path to a pose 1.5 cm from the true desired
    view: with ``T_world_final`` the desired view, the dry run follows the path (it comes
    within 2 mm of the path's end), then settles on the desired view (forward kinematics of
    its last joints, against the desired camera pose); aimed at the path's end it ends there,
    1.5 cm away from the desired view."""
    from vs_mujoco.planning.execution_check import NEAR_END_M

    scene = spheres_scene
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    off = np.eye(4)
    off[:3, 3] = [0.009, -0.012, 0.0]  # 1.5 cm, in the desired camera's frame
    path = PolynomialPath(views.T_initial_desired @ off)
    cfg = slow_time_law(scene.controller)
    law = time_law(path, cfg, kin, views.T_world_initial, views.q_initial,
                   q_hint=views.q_desired)
    for final, goal in ((views.T_world_desired, views.T_world_desired),
                        (None, views.T_world_desired @ off)):
        run = dry_run(path, law, kin, views.T_world_initial, views.q_initial,
                      cfg, T_world_final=final)
        assert run.reached, run.reason()
        assert run.closest_to_plan_end_m < 2e-3 < NEAR_END_M and run.held_at_path_end == ()
        E = invert_transform(kin.camera_pose(run.q_end)) @ goal
        assert np.linalg.norm(E[:3, 3]) <= END_TOL_M
        assert np.linalg.norm(matrix_to_rotvec(E[:3, :3])) <= END_TOL_RAD
        D = invert_transform(kin.camera_pose(run.q_end)) @ views.T_world_desired
        assert (np.linalg.norm(D[:3, 3]) < 1e-3) == (final is not None)


def test_a_six_joint_arm_executes_its_straight_path_to_its_end():
    """The UR5's three spheres (6 joints, no self-motion): the dry run of the straight path
    to the true desired view ends on it by forward kinematics, inside the joint margins, its
    chain of 6 joint angles from the time law."""
    scene = load_scene(Path(__file__).parents[2] / "scenes" / "ur5_three_spheres.toml")
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    path = PolynomialPath(views.T_initial_desired)
    law = time_law(path, scene.controller, kin, views.T_world_initial, views.q_initial,
                   q_hint=views.q_desired)
    assert law.posture(np.array([0.0, 1.0])).shape == (2, 6)
    run = dry_run(path, law, kin, views.T_world_initial, views.q_initial, scene.controller)
    assert run.reached and run.reason() == "" and run.q_end.shape == (6,)
    E = invert_transform(kin.camera_pose(run.q_end)) @ views.T_world_desired
    assert np.linalg.norm(E[:3, 3]) <= END_TOL_M
    assert np.linalg.norm(matrix_to_rotvec(E[:3, :3])) <= END_TOL_RAD
    assert run.min_limit_margin_rad >= 0.02 - 1e-9
