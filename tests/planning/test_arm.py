"""The planner is robot-aware: a task the arm can only execute through a singular
configuration is planned infeasible with the reason, rather than left to time out."""

import dataclasses
from pathlib import Path

import numpy as np
from conftest import SCENES, slow_time_law, without_execution_check

from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.records import Status

DATA = Path(__file__).parents[1] / "data"


def test_a_desired_view_near_a_singularity_is_planned_infeasible():
    """near_singular: the desired view's joints put the camera at the desired pose (forward
    kinematics), where the camera Jacobian, by central differences of the camera pose in its
    own frame (translation and rotation vector of T(q)^-1 T(q + h e_j), Richardson
    extrapolated), has smallest singular value 0.028, below the controller's damped region
    (SINGULAR_REGION = 0.04). The plan is refused with that reason, and the value it prints
    is the finite-difference one to its three decimals."""
    import re

    from brute_force import central_difference

    from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec
    from vs_mujoco.servo.control import SINGULAR_REGION
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views

    scene = load_scene(SCENES / "near_singular.toml")
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    q = views.q_desired
    T0 = kin.camera_pose(q)
    D = invert_transform(T0) @ views.T_world_desired
    assert np.linalg.norm(D[:3, 3]) < 1e-4 and np.linalg.norm(matrix_to_rotvec(D[:3, :3])) < 1e-4

    def body_motion(qq):
        E = invert_transform(T0) @ kin.camera_pose(qq)
        return np.concatenate([E[:3, 3], matrix_to_rotvec(E[:3, :3])])

    J = central_difference(body_motion, q, h=1e-4, richardson=True)
    smin = np.linalg.svd(J, compute_uv=False)[-1]
    assert 0.025 < smin < 0.031 and smin < SINGULAR_REGION
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.status == Status.INFEASIBLE_PLAN
    notes = " ".join(rec.plan.notes)
    m = re.search(r"singular configuration \(smallest singular value of the camera Jacobian "
                  r"([0-9.]+) <", notes)
    assert m is not None, notes
    assert abs(float(m.group(1)) - smin) <= 5e-4 + 1e-6, (m.group(1), smin)


def test_a_plan_the_arm_cannot_follow_is_replanned(monkeypatch):
    """occlusion family, seed 8001, planned without the arm's reach (as before it was a
    constraint): the first feasible path passes a pose the arm cannot reach; another
    feasible path, planned from a random start, is taken, with a note."""
    from vs_mujoco.planning import scene_planner

    scene = load_scene(DATA / "occlusion_spheres_08001.toml")  # as built then
    monkeypatch.setattr(scene_planner, "arm_reach", lambda *a: None)
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.plan.feasible, rec.plan.notes
    assert any("re-planned" in n and "could not follow" in n for n in rec.plan.notes)
    assert rec.status == Status.CONVERGED


def test_a_straight_path_without_an_image_of_a_target_ends_with_a_status(tmp_path,
                                                                         monkeypatch):
    """rotation family, circles, seed 8017, estimated as before the roll-aligned start and
    the arm-aware choice among ambiguous candidates existed: the estimate is a wrong pose, on
    whose straight path a ring reaches behind the camera, so its reference cannot be
    computed; the run says so (it used to end as ``error``). With both, the estimate is
    right and the run converges."""
    from vs_mujoco.perception import estimation
    from vs_mujoco.pipeline import estimate as stages
    from vs_mujoco.studies.families import family_scene

    scene = load_scene(family_scene("rotation", "circles", 8017, tmp_path))
    assert run_pipeline(scene, strategy="straight").record.status == Status.CONVERGED
    monkeypatch.setattr(estimation, "roll_aligned_start", lambda *a: None)
    monkeypatch.setattr(stages, "prefer_reachable", lambda rep, *a: rep)
    rec = run_pipeline(scene, strategy="straight").record
    assert rec.status == Status.INFEASIBLE_PLAN, rec.message
    assert "cannot be tracked" in rec.message and "behind the camera" in rec.message


