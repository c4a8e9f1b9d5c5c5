"""The joint command on a 6-joint arm (the UR5: no self-motion): the twist mapped through the
square Jacobian, no null-space term away from singular configurations, and the limits,
braking and joint clamping as on the 7-joint Panda."""

import numpy as np
import pytest
from brute_force import central_difference

from vs_mujoco.geometry.frames import matrix_to_rotvec
from vs_mujoco.scene.robots import UR5
from vs_mujoco.servo.control import JointCommand, damped_pinv, null_projector
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.studies.random_scenes import default_kinematics

Q0 = np.array(UR5.initial_q)


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return default_kinematics(UR5)


def _command(kin, **kw):
    return JointCommand(kin.q_lower, kin.q_upper, kin.v_max, kin.a_max, kin.j_max, **kw)


def test_the_twist_is_met_exactly_and_nothing_else_moves(kin):
    """Away from singular configurations the null-space projector is zero, the posture's pull
    and rate add nothing, and J qdot is the twist (DLS damping 1e-8); the joint velocities
    move the camera by the twist (central differences of the forward kinematics)."""
    J = kin.camera_jacobian(Q0)
    assert J.shape == (6, 6) and kin.jacobian_smin(Q0) > 0.1
    np.testing.assert_allclose(null_projector(J), np.zeros((6, 6)), atol=1e-12)
    twist = np.array([0.03, -0.02, 0.01, 0.1, 0.05, -0.08])
    cmd = _command(kin, damping=1e-8)
    qd = cmd.raw(J, twist, Q0)
    np.testing.assert_allclose(qd, np.linalg.solve(J, twist), atol=1e-9)
    cmd.posture = Q0 + 0.5
    cmd.posture_rate = np.full(6, 0.3)
    task, null = cmd.parts(J, twist, Q0)
    np.testing.assert_allclose(null, 0.0, atol=1e-12)
    np.testing.assert_allclose(task, qd, atol=1e-12)
    T0 = kin.camera_pose(Q0)

    def offset(s):  # the camera's displacement after s seconds at qd, in its frame
        T = kin.camera_pose(Q0 + s[0] * qd)
        return np.r_[T0[:3, :3].T @ (T[:3, 3] - T0[:3, 3]),
                     matrix_to_rotvec(T0[:3, :3].T @ T[:3, :3])]

    np.testing.assert_allclose(central_difference(offset, np.zeros(1), 1e-6)[:, 0], twist,
                               atol=1e-7)


def test_at_a_singular_configuration_the_command_stays_finite_and_bounded(kin):
    """The elbow straight (elbow_joint = 0): J loses rank, the projector has one direction
    (the motion that moves the camera by nothing), and the damped inverse stays bounded by
    1 / (2 lambda) whatever the twist."""
    q = Q0.copy()
    q[2] = 0.0
    J = kin.camera_jacobian(q)
    sv = np.linalg.svd(J, compute_uv=False)
    assert sv[-1] < 1e-9
    N = null_projector(J)
    assert np.linalg.matrix_rank(N, tol=1e-6) == 1
    np.testing.assert_allclose(J @ N, 0.0, atol=1e-9)
    Jp, smin = damped_pinv(J, 1e-3)
    lam = np.sqrt(1e-3**2 + 0.04**2)  # MAX_DAMPING at sigma = 0
    assert smin < 1e-9 and np.linalg.norm(Jp, 2) <= 1.0 / (2 * lam) * (1 + 1e-6)
    qd = _command(kin)(J, np.array([0.5, 0.5, 0.5, 1.0, 1.0, 1.0]), q, 1 / 30)
    assert np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= kin.v_max + 1e-12)


def test_limits_hold_and_brake_reaches_rest(kin):
    """A twist far beyond the arm: every command within the velocity and acceleration
    limits; then brake() to rest within the acceleration and jerk limits, keeping the
    direction."""
    J = kin.camera_jacobian(Q0)
    cmd = _command(kin)
    dt, prev = 1 / 30, np.zeros(6)
    for _ in range(30):
        qd = cmd(J, np.array([1.0, -0.5, 0.8, 2.0, 1.0, -1.5]), Q0, dt)
        assert np.all(np.abs(qd) <= kin.v_max + 1e-12)
        assert np.all(np.abs(qd - prev) <= kin.a_max * dt + 1e-9)
        prev = qd
    seq = [prev]
    for _ in range(200):
        seq.append(cmd.brake(dt))
        if not np.any(seq[-1]):
            break
    seq = np.array(seq)
    assert not np.any(seq[-1])
    acc = np.diff(seq, axis=0) / dt
    assert np.all(np.abs(acc) <= kin.a_max * (1 + 1e-9))
    ratio = seq[:, 0] / seq[0, 0]
    np.testing.assert_allclose(seq, ratio[:, None] * seq[0], atol=1e-12)


def test_a_joint_at_its_margin_is_held(kin):
    """wrist_3 at its upper margin and a twist that drives it further: it is held (its
    velocity zero) and never passes its margin after the step."""
    q = Q0.copy()
    cmd = _command(kin)
    q[5] = kin.q_upper[5] - cmd.limit_margin
    J = kin.camera_jacobian(q)
    twist = 0.05 * J[:, 5] / np.linalg.norm(J[:, 5])
    assert cmd.raw(J, twist, q)[5] > 0
    qd = cmd(J, twist, q, 1 / 30)
    assert cmd.last_locked == 5 and qd[5] == 0.0
    assert q[5] + qd[5] / 30 <= kin.q_upper[5] - cmd.limit_margin + 1e-12


def test_a_command_of_the_wrong_length_is_refused_by_the_simulation():
    """The UR5's simulation takes 6 joint velocities; 7 are refused, nothing is sent."""
    from conftest import SCENES

    from vs_mujoco.exceptions import ControlError
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.simulation import Simulation

    with Simulation(load_scene(SCENES / "ur5_two_circles.toml")) as sim:
        with pytest.raises(ControlError, match="6 finite numbers"):
            sim.step(np.zeros(7), 0.01)
        assert not np.any(sim.data.ctrl)
