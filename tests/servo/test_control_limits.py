"""The joint command within the arm's limits: velocity, acceleration, jerk and position
limits, task priority, braking and joint clamping."""

import numpy as np
import pytest

from vs_mujoco.scene.robots import PANDA
from vs_mujoco.servo.control import JointCommand
from vs_mujoco.sim.robot import Kinematics

PANDA_ACCELERATION_LIMITS = np.array(PANDA.acceleration_limits)
PANDA_JERK_LIMITS = np.array(PANDA.jerk_limits)


def _command(kin, **kw):
    return JointCommand(kin.q_lower, kin.q_upper, kin.v_max, PANDA_ACCELERATION_LIMITS,
                        PANDA_JERK_LIMITS, **kw)


def test_limits_scale_the_whole_command(spheres_scene):
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    J = kin.camera_jacobian(q)
    twist = np.array([1.0, -0.5, 0.8, 2.0, 1.0, -1.5])  # far beyond what the arm can do
    cmd = _command(kin, null_gain=0.0)
    raw = cmd.raw(J, twist, q)
    dt = 1 / 30
    prev = np.zeros(7)
    for _ in range(60):
        qd = cmd(J, twist, q, dt)
        assert np.all(np.abs(qd) <= kin.v_max + 1e-12)
        assert np.all(np.abs(qd - prev) <= PANDA_ACCELERATION_LIMITS * dt + 1e-9)
        # same direction as the unlimited command
        assert abs(qd @ raw) >= (1 - 1e-12) * np.linalg.norm(qd) * np.linalg.norm(raw)
        prev = qd
    assert np.abs(qd / kin.v_max).max() == pytest.approx(1.0)  # reaches the velocity limit


def test_the_self_motion_never_slows_the_camera(spheres_scene):
    """Task priority: a posture rate whose null-space part alone would pass the velocity
    limits is scaled down (the limits hold), while the camera's part is commanded whole --
    the camera moves with the commanded twist (J qdot = twist, the DLS damping aside) -- and
    the posture rate is clipped to POSTURE_RATE_FRACTION of the limits."""
    from vs_mujoco.servo.control import POSTURE_RATE_FRACTION

    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    J = kin.camera_jacobian(q)
    n = np.linalg.svd(J)[2][-1]
    twist = np.array([0.05, -0.02, 0.03, 0.1, -0.1, 0.2])
    dt = 1 / 30
    cmd = _command(kin, damping=1e-8)
    cmd.posture = q.copy()
    cmd.reset(cmd.raw(J, twist, q))  # moving already: the acceleration bound allows it
    task = cmd.raw(J, twist, q)
    assert np.abs(task / kin.v_max).max() < 0.5  # the camera's part is well within limits
    # the posture rate: clipped to the fraction, then projected on the self-motion n
    # (8 rad/s along n: beyond the velocity limits, within the speeds from which every
    # joint can still stop at its position margin, so no joint is clamped)
    cmd.posture_rate = 8.0 * n
    cap = POSTURE_RATE_FRACTION * kin.v_max
    np.testing.assert_allclose(cmd.raw(J, twist, q) - task,
                               n * (n @ np.clip(8.0 * n, -cap, cap)), atol=1e-9)
    # ... and with the fraction lifted, a null part beyond the velocity limits
    cmd.posture_rate_fraction = 100.0
    assert np.abs(cmd.raw(J, twist, q) / kin.v_max).max() > 1.0
    qd = cmd(J, twist, q, dt)
    assert np.all(np.abs(qd) <= kin.v_max * (1 + 1e-9))
    np.testing.assert_allclose(J @ qd, twist, atol=1e-6)  # the camera's motion is whole
    assert abs(n @ qd) > 0.1  # and some self-motion is done with what is left
    # the single-factor scaling of before would have slowed the camera
    raw = cmd.raw(J, twist, q)
    assert np.abs(raw / kin.v_max).max() > 1.5


def test_position_limits_are_never_crossed(spheres_scene):
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    cmd = _command(kin, null_gain=0.0)
    q = spheres_scene.initial_q.copy()
    q[3] = kin.q_upper[3] - 0.05
    dt = 1 / 30
    for _ in range(100):
        J = kin.camera_jacobian(q)
        # the twist that the joint-4 motion towards its upper limit produces
        twist = J @ np.eye(7)[3]
        qd = cmd(J, twist, q, dt)
        assert np.all(np.isfinite(qd))
        q = q + qd * dt
        assert np.all(q <= kin.q_upper - cmd.limit_margin + 1e-9)
        assert np.all(q >= kin.q_lower + cmd.limit_margin - 1e-9)


