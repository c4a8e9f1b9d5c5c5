"""Rigid-body transforms and the one place where camera-axis conventions are converted.

Conventions (used everywhere in vs_mujoco):

* ``T_a_b`` is a 4x4 homogeneous transform giving the pose of frame ``b`` in frame ``a``:
  ``p_a = T_a_b @ p_b``. Rotations ``R_a_b`` likewise.
* The *camera frame* is the paper's and OpenCV's: x right, y down, z forward (optical axis).
* MuJoCo cameras look along their -z axis with y up. ``R_MJCAM_CVCAM`` converts: a MuJoCo camera
  frame and the OpenCV frame at the same pose differ by a rotation of pi about x.
* Twists are ``[v, omega]`` (m/s, rad/s) expressed in the frame they move.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["R_MJCAM_CVCAM", "SERIES_ANGLE", "invert_transform", "make_transform",
           "matrix_to_rotvec", "pose_error", "quat_wxyz_from_matrix", "rotvec_to_matrix", "se3_exp",
           "skew", "transform_from_rotvec"]

#: Rotation from MuJoCo camera axes (x right, y up, -z forward) to OpenCV axes (x right,
#: y down, z forward) at the same pose: ``R_mjcam_cvcam`` (its own inverse).
R_MJCAM_CVCAM = np.diag([1.0, -1.0, -1.0])


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix [v]x, shape (3, 3), with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """R = exp([r]x) for a rotation vector r (rad), shape (3,) -> (3, 3) (Pinocchio's
    ``exp3``)."""
    import pinocchio as pin

    return np.asarray(pin.exp3(np.asarray(rotvec, dtype=float).reshape(3)))


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector r (rad) with exp([r]x) = R, |r| <= pi; shape (3, 3) -> (3,) (Pinocchio's
    ``log3``, accurate up to and at pi)."""
    import pinocchio as pin

    return np.asarray(pin.log3(np.asarray(R, dtype=float).reshape(3, 3)))


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from rotation (3, 3) and translation (3,) in metres."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4)."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def transform_from_rotvec(rotvec: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 transform from a rotation vector (rad) and translation (m)."""
    return make_transform(rotvec_to_matrix(rotvec), np.asarray(translation, dtype=float))


#: Below this rotation angle (rad), se3_exp evaluates (t - sin t)/t^3 by its Taylor series
SERIES_ANGLE = 1e-2


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """Exponential map of a twist ``[v, omega]`` (6,) to a 4x4 transform (exact, closed form).

    The result is the displacement of a frame moving with the constant body twist for unit time.
    """
    v = np.asarray(twist[:3], dtype=float)
    w = np.asarray(twist[3:], dtype=float)
    theta = float(np.linalg.norm(w))
    W = skew(w)
    # a = sin(t)/t, b = (1 - cos t)/t^2 in the cancellation-free form 2 sin^2(t/2)/t^2, and
    # c = (t - sin t)/t^3 by its Taylor series below SERIES_ANGLE (truncation < 1e-24)
    t2 = theta * theta
    a = np.sinc(theta / np.pi)
    b = 0.5 * np.sinc(theta / (2.0 * np.pi)) ** 2
    if theta < SERIES_ANGLE:
        c = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2 * t2 * t2 / 362880.0
    else:
        c = (theta - np.sin(theta)) / theta**3
    WW = W @ W
    R = np.eye(3) + a * W + b * WW
    V = np.eye(3) + b * W + c * WW
    return make_transform(R, V @ v)


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Distance between two poses: (translation error in m, rotation angle error in rad)."""
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dR = T_a[:3, :3].T @ T_b[:3, :3]
    # atan2(sin, cos) of the angle: accurate at every angle, and exactly 0 for equal
    # rotations (their dR is exactly symmetric)
    s = 0.5 * float(np.linalg.norm([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0],
                                    dR[1, 0] - dR[0, 1]]))
    angle = float(np.arctan2(s, 0.5 * (float(np.trace(dR)) - 1.0)))
    return dt, angle


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion in MuJoCo's (w, x, y, z) order from a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])