def test_the_arm_converges_on_a_large_roll_drawn_to_its_planned_branch(tmp_path,
                                                                        monkeypatch):
    """rotation family, spheres, seed 8017 (a tuning scene): a large roll. Drawn to the time
    law's IK chain (the branch the plan was checked on) the arm converges, and ends nearer to
    the chain's last posture than with the null space drawn to the middle of the joint
    ranges. (Until 90360ec, with the damped null-space projector, that run drifted into a
    singular configuration and timed out; with the exact projector it converges too, so the
    posture is no longer shown necessary on this scene.)"""
    import numpy as np

    from vs_mujoco.servo.reference import Tracker
    from vs_mujoco.studies.families import family_scene

    scene = without_execution_check(
        load_scene(family_scene("rotation", "spheres", 8017, tmp_path)))

    def end_to_posture():
        res = run_pipeline(scene, strategy="planned")
        assert res.record.status == Status.CONVERGED, res.record.message
        assert res.reference is not None and res.reference.postures is not None
        return float(np.linalg.norm(res.loop.record["q"][-1] - res.reference.postures[-1]))

    with_posture = end_to_posture()
    monkeypatch.setattr(Tracker, "posture", lambda self: None)
    assert with_posture < end_to_posture() - 0.2


def _lag_to_planned_branch(res) -> float:
    """The arm's largest distance [rad] over the run from its planned branch: the record's
    joints q (N, 7) against the reference's postures linearly interpolated (np.interp, per
    joint) at the record's reference time tau (N,), the Euclidean norm per frame."""
    rec, ref = res.loop.record, res.reference
    P = np.stack([np.interp(rec["reference_time"], ref.t, ref.postures[:, j])
                  for j in range(7)], axis=1)
    return float(np.max(np.linalg.norm(rec["q"] - P, axis=1)))


def test_the_arm_converges_where_its_planned_branch_moves_fast(tmp_path, monkeypatch):
    """fov family, spheres, seed 8340 (a timeout of the reported seeds 8300-8399, tuning data
    since): the planned branch moves joint 1 by 2.1 rad and joint 7 by 2.7 rad in 5.9 s
    (joint 1's peak rate 1.0 rad/s, checked here from the reference's postures).

    The posture rate (Tracker.posture_rate, fed forward in JointCommand's null space, capped
    at POSTURE_RATE_FRACTION of the joint speed limits) is what keeps the arm on that branch:
    pulled by the posture alone (gain 3/s), a first-order lag of a posture moving at v rad/s
    trails it by about v / 3 rad; fed forward, only the part above the cap lags. Both runs
    converge (with the exact null-space projector the lagging arm still reaches the desired
    view; the timeout of the damped projector's days is gone), so the ablation measures the
    lag itself: the largest distance of the arm's joints from the planned branch at the
    reference's time, 0.07 rad with the rate and 0.29 rad without it. The bound, a lag under
    half of the ablated one, leaves room for 2x either way and fails when the rate does
    nothing (ratio 1)."""
    from vs_mujoco.servo.reference import Tracker
    from vs_mujoco.studies.families import family_scene

    scene = without_execution_check(
        load_scene(family_scene("fov", "spheres", 8340, tmp_path)))
    # under the slow time law the 5.9 s above were measured with: at the arm's own limits
    # the branch moves faster than the posture rate's cap, and both runs lag
    scene = dataclasses.replace(scene, controller=slow_time_law(scene.controller))
    res = run_pipeline(scene, strategy="planned")
    assert res.record.status == Status.CONVERGED, res.record.message
    ref = res.reference
    assert ref is not None and ref.postures is not None and ref.t is not None
    rates = np.abs(np.diff(ref.postures, axis=0) / np.diff(ref.t)[:, None]).max(axis=0)
    assert np.ptp(ref.postures[:, 0]) > 2.0 and rates[0] > 0.9  # the branch moves fast
    with_rate = _lag_to_planned_branch(res)
    monkeypatch.setattr(Tracker, "posture_rate", lambda self: None)
    res = run_pipeline(scene, strategy="planned")
    assert res.record.status == Status.CONVERGED, res.record.message
    without_rate = _lag_to_planned_branch(res)
    assert with_rate < 0.1 and with_rate < 0.5 * without_rate, (with_rate, without_rate)


