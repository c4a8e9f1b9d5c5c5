"""IBVS law and the joint-velocity mapping, against MuJoCo and analytic projection."""

import numpy as np
import pytest

from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec, se3_exp
from vs_mujoco.geometry.targets import (
    interaction_with_planes,
    project_targets,
    stacked_features,
    targets_in_frame,
)
from vs_mujoco.scene.settings import default_layout
from vs_mujoco.servo.control import JointCommand, ibvs_twist
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views


def _command(kin, **kw):
    return JointCommand(kin.q_lower, kin.q_upper, kin.v_max, kin.a_max, kin.j_max, **kw)


def test_joint_velocities_reproduce_the_camera_twist_in_mujoco(spheres_sim):
    """qdot from the Pinocchio Jacobian moves MuJoCo's camera with the commanded twist
    (central differences of the MuJoCo camera pose)."""
    sim, scene = spheres_sim
    kin = Kinematics(scene.camera.T_hand_camera)
    cmd = _command(kin, damping=1e-6)
    rng = np.random.default_rng(0)
    q0 = scene.initial_q.copy()
    try:
        for _ in range(5):
            q = q0 + rng.normal(0, 0.1, 7)
            twist = rng.normal(0, 1, 6) * [0.05, 0.05, 0.05, 0.2, 0.2, 0.2]
            qd = cmd.raw(kin.camera_jacobian(q), twist, q)
            h = 1e-7  # exp(2h twist) has translation V(2h omega) 2h v: keep h |omega| tiny
            sim.set_q(q + h * qd)
            Tp = sim.camera_pose()
            sim.set_q(q - h * qd)
            Tm = sim.camera_pose()
            D = invert_transform(Tm) @ Tp  # displacement over 2h, in the camera frame
            num = np.concatenate([D[:3, 3], matrix_to_rotvec(D[:3, :3])]) / (2 * h)
            np.testing.assert_allclose(num, twist, atol=1e-6 * np.abs(twist).max() + 1e-9)
    finally:
        sim.set_q(q0)


def test_null_space_motion_does_not_move_the_camera(spheres_scene):
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    q[0] = kin.q_upper[0] - 0.1  # far from the middle: a strong null-space pull
    J = kin.camera_jacobian(q)
    qd = _command(kin, damping=1e-8).raw(J, np.zeros(6), q)
    assert np.linalg.norm(qd) > 1e-3  # it moves the joints ...
    assert np.abs(J @ qd).max() < 1e-8  # ... but not the camera


def test_null_space_draws_the_arm_towards_the_posture_without_moving_the_camera(
        spheres_scene):
    """With a posture set, the null-space motion for a still camera reduces the distance to
    the posture (not to the middle of the ranges), and the camera, posed by Pinocchio's
    forward kinematics before and after a small step, does not move."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    # a posture on the arm's self-motion through q: a few small null-space steps away
    posture = q.copy()
    for _ in range(20):
        J = kin.camera_jacobian(posture)
        n = np.linalg.svd(J)[2][-1]
        posture = posture + 0.02 * n
    assert np.linalg.norm(posture - q) > 0.2
    cmd = _command(kin, damping=1e-8)
    cmd.posture = posture
    qd = cmd.raw(kin.camera_jacobian(q), np.zeros(6), q)
    h = 1e-4
    assert np.linalg.norm(posture - (q + h * qd)) < np.linalg.norm(posture - q) - 0.5 * h * \
        np.linalg.norm(qd)
    D = invert_transform(kin.camera_pose(q)) @ kin.camera_pose(q + h * qd)
    Dm = invert_transform(kin.camera_pose(q)) @ kin.camera_pose(q - h * qd)
    D = invert_transform(Dm) @ D  # central: displacement over 2h
    assert np.linalg.norm(D[:3, 3]) / h < 1e-6 and np.linalg.norm(matrix_to_rotvec(D[:3, :3])) \
        / h < 1e-6
    # the pull follows the posture, not the middle of the ranges: mirrored, it reverses
    cmd.posture = 2 * q - posture
    assert np.dot(cmd.raw(kin.camera_jacobian(q), np.zeros(6), q), qd) < 0


def test_posture_rate_feeds_forward_only_the_self_motion(spheres_scene):
    """With the posture at q (no pull) and a still camera, a posture rate along the arm's
    self-motion (the null vector of J, from its SVD) comes out as the joint command itself;
    a rate that would move the camera (J^T of a twist) is removed, and the camera, posed by
    Pinocchio's forward kinematics a small step either way, does not move."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    J = kin.camera_jacobian(q)
    n = np.linalg.svd(J)[2][-1]
    cmd = _command(kin, damping=1e-8)
    cmd.posture = q.copy()
    cmd.posture_rate = 0.3 * n
    np.testing.assert_allclose(cmd.raw(J, np.zeros(6), q), 0.3 * n, atol=1e-9)
    cmd.posture_rate = J.T @ np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1])
    assert np.linalg.norm(cmd.raw(J, np.zeros(6), q)) < 1e-9
    cmd.posture_rate = 0.3 * n + J.T @ np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1])
    qd = cmd.raw(J, np.zeros(6), q)
    h = 1e-4
    D = invert_transform(kin.camera_pose(q - h * qd)) @ kin.camera_pose(q + h * qd)
    assert np.linalg.norm(D[:3, 3]) / h < 1e-6
    assert np.linalg.norm(matrix_to_rotvec(D[:3, :3])) / h < 1e-6


