"""The planned path in time: a time law w(t) and the time-parametrised reference s*(t), ds*/dt
that the trajectory tracker follows (``controller.tracking = "trajectory"``).

The time law (``controller.time_law``) is the fastest w(t) along the path whose camera speed,
rotation speed and acceleration stay within ``[controller]``'s camera limits (by default the
Panda's own Cartesian limits: a scene sets lower ones to go slower), and whose joint velocities
and accelerations, from the arm's Jacobian along the path (IK at sampled path points,
``qdot = J^+ xi wdot``), stay within the given fractions of the arm's limits (the rest is kept
for the feedback term). It starts and ends at rest. ``optimal`` (default): toppra's
time-optimal parametrisation (:mod:`vs_mujoco.planning.time_law`), the joint accelerations
with their curvature term ``q'' wdot^2``; ``pass``: a forward-backward pass over the grid of
w that leaves the curvature term out.

The reference's features are the model's at the planned poses and ds*/dt their central
difference in time; its last row is the measured desired view itself, which the loop then
converges to as in segments mode. (The offset between the planned end and the measured view
is not blended into the whole path, ``s + w (s_desired - s(1))``: that takes the camera
farther off the planned line, for no faster convergence.)
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, UnreachablePoseError
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import matrix_to_rotvec
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.targets import project_targets, stacked_features
from vs_mujoco.planning.time_law import RateLimits, optimal_wdot, times_of
from vs_mujoco.scene.settings import ControllerConfig
from vs_mujoco.servo.control import SINGULAR_REGION, JointCommand, damped_pinv
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.robot import Kinematics

__all__ = ["TimeLaw", "camera_rates", "time_law", "timed_reference"]

#: grid of the time law and of the reference (samples of w)
GRID = 400
#: IK points along the path for the joint-rate bounds
IK_POINTS = 25


@dataclass(frozen=True)
class TimeLaw:
    """w(t) on a grid.

    Attributes:
        w: (N,) path abscissae, 0 .. 1.
        t: (N,) times [s], 0 .. duration.
        wdot: (N,) dw/dt [1/s] (0 at both ends).
        v_per_w, omega_per_w: (N,) camera speed [m] and rotation speed [rad] per unit w.
        ik_w, ik_q: (P,) path abscissae and (P, 7) joint angles [rad] of the IK chain along the
            path (from the arm's start, :func:`_joint_rates`): the branch of the arm's
            self-motion the plan was checked on, which the joint command's null space follows
            (:meth:`posture`); None where no chain was computed.
        continuation: the chain is the arm's joint path by continuation from its start
            (asked for and found), not the one seeded towards an end configuration.
    """

    w: np.ndarray
    t: np.ndarray
    wdot: np.ndarray
    v_per_w: np.ndarray
    omega_per_w: np.ndarray
    ik_w: np.ndarray | None = None
    ik_q: np.ndarray | None = None
    continuation: bool = False

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def posture(self, w: np.ndarray) -> np.ndarray | None:
        """The IK chain's joint angles (len(w), 7) [rad] at path abscissae w, linearly
        interpolated between its points (None without a chain)."""
        if self.ik_w is None or self.ik_q is None:
            return None
        w = np.atleast_1d(np.asarray(w, dtype=float))
        return np.stack([np.interp(w, self.ik_w, self.ik_q[:, j])
                         for j in range(self.ik_q.shape[1])], axis=1)


def camera_rates(poses: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per unit w, the camera twist (N, 6) in the camera frame, by central differences."""
    n = len(w)
    xi = np.zeros((n, 6))
    for i in range(n):
        a, b = max(i - 1, 0), min(i + 1, n - 1)
        Ta, Tb = poses[a], poses[b]
        R = poses[i][:3, :3]
        dw = w[b] - w[a]
        xi[i, :3] = R.T @ (Tb[:3, 3] - Ta[:3, 3]) / dw
        xi[i, 3:] = R.T @ (Ta[:3, :3] @ matrix_to_rotvec(Ta[:3, :3].T @ Tb[:3, :3])) / dw
    return xi


def _joint_rates(poses: np.ndarray, w: np.ndarray, xi: np.ndarray, kin: Kinematics,
                 T_world_f0: np.ndarray, q0: np.ndarray, damping: float = 1e-3,
                 q_hint: np.ndarray | None = None, continuation: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, np.ndarray]:
    """|dq/dw| (N, 7) along the path: IK at IK_POINTS points (a chain from q0), the
    controller's damped inverse of J times xi there (:func:`vs_mujoco.servo.control.damped_pinv`:
    near a singularity the joint rates stay bounded, as the commands will), taken to the grid
    as the larger of the two IK points around each sample. Also the chain itself: its path
    abscissae (P,) and joint angles (P, 7). With ``q_hint`` (the desired view's
    configuration) each point takes the first solution away from singularities over the
    seeds of :meth:`Kinematics.branch_seeds` (the interpolation from q0 to q_hint at w, the
    previous solution, ...), as the plan's IK check does; without it, the previous solution
    alone. With ``continuation`` the chain is the arm's joint path by continuation along
    every pose of the grid (:meth:`Kinematics.follow_poses`, inside the controller's margin,
    no jump to another branch), where it reaches the path's end; else as without. Then
    whether the chain is the continuation, and the signed dq/dw (N, 7) linearly interpolated
    between the IK points."""
    idx = np.unique(np.linspace(0, len(w) - 1, IK_POINTS).round().astype(int))
    chain: np.ndarray | None = None
    if continuation:
        dense, stop, _ = kin.follow_poses(T_world_f0 @ poses[1:], q0,
                                          limit_margin=JointCommand.limit_margin)
        if stop is None:  # dense[i]: the arm at poses[i]
            chain = dense[idx]
    by_continuation = chain is not None
    if chain is None:
        q = np.asarray(q0, dtype=float)
        seeded = []
        for i in idx:
            # an unreachable point keeps the last configuration: the plan's IK check covers
            # reachability, this only sizes the joint rates
            seeds = (q,) if q_hint is None else kin.branch_seeds(q, float(w[i]), q0, q_hint)
            with contextlib.suppress(UnreachablePoseError):
                q = kin.solve_ik_branch(T_world_f0 @ poses[i], seeds, limit_margin=0.0,
                                        smin_min=0.5 * SINGULAR_REGION)[0]
            seeded.append(q)
        chain = np.array(seeded)
    signed = np.array([damped_pinv(kin.camera_jacobian(q), damping)[0] @ xi[i]
                       for q, i in zip(chain, idx, strict=True)])
    rates = np.abs(signed)
    # conservative between the IK points (above the linear interpolation there)
    k = np.clip(np.searchsorted(w[idx], w), 1, len(idx) - 1)
    interp = np.stack([np.interp(w, w[idx], signed[:, j]) for j in range(signed.shape[1])],
                      axis=1)
    return np.maximum(rates[k - 1], rates[k]), w[idx].copy(), chain, by_continuation, interp


def time_law(path: PolynomialPath, cfg: ControllerConfig, kin: Kinematics,
             T_world_f0: np.ndarray, q0: np.ndarray, n: int = GRID,
             q_hint: np.ndarray | None = None, continuation: bool = False) -> TimeLaw:
    """The fastest w(t) within the camera and joint limits of ``cfg`` (see the module
    docstring). ``T_world_f0``: the initial camera pose (the path's frame F0) in the world;
    ``q0``: the arm there; ``q_hint``: the arm at the desired view (an IK seed where the
    chain from q0 meets a singular configuration); ``continuation``: the IK chain by
    continuation from q0 (see :func:`_joint_rates`; ``TimeLaw.continuation`` says whether it
    reached the path's end, else the chain is the seeded one).

    Raises:
        InvalidArgumentError: a non-positive limit.
    """
    lims = (cfg.max_camera_speed, cfg.max_camera_rotation_speed, cfg.max_camera_acceleration,
            cfg.max_camera_angular_acceleration, cfg.joint_velocity_fraction,
            cfg.joint_acceleration_fraction)
    if min(lims) <= 0:
        raise InvalidArgumentError(f"the time law's limits must be > 0, got {lims}")
    w = np.linspace(0.0, 1.0, n)
    poses = path.poses(w)
    xi = camera_rates(poses, w)
    v = np.linalg.norm(xi[:, :3], axis=1)
    om = np.linalg.norm(xi[:, 3:], axis=1)
    dq, ik_w, ik_q, by_continuation, dq_signed = _joint_rates(
        poses, w, xi, kin, T_world_f0, q0, cfg.damping, q_hint, continuation)
    if cfg.time_law == "optimal":
        u = optimal_wdot(w, dq_signed, v, om, RateLimits(
            cfg.joint_velocity_fraction * kin.v_max,
            cfg.joint_acceleration_fraction * kin.a_max,
            cfg.max_camera_speed, cfg.max_camera_rotation_speed, cfg.max_camera_acceleration,
            cfg.max_camera_angular_acceleration))
        return TimeLaw(w, times_of(w, u), u, v, om, ik_w, ik_q, by_continuation)
    u = _forward_backward(w, v, om, dq, cfg, kin)
    return TimeLaw(w, times_of(w, u), u, v, om, ik_w, ik_q, by_continuation)


def _forward_backward(w: np.ndarray, v: np.ndarray, om: np.ndarray, dq: np.ndarray,
                      cfg: ControllerConfig, kin: Kinematics) -> np.ndarray:
    """The hand-written time law ``pass``: wdot (N,) [1/s] on the grid ``w`` (N,), from the
    camera speed and rotation speed per unit w ``v``, ``om`` (N,) and |dq/dw| ``dq`` (N, 7),
    at rest at both ends, by a forward (accelerate) and a backward (brake) pass; the
    curvature term of the joint acceleration is left out."""
    n = len(w)
    tiny = 1e-12
    vmax = np.minimum(cfg.max_camera_speed / np.maximum(v, tiny),
                      cfg.max_camera_rotation_speed / np.maximum(om, tiny))
    vmax = np.minimum(vmax, np.min(cfg.joint_velocity_fraction * kin.v_max
                                   / np.maximum(dq, tiny), axis=1))
    amax = np.minimum(cfg.max_camera_acceleration / np.maximum(v, tiny),
                      cfg.max_camera_angular_acceleration / np.maximum(om, tiny))
    amax = np.minimum(amax, np.min(cfg.joint_acceleration_fraction * kin.a_max
                                   / np.maximum(dq, tiny), axis=1))
    dw = np.diff(w)
    u = vmax.copy()
    u[0] = 0.0
    for i in range(n - 1):  # forward: accelerate from rest
        u[i + 1] = min(u[i + 1], np.sqrt(u[i] ** 2 + 2.0 * min(amax[i], amax[i + 1]) * dw[i]))
    u[-1] = 0.0
    for i in range(n - 2, -1, -1):  # backward: brake to rest
        u[i] = min(u[i], np.sqrt(u[i + 1] ** 2 + 2.0 * min(amax[i], amax[i + 1]) * dw[i]))
    return u


def timed_reference(path: PolynomialPath, law: TimeLaw, model: tuple[Target, ...],
                    layout: FeatureLayout, s_desired: np.ndarray) -> Reference:
    """The reference of the trajectory tracker: rows at the time law's grid, with times
    ``t``, the model's features s*(t) there (normalised; the last row replaced by the
    measured desired view) and their time derivatives ``rates`` (1/s, zero at both ends); the
    model's projections there give L's planes and depths; the time law's IK chain there gives
    the joint postures the null space follows.

    Raises:
        ProjectionError: a target has no image somewhere on the path (an infeasible path).
    """
    poses = path.poses(law.w)
    projs = [project_targets(model, T) for T in poses]
    feats = np.array([stacked_features(p, layout)[0] for p in projs])
    rates = np.gradient(feats, law.t, axis=0)
    rates[0] = rates[-1] = 0.0  # at rest at both ends
    feats[-1] = s_desired
    return Reference(feats, projs, law.w.copy(), layout, t=law.t.copy(), rates=rates,
                     postures=law.posture(law.w),
                     twists=camera_rates(poses, law.w) * law.wdot[:, None])
