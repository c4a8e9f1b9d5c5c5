"""The PBVS law against independent references: the closed-form motion against the law
integrated in small exact steps, the pose error against the analytic exponential decay, and
the law's twist against finite differences of the closed-form poses."""

import numpy as np
import pytest

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import (
    invert_transform,
    matrix_to_rotvec,
    se3_exp,
    transform_from_rotvec,
)
from vs_mujoco.geometry.primitives import Sphere
from vs_mujoco.servo.pbvs import (
    RESIDUAL,
    pbvs_decay,
    pbvs_error,
    pbvs_poses,
    pbvs_reference,
    pbvs_twist,
)

# the desired camera pose in the start frame: 0.3 m and 1.2 rad away
T_START_DES = transform_from_rotvec(np.array([0.3, -0.8, 0.8]), np.array([0.2, -0.1, 0.2]))


def _integrate(T0: np.ndarray, gain: float, t_end: float, dt: float, vmax: float,
               wmax: float) -> np.ndarray:
    """The law itself, stepped: the camera moves by exp(twist dt) (the exact motion under a
    constant twist), the twist recomputed from the pose each step; the camera pose in the
    start frame at t_end."""
    T = np.eye(4)
    for _ in range(round(t_end / dt)):
        T = T @ se3_exp(dt * pbvs_twist(invert_transform(T) @ T0, gain, vmax, wmax))
    return T


@pytest.mark.parametrize("vmax, wmax", [(np.inf, np.inf), (0.1, 0.5), (0.05, np.inf)])
def test_closed_form_motion_is_the_integrated_law(vmax, wmax):
    gain, dt = 2.0, 1e-4
    for t in (0.3, 1.0, 2.5):
        T_num = _integrate(T_START_DES, gain, t, dt, vmax, wmax)
        T_cf = pbvs_poses(T_START_DES, np.array([t]), gain, vmax, wmax)[0]
        assert np.allclose(T_num[:3, 3], T_cf[:3, 3], atol=5e-5)
        assert np.allclose(T_num[:3, :3], T_cf[:3, :3], atol=5e-5)


def test_unsaturated_pose_error_decays_exponentially():
    gain = 1.5
    e0 = pbvs_error(invert_transform(T_START_DES))  # the start in the desired frame
    t = np.linspace(0.0, 3.0, 7)
    for ti, T in zip(t, pbvs_poses(T_START_DES, t, gain), strict=True):
        T_des_cam = invert_transform(T_START_DES) @ T
        assert np.allclose(T_des_cam[:3, 3], np.exp(-gain * ti) * e0[:3], atol=1e-12)
        assert np.allclose(matrix_to_rotvec(T_des_cam[:3, :3]), np.exp(-gain * ti) * e0[3:],
                           atol=1e-9)


def test_saturated_decay_is_linear_then_exponential():
    gain, cap = 2.0, 0.5  # the limits bind until sigma = cap / gain = 0.25, at t1 = 1.5 s
    sigma = pbvs_decay(np.array([0.0, 0.5, 1.5, 2.0]), gain, cap)
    assert np.allclose(sigma, [1.0, 0.75, 0.25, 0.25 * np.exp(-1.0)])


def test_twist_is_the_finite_difference_of_the_closed_form():
    gain, vmax, wmax, h = 2.0, 0.1, 0.5, 1e-6
    for t in (0.2, 1.0, 4.0):
        Ta, T, Tb = pbvs_poses(T_START_DES, np.array([t - h, t, t + h]), gain, vmax, wmax)
        R = T[:3, :3]
        v = R.T @ (Tb[:3, 3] - Ta[:3, 3]) / (2 * h)
        w = matrix_to_rotvec(Ta[:3, :3].T @ Tb[:3, :3]) / (2 * h)
        twist = pbvs_twist(invert_transform(T) @ T_START_DES, gain, vmax, wmax)
        assert np.allclose(twist, np.concatenate([v, w]), atol=1e-6)


def test_twist_is_scaled_by_one_factor_into_the_limits():
    T = T_START_DES
    raw = pbvs_twist(T, 3.0)
    capped = pbvs_twist(T, 3.0, 0.1, 0.5)
    assert np.linalg.norm(capped[:3]) <= 0.1 + 1e-12 and np.linalg.norm(capped[3:]) <= 0.5 + 1e-12
    assert np.isclose(max(np.linalg.norm(capped[:3]) / 0.1, np.linalg.norm(capped[3:]) / 0.5),
                      1.0)
    assert np.allclose(np.cross(raw[:3], capped[:3]), 0.0, atol=1e-12)
    assert np.allclose(capped / np.linalg.norm(capped), raw / np.linalg.norm(raw))
    assert np.allclose(pbvs_twist(np.eye(4), 3.0, 0.1, 0.5), 0.0)


def _model():
    spheres = (Sphere("a", np.array([0.05, 0.0, 0.6]), 0.03, (1.0, 0.0, 0.0)),
               Sphere("b", np.array([-0.05, 0.02, 0.55]), 0.025, (0.0, 1.0, 0.0)))
    return spheres, FeatureLayout.build(["a", "b"], ["sphere", "sphere"])


def test_reference_rows_follow_the_motion_and_end_at_the_desired_view():
    model, layout = _model()
    T_end = transform_from_rotvec(np.array([0.0, 0.0, 0.4]), np.array([0.03, 0.0, 0.05]))
    s_des = np.arange(layout.size, dtype=float) * 1e-3
    ref = pbvs_reference(T_end, model, layout, s_des, 2.0, 0.1, 0.5, rows=41)
    assert ref.t is not None and ref.twists is not None and ref.rates is not None
    assert np.all(np.diff(ref.t) > 0) and ref.w[0] == 0.0 and np.isclose(ref.w[-1], 1 - RESIDUAL)
    assert np.array_equal(ref.features[-1], s_des) and not np.any(ref.twists[-1])
    poses = pbvs_poses(T_end, ref.t, 2.0, 0.1, 0.5)
    assert np.allclose(ref.twists[0], pbvs_twist(T_end, 2.0, 0.1, 0.5))
    # the rows' error (its distance and angle) has fallen to RESIDUAL of the start's at the
    # last row
    e_last, e0 = pbvs_error(invert_transform(poses[-1]) @ T_end), pbvs_error(T_end)
    for part in (slice(0, 3), slice(3, 6)):
        assert np.isclose(np.linalg.norm(e_last[part]), RESIDUAL * np.linalg.norm(e0[part]))


def test_reference_refuses_bad_settings():
    model, layout = _model()
    with pytest.raises(InvalidArgumentError, match="positive gain"):
        pbvs_reference(np.eye(4), model, layout, np.zeros(layout.size), 0.0, 0.1, 0.5)