def test_the_feed_forward_is_the_planned_camera_motion(tmp_path, monkeypatch):
    """rotation family, circles, seed 8328 as built then (a timeout of seeds 8300-8399,
    tuning data since): two rings, whose interaction matrix is ill-conditioned along the
    path. The planned camera twist fed forward converges; the twist solved from ds*/dt
    through the measured L^ (the paper's feed-forward) commanded six times the planned
    speed, drove the arm into a singular configuration and timed out. It still does: the
    ablated run reaches the 30 s time limit with every target in view (smallest FOV margin
    28 px) and the camera Jacobian's smallest singular value down to 0.0003 (below 0.02 from
    2.8 s on). (For a while after 90360ec, with the exact null-space projector, the ablated
    run ended with a ring cut by the image border instead; the test then accepted either.)"""
    from vs_mujoco.servo.reference import Tracker

    scene = load_scene(DATA / "rotation_circles_08328.toml")  # as built then
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.status == Status.CONVERGED, rec.message
    monkeypatch.setattr(Tracker, "planned_twist", lambda self: None)
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.status == Status.TIMEOUT, rec.message
    assert rec.min_margins is not None and rec.min_margins.jacobian_smin < 0.02


def test_the_planner_keeps_the_path_within_the_arms_reach(monkeypatch):
    """occlusion family, spheres, seed 8439 (refused on seeds 8400-8499, tuning data since):
    the optimised detours around the occlusion leave the arm's reach (the wrist point 0.802 m
    from the shoulder at w = 0.23, where no configuration within the limits reaches the pose,
    and so on the four re-planned paths). With the reach in the planning problem the plan
    stays inside it, the arm follows it, and the run converges."""
    from vs_mujoco.planning import scene_planner

    scene = load_scene(DATA / "occlusion_spheres_08439.toml")  # as built then
    res = run_pipeline(scene, strategy="planned")
    assert res.record.status == Status.CONVERGED, res.record.message
    reach = [c for c in res.plan.constraints if c.name == "arm.reach"]
    assert len(reach) == 1 and reach[0].margin_min > 0
    monkeypatch.setattr(scene_planner, "arm_reach", lambda *a: None)
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.status == Status.INFEASIBLE_PLAN
    assert "unreachable by the arm" in " ".join(rec.plan.notes)


def _no_continuation(monkeypatch):
    """Take the chain by continuation away: Kinematics.follow_poses stops at the first pose."""
    from vs_mujoco.sim.robot import Kinematics

    monkeypatch.setattr(Kinematics, "follow_poses",
                        lambda self, T, q0, **kw: (np.asarray(q0)[None], 0, "taken away"))


def test_a_joint_braked_onto_its_margin_at_the_path_end_is_not_a_stall(monkeypatch):
    """fov_spheres_08837 (a tuning scene of seeds 8800-8899): on the arm's joint path by
    continuation the run converges, with joint 7 braked onto its margin at the path's end
    (a check that counted every joint within HELD_RAD of its margin as held refused it);
    the joint command does not hold it there, so the plan is accepted. On the IK chain
    seeded towards the desired view's configuration the loop converges as well."""
    scene = load_scene(DATA / "fov_spheres_08837.toml")
    rec = run_pipeline(scene, strategy="planned").record
    assert rec.status == Status.CONVERGED, rec.message
    assert rec.plan.arm_continuation and rec.plan.arm_end is None
    _no_continuation(monkeypatch)
    rec = run_pipeline(scene, strategy="planned").record
    assert not rec.plan.arm_continuation
    assert rec.status == Status.CONVERGED, rec.message


