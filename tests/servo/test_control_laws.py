"""The control laws of :mod:`vs_mujoco.servo.control` against independent values.

* the feed-forward twist of :func:`ibvs_twist` against the twist that moves the desired view
  (its feature rate by central differences of the analytic projection);
* :func:`damped_pinv` against the damped inverse built from a chosen SVD;
* the null-space part of :meth:`JointCommand.parts` against the documented gradient step
  projected on the null space of J computed by scipy (``scipy.linalg.null_space``), and the
  climb away from a singularity against a central-difference gradient of log det(J J^T);
* the errors :meth:`JointCommand.parts` raises name the non-finite input.
"""

import numpy as np
import pytest
from scipy.linalg import null_space

from vs_mujoco.exceptions import ControlError
from vs_mujoco.geometry.frames import se3_exp
from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
from vs_mujoco.scene.settings import default_layout
from vs_mujoco.servo.control import (
    AVOID_REGION,
    AVOID_SPEED,
    MAX_DAMPING,
    SINGULAR_REGION,
    JointCommand,
    damped_pinv,
    ibvs_twist,
)
from vs_mujoco.sim.views import resolve_views

RNG_LIMITS = (np.array([-2.9, -1.8, -2.9, -3.1, -2.9, -0.1, -2.9]),
              np.array([2.9, 1.8, 2.9, -0.1, 2.9, 3.8, 2.9]))


@pytest.fixture(scope="module")
def desired_view(spheres_scene):
    """(model, layout, intrinsics, s* (F,), L (F, 6)) of the three spheres' initial view."""
    views = resolve_views(spheres_scene)
    model = targets_in_frame(spheres_scene.targets, views.T_world_initial)
    lay = default_layout(model)
    s, L = stacked_features(project_targets(model, np.eye(4)), lay)
    return model, lay, spheres_scene.camera.intrinsics, s, L


def _rate_of_moving_view(model, lay, x0, h=1e-5):
    """ds*/dt (F,) of the view from a camera moving with body twist x0: central
    differences of the analytic projection."""
    s_p, _ = stacked_features(project_targets(model, se3_exp(h * x0)), lay)
    s_m, _ = stacked_features(project_targets(model, se3_exp(-h * x0)), lay)
    return (s_p - s_m) / (2 * h)


def test_the_feed_forward_twist_is_the_desired_views_own_motion(desired_view):
    model, lay, intr, s, L = desired_view
    x0 = np.array([0.03, -0.02, 0.01, 0.05, -0.04, 0.08])
    rate = _rate_of_moving_view(model, lay, x0)
    twist, err = ibvs_twist(s, s, L, 2.0, lay, intr, s_star_rate=rate)
    np.testing.assert_allclose(err, 0.0, atol=1e-9)
    np.testing.assert_allclose(twist, x0, rtol=1e-5, atol=1e-7)
    for ff in (0.4, 1.7):
        t_ff, _ = ibvs_twist(s, s, L, 2.0, lay, intr, s_star_rate=rate, feed_forward=ff)
        np.testing.assert_allclose(t_ff, ff * x0, rtol=1e-5, atol=1e-7)
    for kw in ({"s_star_rate": rate, "feed_forward": 0.0}, {"s_star_rate": None},
               {"s_star_rate": np.zeros_like(rate)}):
        t0, _ = ibvs_twist(s, s, L, 2.0, lay, intr, **kw)
        np.testing.assert_array_equal(t0, np.zeros(6))


def test_the_feed_forward_adds_to_the_feedback(desired_view):
    model, lay, intr, s, L = desired_view
    x0 = np.array([-0.02, 0.01, 0.03, -0.06, 0.02, 0.04])
    rate = _rate_of_moving_view(model, lay, x0)
    s_star, _ = stacked_features(project_targets(model, se3_exp(1e-4 * x0)), lay)
    feedback, _ = ibvs_twist(s, s_star, L, 1.5, lay, intr)
    assert np.linalg.norm(feedback) > 1e-4 * np.linalg.norm(x0)
    both, _ = ibvs_twist(s, s_star, L, 1.5, lay, intr, s_star_rate=rate, feed_forward=0.6)
    np.testing.assert_allclose(both - feedback, 0.6 * x0, rtol=1e-5, atol=1e-7)


def _jacobian_with_singular_values(sv, seed=0):
    """J (6, 7) = U diag(sv) V1^T with random orthonormal U (6, 6) and V (7, 7)."""
    rng = np.random.default_rng(seed)
    U = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    V = np.linalg.qr(rng.normal(size=(7, 7)))[0]
    return U @ np.diag(sv) @ V[:, :6].T, U, V


@pytest.mark.parametrize("smin", [0.3, SINGULAR_REGION * 1.01, 0.03, 0.01, 0.0])
@pytest.mark.parametrize("damping", [1e-3, 0.05])
def test_damped_pinv_is_the_damped_inverse_of_the_svd(smin, damping):
    sv = np.array([1.2, 0.9, 0.7, 0.5, 0.4, smin])
    J, U, V = _jacobian_with_singular_values(sv)
    lam2 = damping**2 + (max(0.0, 1.0 - (smin / SINGULAR_REGION) ** 2) * MAX_DAMPING**2
                         if smin < SINGULAR_REGION else 0.0)
    expected = V[:, :6] @ np.diag(sv / (sv**2 + lam2)) @ U.T
    Jp, s = damped_pinv(J, damping)
    np.testing.assert_allclose(s, smin, atol=1e-12)
    np.testing.assert_allclose(Jp, expected, atol=1e-9)


def _command(**kw):
    return JointCommand(q_lower=RNG_LIMITS[0], q_upper=RNG_LIMITS[1], v_max=np.full(7, 2.0),
                        a_max=np.full(7, 10.0), j_max=np.full(7, 1e3), **kw)


