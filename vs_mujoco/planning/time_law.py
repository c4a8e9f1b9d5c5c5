"""The time-optimal time law w(t) of a planned path, by toppra (time-optimal path
parametrisation by reachability analysis, Pham and Pham 2018).

The path is given on a grid of its abscissa w (0 .. 1) as rates per unit w: the joints' rates
dq/dw (N, 7) [rad] (the controller's damped inverse of the camera Jacobian times the camera
twist per unit w, along the arm's IK chain) and the camera's speed |v|/w [m] and rotation speed
|omega|/w [rad]. toppra finds the fastest wdot(w), at rest at both ends, whose joint velocities
``dq/dw wdot`` and accelerations ``dq/dw wddot + d2q/dw2 wdot^2`` (the curvature term
included), camera speed and rotation speed, and tangential camera accelerations stay within
the given bounds. Between grid points the path acceleration is constant, so the times are
``t_{i+1} - t_i = 2 (w_{i+1} - w_i) / (wdot_i + wdot_{i+1})``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError

__all__ = ["RateLimits", "optimal_wdot", "times_of"]


@dataclass(frozen=True)
class RateLimits:
    """The bounds the time law keeps.

    Attributes:
        joint_velocity: (7,) joint velocity bounds [rad/s] (the fraction kept for the law
            already applied).
        joint_acceleration: (7,) joint acceleration bounds [rad/s^2].
        camera_speed, camera_rotation_speed: [m/s], [rad/s].
        camera_acceleration, camera_angular_acceleration: tangential, [m/s^2], [rad/s^2].
    """

    joint_velocity: np.ndarray
    joint_acceleration: np.ndarray
    camera_speed: float
    camera_rotation_speed: float
    camera_acceleration: float
    camera_angular_acceleration: float

    def velocity_bounds(self) -> np.ndarray:
        """(9,) the velocity bounds of the law's coordinates: joints, camera arc, rotation."""
        return np.concatenate([self.joint_velocity,
                               [self.camera_speed, self.camera_rotation_speed]])

    def acceleration_bounds(self) -> np.ndarray:
        """(9,) the acceleration bounds of the same coordinates."""
        return np.concatenate([self.joint_acceleration,
                               [self.camera_acceleration, self.camera_angular_acceleration]])


class _TabulatedPath:
    """A toppra geometric path from its first derivative tabulated on a grid: positions by
    the trapezoid rule, first derivatives linearly interpolated, second derivatives the
    central differences of the first, interpolated. (Duck-typed to
    ``toppra.interpolator.AbstractGeometricPath``.)"""

    def __init__(self, w: np.ndarray, d1: np.ndarray) -> None:
        self.w = w
        self.d1 = d1
        steps = 0.5 * (d1[1:] + d1[:-1]) * np.diff(w)[:, None]
        self.d0 = np.vstack([np.zeros((1, d1.shape[1])), np.cumsum(steps, axis=0)])
        self.d2 = np.gradient(d1, w, axis=0)

    def __call__(self, s: float | np.ndarray, order: int = 0) -> np.ndarray:
        table = (self.d0, self.d1, self.d2)[order]
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.stack([np.interp(s_arr, self.w, table[:, j]) for j in range(table.shape[1])],
                       axis=1)
        return out[0] if np.ndim(s) == 0 else out

    @property
    def dof(self) -> int:
        return int(self.d1.shape[1])

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self.w[0], self.w[-1]])

    @property
    def waypoints(self) -> None:
        return None


def optimal_wdot(w: np.ndarray, dq_per_w: np.ndarray, v_per_w: np.ndarray,
                 omega_per_w: np.ndarray, limits: RateLimits) -> np.ndarray:
    """The fastest wdot (N,) [1/s] on the grid ``w`` (N,), 0 at both ends, within ``limits``
    (see the module docstring); ``dq_per_w`` (N, 7) [rad], ``v_per_w``, ``omega_per_w`` (N,)
    [m], [rad] the path's rates per unit w.

    Raises:
        InvalidArgumentError: a non-positive bound, or toppra finds no parametrisation.
    """
    import toppra
    import toppra.algorithm
    import toppra.constraint

    vb, ab = limits.velocity_bounds(), limits.acceleration_bounds()
    if not (np.all(vb > 0) and np.all(ab > 0) and np.all(np.isfinite(np.r_[vb, ab]))):
        raise InvalidArgumentError(f"the time law's bounds must be finite and > 0, got "
                                   f"velocity {vb}, acceleration {ab}")
    d1 = np.column_stack([dq_per_w, v_per_w, omega_per_w])
    path = _TabulatedPath(np.asarray(w, dtype=float), d1)
    cons = [toppra.constraint.JointVelocityConstraint(np.column_stack([-vb, vb])),
            toppra.constraint.JointAccelerationConstraint(np.column_stack([-ab, ab]))]
    logging.getLogger("toppra").setLevel(logging.ERROR)
    inst = toppra.algorithm.TOPPRA(cons, path, gridpoints=path.w, solver_wrapper="seidel")
    _, sd, _ = inst.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise InvalidArgumentError("toppra found no time law within the bounds along the path")
    sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
    sd[0] = sd[-1] = 0.0
    return sd


def times_of(w: np.ndarray, wdot: np.ndarray) -> np.ndarray:
    """The times (N,) [s] of the grid ``w`` (N,) under ``wdot`` (N,) [1/s], constant path
    acceleration between grid points (from 0)."""
    tiny = 1e-12
    return np.concatenate([[0.0], np.cumsum(2.0 * np.diff(w)
                                            / np.maximum(wdot[:-1] + wdot[1:], tiny))])
