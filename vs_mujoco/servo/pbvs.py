"""Position-based visual servoing (PBVS): the camera driven to a pose, not to features.

The classical law (Chaumette and Hutchinson 2006, the ``s = (c*t_c, theta u)`` form; Corke's
toolbox ``PBVS`` moves the camera the same way): with the desired camera pose ``T_cur_des``
(4, 4) in the current camera frame (OpenCV axes, m), of translation t and rotation theta u,
the camera twist in the current camera frame is::

    v = gain * t,    omega = gain * theta u

scaled by one common factor so that |v| <= ``max_speed`` and |omega| <= ``max_rotation_speed``
(the direction is kept). Under it the camera's origin moves on the straight line to the
desired one (in the world) and its orientation turns about one fixed axis: the pose error in
the desired frame is ``sigma(t) e0``, one factor sigma from 1 to 0 (:func:`pbvs_decay`), an
exponential decay ``exp(-gain t)`` once the limits no longer bind, and a constant-rate
decrease before. Nothing in the law looks at the image: a target may leave it on the way.

:func:`pbvs_reference` turns that motion into a timed :class:`~vs_mujoco.servo.reference.Reference`
(rows of the model's features at the PBVS poses, their times, rates and the law's twists as
feed-forward), which the servo loop tracks like any other.
"""

from __future__ import annotations

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import (
    invert_transform,
    make_transform,
    matrix_to_rotvec,
    rotvec_to_matrix,
)
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.targets import project_targets, stacked_features
from vs_mujoco.servo.reference import Reference

__all__ = ["RESIDUAL", "pbvs_decay", "pbvs_error", "pbvs_poses", "pbvs_reference",
           "pbvs_twist"]

#: the reference ends where the pose error is this fraction of the initial one; the final
#: convergence to the measured desired features is the loop's
RESIDUAL = 0.005


def pbvs_error(T_cur_des: np.ndarray) -> np.ndarray:
    """The PBVS error (6,): [t (m), theta u (rad)] of the desired camera pose in the current
    camera frame ``T_cur_des`` (4, 4)."""
    T = np.asarray(T_cur_des, dtype=float)
    return np.concatenate([T[:3, 3], matrix_to_rotvec(T[:3, :3])])


def pbvs_twist(T_cur_des: np.ndarray, gain: float, max_speed: float = np.inf,
               max_rotation_speed: float = np.inf) -> np.ndarray:
    """The classical PBVS camera twist (6,) [m/s, rad/s] in the current camera frame:
    ``gain`` [1/s] times :func:`pbvs_error`, scaled by one factor into ``max_speed`` [m/s] and
    ``max_rotation_speed`` [rad/s]."""
    twist = gain * pbvs_error(T_cur_des)
    v, w = float(np.linalg.norm(twist[:3])), float(np.linalg.norm(twist[3:]))
    scale = min(1.0, max_speed / v if v > 0 else np.inf,
                max_rotation_speed / w if w > 0 else np.inf)
    return scale * twist


def _cap(e0: np.ndarray, max_speed: float, max_rotation_speed: float) -> float:
    """The largest d(sigma)/dt [1/s] the limits allow for the initial error ``e0`` (6,)."""
    t, r = float(np.linalg.norm(e0[:3])), float(np.linalg.norm(e0[3:]))
    return min(max_speed / t if t > 0 else np.inf, max_rotation_speed / r if r > 0 else np.inf)


def pbvs_decay(t: np.ndarray, gain: float, cap: float) -> np.ndarray:
    """The error's factor sigma(t) (N,) at times ``t`` (N,) [s] under the saturated law:
    d(sigma)/dt = -min(gain sigma, cap), sigma(0) = 1 (``cap`` [1/s]: the limits' bound on the
    rate, :func:`pbvs_twist`'s scaling in terms of sigma)."""
    t = np.asarray(t, dtype=float)
    s1 = min(1.0, cap / gain)  # below s1 the limits no longer bind
    t1 = (1.0 - s1) / cap if s1 < 1.0 else 0.0
    if t1 == 0.0:
        return s1 * np.exp(-gain * t)
    return np.where(t < t1, 1.0 - cap * t, s1 * np.exp(-gain * (t - t1)))


def pbvs_poses(T_start_des: np.ndarray, t: np.ndarray, gain: float,
               max_speed: float = np.inf, max_rotation_speed: float = np.inf) -> np.ndarray:
    """The camera poses (N, 4, 4) in the start camera frame at times ``t`` (N,) [s] under the
    PBVS law from the start to the desired pose ``T_start_des`` (4, 4) (closed form: the
    start's pose error in the desired frame times :func:`pbvs_decay`)."""
    T_des_start = invert_transform(np.asarray(T_start_des, dtype=float))
    e0 = pbvs_error(T_des_start)
    sigma = pbvs_decay(t, gain, _cap(e0, max_speed, max_rotation_speed))
    return np.array([T_start_des @ make_transform(rotvec_to_matrix(s * e0[3:]), s * e0[:3])
                     for s in sigma])


def pbvs_reference(T_start_des: np.ndarray, model: tuple[Target, ...], layout: FeatureLayout,
                   s_desired: np.ndarray, gain: float, max_speed: float,
                   max_rotation_speed: float, rows: int = 101) -> Reference:
    """The timed reference of the PBVS motion to ``T_start_des`` (4, 4; the desired camera pose
    in the start frame F0): ``rows`` poses at times from 0 to where the error is ``RESIDUAL``
    of the initial one, the model's features there (normalised; the last row replaced by the
    measured desired features ``s_desired`` (F,)), their rates [1/s] (central differences;
    zero at the end) and the law's twists (the loop's feed-forward).

    Raises:
        InvalidArgumentError: ``gain`` or a speed limit is not positive, or fewer than 2 rows.
        ProjectionError: a target has no image (it is behind the camera) on the way.
    """
    if not (gain > 0 and max_speed > 0 and max_rotation_speed > 0) or rows < 2:
        raise InvalidArgumentError(f"PBVS needs a positive gain and speed limits and at least "
                                   f"2 rows, got gain={gain}, max_speed={max_speed}, "
                                   f"max_rotation_speed={max_rotation_speed}, rows={rows}")
    e0 = pbvs_error(invert_transform(np.asarray(T_start_des, dtype=float)))
    cap = _cap(e0, max_speed, max_rotation_speed)
    s1 = min(1.0, cap / gain)
    t_end = (1.0 - s1) / cap + np.log(s1 / RESIDUAL) / gain if np.isfinite(cap) else 0.0
    t = np.linspace(0.0, max(t_end, 1e-6), rows)
    poses = pbvs_poses(T_start_des, t, gain, max_speed, max_rotation_speed)
    projs = [project_targets(model, T) for T in poses]
    feats = np.array([stacked_features(p, layout)[0] for p in projs])
    rates = np.gradient(feats, t, axis=0)
    rates[-1] = 0.0
    feats[-1] = s_desired
    twists = np.array([pbvs_twist(invert_transform(T) @ T_start_des, gain, max_speed,
                                  max_rotation_speed) for T in poses])
    twists[-1] = 0.0
    return Reference(feats, projs, 1.0 - pbvs_decay(t, gain, cap), layout, t=t, rates=rates,
                     twists=twists)