def _pull(q, goal, gain):
    """The documented step: -gain grad sum(((q - goal) / range)^2) / 2 times mean(range^2)."""
    rng = RNG_LIMITS[1] - RNG_LIMITS[0]
    return -gain * (q - goal) / rng**2 * np.mean(rng**2)


def test_without_a_posture_the_self_motion_pulls_to_the_middle_of_the_ranges():
    J, _, _ = _jacobian_with_singular_values(np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.5]), 1)
    n = null_space(J)
    q = np.array([0.5, -0.4, 1.0, -2.5, 0.3, 2.0, -1.0])
    cmd = _command(null_gain=0.7)
    qt, qn = cmd.parts(J, np.zeros(6), q)
    np.testing.assert_allclose(qt, 0.0, atol=1e-15)
    mid = 0.5 * (RNG_LIMITS[0] + RNG_LIMITS[1])
    np.testing.assert_allclose(qn, n @ n.T @ _pull(q, mid, 0.7), atol=1e-10)


def test_with_a_posture_the_self_motion_pulls_to_it_and_feeds_its_rate_forward():
    J, _, _ = _jacobian_with_singular_values(np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.5]), 2)
    n = null_space(J)
    q = np.array([0.1, 0.2, -0.3, -1.5, 0.3, 1.0, 0.4])
    posture = q + np.array([0.2, -0.1, 0.3, 0.05, -0.2, 0.1, 0.15])
    rate = np.array([0.1, -0.9, 0.3, 2.0, -0.05, 0.6, -0.2])  # some above 0.25 v_max
    cmd = _command(null_gain=0.7, posture_gain=2.5, posture=posture, posture_rate=rate,
                   posture_rate_fraction=0.2)
    _, qn = cmd.parts(J, np.zeros(6), q)
    z = _pull(q, posture, 2.5) + np.clip(rate, -0.4, 0.4)
    np.testing.assert_allclose(qn, n @ n.T @ z, atol=1e-10)


def test_a_locked_joint_takes_no_part_in_either_motion():
    J, _, _ = _jacobian_with_singular_values(np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.5]), 3)
    q = np.array([0.5, -0.4, 1.0, -2.5, 0.3, 2.0, -1.0])
    twist = np.array([0.02, -0.01, 0.03, 0.1, 0.0, -0.05])
    locked = np.zeros(7, dtype=bool)
    locked[3] = True
    qt, qn = _command().parts(J, twist, q, locked)
    # the six other joints make the twist alone: no self-motion is left
    np.testing.assert_allclose(qn, 0.0, atol=1e-12)
    assert qt[3] == 0.0
    np.testing.assert_allclose(J @ qt, twist, atol=1e-5)


def _near_singular_jacobian(scale):
    """J(q): a fixed J0 with smallest singular value 0.03 plus ``scale`` times a smooth
    function of q."""
    J0, _, _ = _jacobian_with_singular_values(np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.03]), 4)
    B = np.random.default_rng(5).normal(size=(6, 7, 7))

    def jac(q):
        return J0 + scale * np.tensordot(B, np.sin(q), axes=1)

    return jac


@pytest.mark.parametrize("scale", [1e-2, 1e-5])
def test_near_a_singularity_the_self_motion_climbs_the_manipulability(scale):
    """The climb adds AVOID_SPEED (1 - smin / AVOID_REGION) along the unit gradient of
    log det(J J^T) (central differences here), before the null-space projection; with
    ``scale`` 1e-5 the gradient's norm is below 1, and the climb is still its unit vector."""
    jac = _near_singular_jacobian(scale)
    q = np.array([0.2, -0.3, 0.4, -1.2, 0.1, 1.5, 0.3])
    J = jac(q)
    smin = np.linalg.svd(J, compute_uv=False)[-1]
    assert smin < AVOID_REGION

    def logdet(x):
        Jx = jac(x)
        return np.linalg.slogdet(Jx @ Jx.T)[1]

    g = np.array([(logdet(q + 1e-6 * e) - logdet(q - 1e-6 * e)) / 2e-6 for e in np.eye(7)])
    if scale < 1e-3:
        assert np.linalg.norm(g) < 1.0
    n = null_space(J)
    cmd = _command(null_gain=0.5, jacobian=jac)
    _, qn = cmd.parts(J, np.zeros(6), q)
    mid = 0.5 * (RNG_LIMITS[0] + RNG_LIMITS[1])
    z = _pull(q, mid, 0.5) + AVOID_SPEED * (1 - smin / AVOID_REGION) * g / np.linalg.norm(g)
    np.testing.assert_allclose(qn, n @ n.T @ z, atol=1e-4 * np.linalg.norm(z))
    # without the Jacobian function: the pull alone
    _, qn0 = _command(null_gain=0.5).parts(J, np.zeros(6), q)
    np.testing.assert_allclose(qn0, n @ n.T @ _pull(q, mid, 0.5), atol=1e-10)


@pytest.mark.parametrize("which,name", [(0, "Jacobian"), (1, "camera twist"),
                                        (2, "joint state")])
def test_a_non_finite_input_is_named(which, name):
    J, _, _ = _jacobian_with_singular_values(np.array([1.0, 0.9, 0.8, 0.7, 0.6, 0.5]))
    args = [J.copy(), np.zeros(6), np.zeros(7)]
    args[which].flat[1] = np.inf
    with pytest.raises(ControlError, match=f"non-finite {name};"):
        _command().parts(*args)


def test_reset_sets_the_previous_command():
    cmd = _command()
    cmd.reset([0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(cmd.last_command, [0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 1.0])
    cmd.reset()
    assert cmd.last_command.shape == (7,) and not np.any(cmd.last_command)