def test_non_finite_twist_is_refused_not_zeroed(spheres_scene):
    """A NaN twist is a fault: it raises, and the command history (what
    the arm was last sent) is unchanged, so the loop can brake from it."""
    from vs_mujoco.exceptions import ControlError

    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q
    cmd = _command(kin)
    J = kin.camera_jacobian(q)
    v1 = cmd(J, np.array([0.02, 0, 0, 0, 0, 0.05]), q, 1 / 30)
    with pytest.raises(ControlError, match="twist"):
        cmd(J, np.full(6, np.nan), q, 1 / 30)
    with pytest.raises(ControlError, match="Jacobian"):
        cmd(np.full((6, 7), np.nan), np.zeros(6), q, 1 / 30)
    np.testing.assert_array_equal(cmd.last_command, v1)


def test_nan_in_the_interaction_matrix_raises_control_error(spheres_scene):
    """Item 9: a NaN in L gives a ControlError naming the matrix, not a LinAlgError."""
    from vs_mujoco.exceptions import ControlError
    from vs_mujoco.servo.control import ibvs_twist

    views = resolve_views(spheres_scene)
    model = targets_in_frame(spheres_scene.targets, views.T_world_initial)
    lay = default_layout(model)
    intr = spheres_scene.camera.intrinsics_estimate
    s, L = stacked_features(project_targets(model, np.eye(4)), lay)
    L = L.copy()
    L[2, 3] = np.nan
    with pytest.raises(ControlError, match="interaction matrix"):
        ibvs_twist(s, s, L, 1.0, lay, intr)


def test_ibvs_step_decreases_the_error_exponentially(spheres_scene):
    """One small step of eq. (56) with the exact L scales the pixel error by (1 - lambda dt)
    to first order (analytic projection before and after the motion)."""
    views = resolve_views(spheres_scene)
    model = targets_in_frame(spheres_scene.targets, views.T_world_initial)
    lay = default_layout(model)
    intr = spheres_scene.camera.intrinsics
    T_des = se3_exp(np.array([0.004, -0.003, 0.002, 0.004, 0.003, -0.002]))
    s_star, _ = stacked_features(project_targets(model, T_des), lay)
    projs = project_targets(model, np.eye(4))
    s, _ = stacked_features(projs, lay)
    L = interaction_with_planes([p.ellipse for p in projs], projs, lay)
    lam, dt = 2.0, 1e-3
    twist, err = ibvs_twist(s, s_star, L, lam, lay, intr)
    s2, _ = stacked_features(project_targets(model, se3_exp(twist * dt)), lay)
    err2 = lay.pixel_error(s2, s_star, intr)
    np.testing.assert_allclose(err2, (1 - lam * dt) * err, atol=0.02 * np.abs(err).max() * lam
                               * dt + 1e-9)
    assert np.abs(err2).max() < np.abs(err).max()


def test_damping_grows_near_a_singularity(spheres_scene):
    """At a singular configuration (found numerically) the DLS command is the damped inverse of
    the documented law, written through the SVD: ``V diag(sigma / (sigma^2 + lambda^2)) U^T``
    with lambda^2 = damping^2 + (1 - (sigma_min / SINGULAR_REGION)^2) MAX_DAMPING^2. Its norm is
    at most |twist| / (2 lambda) = 1.25 rad/s for a 0.1 rad/s twist, where the undamped inverse
    gives more than 100."""
    from scipy.optimize import minimize

    from vs_mujoco.servo.control import MAX_DAMPING, SINGULAR_REGION

    kin = Kinematics(spheres_scene.camera.T_hand_camera)

    def smin(q):
        return np.linalg.svd(kin.camera_jacobian(np.clip(q, kin.q_lower, kin.q_upper)),
                             compute_uv=False)[-1]

    q = np.clip(minimize(smin, spheres_scene.initial_q, method="Nelder-Mead",
                         options={"maxfev": 3000, "xatol": 1e-8, "fatol": 1e-10}).x,
                kin.q_lower, kin.q_upper)
    J = kin.camera_jacobian(q)
    assert np.linalg.svd(J, compute_uv=False)[-1] < 1e-3
    twist = np.zeros(6)
    twist[4] = 0.1
    cmd = _command(kin, null_gain=0.0)
    task, _ = cmd.parts(J, twist, q)
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    lam2 = cmd.damping**2 + (1 - (sv[-1] / SINGULAR_REGION) ** 2) * MAX_DAMPING**2
    expected = Vt.T @ (sv / (sv**2 + lam2) * (U.T @ twist))
    np.testing.assert_allclose(task, expected, rtol=1e-8, atol=1e-12)
    assert np.linalg.norm(task) <= np.linalg.norm(twist) / (2 * np.sqrt(lam2)) * (1 + 1e-9)
    assert np.linalg.norm(np.linalg.pinv(J) @ twist) > 100.0