@pytest.mark.parametrize("dt", [0.032, 0.034, 1 / 30])
def test_brake_reaches_rest_within_the_acceleration_and_jerk_limits(spheres_scene, dt):
    """From a fast command, repeated brake() calls reach exactly zero, each change within
    a_max dt and the jerk limit, and every command a positive multiple of the first (the
    camera keeps its direction while it slows)."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    cmd = _command(kin)
    v0 = np.array([1.5, -1.0, 0.8, 1.2, -2.0, 2.4, -2.5])
    cmd.reset(v0)
    seq = [v0]
    for _ in range(200):
        seq.append(cmd.brake(dt))
        if not np.any(seq[-1]):
            break
    seq = np.array(seq)
    assert not np.any(seq[-1]), "did not reach rest"
    acc = np.diff(seq, axis=0) / dt
    assert np.all(np.abs(acc) <= PANDA_ACCELERATION_LIMITS * (1 + 1e-9))
    jerk = np.diff(np.vstack([np.zeros(7), acc]), axis=0) / dt
    assert np.all(np.abs(jerk) <= PANDA_JERK_LIMITS * (1 + 1e-9))
    ratio = seq[:, 0] / v0[0]
    np.testing.assert_allclose(seq, ratio[:, None] * v0, atol=1e-12)
    assert np.all(np.diff(ratio) <= 0)
    # it brakes as hard as allowed: the tightest joint is at its limit on every full step
    full = acc[:-1]
    assert np.all(np.max(np.abs(full) / PANDA_ACCELERATION_LIMITS, axis=1) > 1 - 1e-9)


def test_acceleration_limit_holds_when_the_command_reverses(spheres_scene):
    """A twist that flips sign every frame (noise at a near-singular pose) cannot be met by
    scaling alone; the change per frame must still stay within the acceleration limit."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    cmd = _command(kin, null_gain=0.0)
    q = spheres_scene.initial_q.copy()
    J = kin.camera_jacobian(q)
    dt = 1 / 30
    prev = np.zeros(7)
    for k in range(40):
        twist = (-1) ** k * np.array([0.3, 0.2, -0.2, 1.0, -0.5, 0.8])
        qd = cmd(J, twist, q, dt)
        assert np.all(np.abs(qd - prev) <= PANDA_ACCELERATION_LIMITS * dt + 1e-9)
        assert np.all(np.abs(qd) <= kin.v_max + 1e-12)
        prev = qd


def test_a_joint_at_its_limit_is_held_and_the_others_move_the_camera(spheres_scene):
    """Joint 7 at its margin, a twist that would drive it further: scaling the whole command
    (as before) would stall the camera; with the joint held, the other six give the twist."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    cmd = _command(kin, null_gain=0.0)
    q[6] = kin.q_upper[6] - cmd.limit_margin
    J = kin.camera_jacobian(q)
    twist = 0.05 * J[:, 6] / np.linalg.norm(J[:, 6])  # what joint 7 alone would do
    dt = 1 / 30
    plain = cmd.raw(J, twist, q)
    assert plain[6] > 0  # the plain solution drives joint 7 past its margin
    qd = cmd(J, twist, q, dt)
    assert cmd.last_locked == 6 and qd[6] == 0.0
    assert q[6] + qd[6] * dt <= kin.q_upper[6] - cmd.limit_margin + 1e-12
    # the camera still moves as commanded, scaled only by the rate limits
    np.testing.assert_allclose(J @ qd, cmd.last_scale * twist, atol=1e-3 * np.linalg.norm(twist))
    assert cmd.last_scale > 0.1


def test_two_joints_at_their_limits_are_both_held(spheres_scene):
    """Joints 5 and 7 at their margins and a twist that drives both further (as on large
    rolls, where holding one joint only freezes the arm): both are held, neither passes its
    margin, and the other five still move the camera along the twist."""
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    q = spheres_scene.initial_q.copy()
    cmd = _command(kin, null_gain=0.0)
    q[4] = kin.q_upper[4] - cmd.limit_margin
    q[6] = kin.q_upper[6] - cmd.limit_margin
    J = kin.camera_jacobian(q)
    dt = 1 / 30

    def drives_both(tw):  # both pushed out, and still the other when the worse is held
        plain = cmd.raw(J, tw, q)
        if plain[4] <= 0 or plain[6] <= 0:
            return False
        one = cmd.raw(J, tw, q, np.arange(7) == (4 if plain[4] > plain[6] else 6))
        return max(one[4], one[6]) > 1e-3

    rng = np.random.default_rng(0)
    twist = next(tw for tw in (0.03 * v / np.linalg.norm(v) for v in rng.normal(size=(500, 6)))
                 if drives_both(tw))
    qd = cmd(J, twist, q, dt)
    assert qd[4] == 0.0 and qd[6] == 0.0
    assert np.all(q + qd * dt <= kin.q_upper - cmd.limit_margin + 1e-12)
    moved = J @ qd
    assert cmd.last_scale > 0.05 and np.dot(moved, twist) > 0.9 * np.linalg.norm(moved) * \
        np.linalg.norm(twist)