def _on_the_path(res) -> tuple[float, float]:
    """(the smallest factor the joint command put on the camera's twist, the largest
    distance [m] of the camera from the planned path) over the frames where the path is
    followed (tau before the time law's end, not braking). The distance is to the nearest
    of 1001 poses of the tracked path sampled evenly in w, in the world through the initial
    camera pose (the record's first)."""
    lr, ref, path = res.loop.record, res.reference, res.tracked_path
    on = (lr["reference_time"] < ref.t[-1]) & ~lr["braking"]
    T0 = lr["T_world_camera"][0]
    samples = np.array([(T0 @ path.pose(float(w)))[:3, 3] for w in np.linspace(0, 1, 1001)])
    dist = [np.linalg.norm(samples - p, axis=1).min() for p in lr["T_world_camera"][on][:, :3, 3]]
    return float(lr["command_scale"][on].min()), float(max(dist))


def test_the_arm_on_its_own_branch_keeps_the_camera_on_the_path(monkeypatch):
    """occlusion_spheres_09706 (a tuning scene of seeds 9700-9799), a plan with 7 px between
    two sphere images. On the chain by continuation (the arm's own branch, taken first) the
    joint command keeps the camera's whole twist (factor at least 0.5 on every frame of the
    path) and the camera within 1 cm of the planned path, and the run converges. On the IK
    chain seeded towards the desired view's configuration (the continuation taken away) the
    null space draws the arm along its self-motion, which takes the joints' acceleration
    from the camera's motion: the factor falls below 0.2, the camera strays more than 1.5 cm
    off the path, and the spheres occlude."""
    scene = load_scene(DATA / "occlusion_spheres_09706.toml")
    res = run_pipeline(scene, strategy="planned")
    assert res.record.status == Status.CONVERGED, res.record.message
    assert res.record.plan.arm_continuation
    scale, dist = _on_the_path(res)
    assert scale > 0.5 and dist < 0.01, (scale, dist)
    _no_continuation(monkeypatch)
    res = run_pipeline(scene, strategy="planned")
    assert res.record.status == Status.TARGET_LOST, res.record.message
    assert not res.record.plan.arm_continuation
    scale, dist = _on_the_path(res)
    assert scale < 0.2 and dist > 0.015, (scale, dist)


def test_a_six_joint_arms_other_end_configurations_are_whole_turns_and_other_branches():
    """The UR5's desired view of ur5_two_circles: every candidate places the camera at the
    pose (forward kinematics, 1e-5 m and rad), lies inside the limits and outside the damped
    region, and differs from the desired view's configuration; a whole turn of wrist_3 is
    among them (the description's end_turns), with the other joints unchanged."""
    from conftest import SCENES

    from vs_mujoco.geometry.frames import pose_error
    from vs_mujoco.planning.arm import arm_end_candidates
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.servo.control import SINGULAR_REGION
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views

    scene = load_scene(SCENES / "ur5_two_circles.toml")
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    cands = arm_end_candidates(kin, views, views.T_world_desired)
    assert cands
    for _, q in cands:
        dt, dr = pose_error(kin.camera_pose(q), views.T_world_desired)
        assert dt < 1e-5 and dr < 1e-5
        assert kin.limit_margin(q) >= 0.05 - 1e-9
        assert kin.jacobian_smin(q) >= SINGULAR_REGION
        assert np.linalg.norm(q - views.q_desired) > 0.1
    turned = [q for name, q in cands if "joint 6" in name]
    assert any(abs(abs(q[5] - views.q_desired[5]) - 2 * np.pi) < 1e-6
               and np.allclose(q[:5], views.q_desired[:5], atol=1e-6) for q in turned)