def test_null_space_climbs_away_from_a_singularity(spheres_scene):
    """At a configuration inside AVOID_REGION, with no camera motion asked and no joint
    centring, the command moves the joints so that the smallest singular value grows, while
    the camera does not move (the exact null space, not the damped inverse's)."""
    from scipy.linalg import null_space
    from scipy.optimize import minimize

    from vs_mujoco.servo.control import AVOID_REGION, AVOID_SPEED, damped_pinv

    kin = Kinematics(spheres_scene.camera.T_hand_camera)

    def smin(q):
        return np.linalg.svd(kin.camera_jacobian(q), compute_uv=False)[-1]

    target = 0.6 * AVOID_REGION
    q = minimize(lambda q: (smin(np.clip(q, kin.q_lower, kin.q_upper)) - target) ** 2,
                 spheres_scene.initial_q, method="Nelder-Mead",
                 options={"maxfev": 2000, "fatol": 1e-12}).x
    q = np.clip(q, kin.q_lower + 0.05, kin.q_upper - 0.05)
    assert smin(q) < AVOID_REGION
    J = kin.camera_jacobian(q)
    still = _command(kin, null_gain=0.0).raw(J, np.zeros(6), q)
    assert np.linalg.norm(still) < 1e-12  # without a Jacobian function: no avoidance
    qd = _command(kin, null_gain=0.0, jacobian=kin.camera_jacobian).raw(J, np.zeros(6), q)

    def logdet(q):
        Jq = kin.camera_jacobian(q)
        return np.linalg.slogdet(Jq @ Jq.T)[1]

    # reference: the gradient by central differences, projected by the damped inverse
    g = np.array([(logdet(q + 1e-5 * e) - logdet(q - 1e-5 * e)) / 2e-5 for e in np.eye(7)])
    Jp, s = damped_pinv(J, 1e-3)
    z = AVOID_SPEED * (1 - s / AVOID_REGION) * g / np.linalg.norm(g)
    N = null_space(J)  # (7, 1), scipy's SVD: the reference projector is N N^T
    np.testing.assert_allclose(qd, N @ (N.T @ z), atol=1e-3 * np.linalg.norm(z))
    assert np.linalg.norm(J @ qd) < 1e-9 * np.linalg.norm(qd)  # the camera does not move
    assert np.linalg.norm(qd) > 1e-3
    # the manipulability grows along the command (central differences, a larger step)
    u = qd / np.linalg.norm(qd)
    assert (logdet(q + 1e-3 * u) - logdet(q - 1e-3 * u)) / 2e-3 > 0
    assert smin(q + 0.05 * u) > smin(q)
    assert np.linalg.norm(J @ qd) < 0.1 * np.linalg.norm(qd)


def test_damped_feedback_is_the_closed_form_and_bounded(spheres_scene):
    """ibvs_twist with damping_px = mu: the twist is -gain V diag(s / (s^2 + mu^2)) U^T e of
    the pixel-weighted L (its SVD, an independent computation), and no unit pixel error
    commands more than gain / (2 mu)."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    v = resolve_views(spheres_scene, kin)
    model = targets_in_frame(spheres_scene.targets, v.T_world_initial)
    lay = default_layout(model)
    intr = spheres_scene.camera.intrinsics
    s, L = stacked_features(project_targets(model, np.eye(4)), lay)
    s_star, _ = stacked_features(project_targets(model, v.T_initial_desired), lay)
    gain, mu = 2.0, 10.0
    twist, err = ibvs_twist(s, s_star, L, gain, lay, intr, damping_px=mu)
    U, sv, Vt = np.linalg.svd(lay.pixel_length_jacobian(s, intr) @ L,
                              full_matrices=False)
    np.testing.assert_allclose(twist, -gain * Vt.T @ ((sv / (sv**2 + mu**2)) * (U.T @ err)),
                               rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(50):  # a unit pixel error in a random direction
        e = rng.normal(size=len(err))
        e /= np.linalg.norm(e)
        t2, _ = ibvs_twist(s, s + np.linalg.solve(lay.pixel_length_jacobian(s, intr), e), L,
                           gain, lay, intr,
                           damping_px=mu)
        assert np.linalg.norm(t2) <= gain / (2 * mu) * (1 + 1e-9)
    plain, _ = ibvs_twist(s, s_star, L, gain, lay, intr)
    np.testing.assert_allclose(plain, -gain * Vt.T @ ((U.T @ err) / sv), rtol=1e-9,
                               atol=1e-12)


def _near_singular(kin, q0, target):
    """A configuration near q0 whose camera Jacobian's smallest singular value is ``target``
    (Nelder-Mead on the squared difference), inside the joint limits."""
    from scipy.optimize import minimize

    def smin(q):
        return np.linalg.svd(kin.camera_jacobian(np.clip(q, kin.q_lower, kin.q_upper)),
                             compute_uv=False)[-1]

    q = minimize(lambda q: (smin(q) - target) ** 2, q0, method="Nelder-Mead",
                 options={"maxfev": 2000, "fatol": 1e-12}).x
    return np.clip(q, kin.q_lower + 0.05, kin.q_upper - 0.05)


def test_the_null_space_projector_is_exact_inside_the_damped_region(spheres_scene):
    """null_projector(J) is scipy's null-space basis N N^T (symmetric, idempotent, rank 1
    for the 7-joint arm), also where the DLS damping is large (smallest singular value half
    of SINGULAR_REGION), and with joint 7's column removed (its null space is then joint 7
    alone). The damped inverse's own
    I - J_dls^+ J is not: it moves the camera along J's weak direction by a fraction
    lambda^2 / (sigma^2 + lambda^2) of the self-motion (the leak that held the arm 1-2 cm off
    the desired view near singular configurations), which this test measures to show the
    difference is real."""
    from scipy.linalg import null_space

    from vs_mujoco.servo.control import (
        MAX_DAMPING,
        SINGULAR_REGION,
        damped_pinv,
        null_projector,
    )

    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = _near_singular(kin, spheres_scene.initial_q, 0.5 * SINGULAR_REGION)
    J = kin.camera_jacobian(q)
    s = np.linalg.svd(J, compute_uv=False)
    assert s[-1] < 0.6 * SINGULAR_REGION
    for Jk in (J, J * (np.arange(7) != 6)):
        P = null_projector(Jk)
        N = null_space(Jk)
        assert N.shape[1] == 1
        np.testing.assert_allclose(P, N @ N.T, atol=1e-10)
        np.testing.assert_allclose(P @ P, P, atol=1e-10)
        np.testing.assert_allclose(P, P.T, atol=1e-12)
        assert np.linalg.norm(Jk @ P) < 1e-10
    np.testing.assert_allclose(null_projector(J * (np.arange(7) != 6)), np.diag([0.0] * 6 + [1.0]),
                               atol=1e-10)
    U, s, Vt = np.linalg.svd(J)
    # the damped inverse through the SVD, with the documented law's lambda^2
    lam2 = 1e-6 + (1 - (s[-1] / SINGULAR_REGION) ** 2) * MAX_DAMPING**2
    Jp = Vt[:6].T @ np.diag(s / (s**2 + lam2)) @ U.T
    np.testing.assert_allclose(damped_pinv(J, 1e-3)[0], Jp, rtol=1e-9, atol=1e-12)
    z = 0.3 * (Vt[5] + Vt[6])  # the weakest direction the camera can move, and self-motion
    leak = np.linalg.norm(J @ (np.eye(7) - Jp @ J) @ z)
    # the leak in closed form: J (I - J^T (J J^T + l^2)^-1 J) z along J's weakest singular
    # pair is sigma l^2 / (sigma^2 + l^2) times z's component 0.3
    assert leak == pytest.approx(0.3 * s[-1] * lam2 / (s[-1] ** 2 + lam2), rel=1e-6)
    assert leak > 0.1 * s[-1]  # the damped projector moves the camera
    cmd = _command(kin, null_gain=0.0)
    cmd.posture_rate = z  # fed forward in the null space, as the posture's rate is
    qt, qn = cmd.parts(J, np.zeros(6), q)
    np.testing.assert_allclose(qn, 0.3 * Vt[6] * np.sign(Vt[6] @ qn), atol=1e-9)
    assert np.linalg.norm(J @ qn) < 1e-10
    # classical IBVS and segments mode keep the damped inverse's projector (JointCommand)
    damped = _command(kin, null_gain=0.0, exact_null_space=False)
    damped.posture_rate = z
    np.testing.assert_allclose(damped.parts(J, np.zeros(6), q)[1], (np.eye(7) - Jp @ J) @ z,
                               atol=1e-12)
