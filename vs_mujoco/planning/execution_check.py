"""Kinematic dry run: can the arm, under the loop's own joint command, execute a timed plan?

The plan's IK check (:func:`vs_mujoco.planning.arm.check_reachable`) asks whether each sampled
pose has *a* configuration within the limits; the arm, though, moves continuously from its
start, its self-motion drawn by the null space, joints clamped at their margins. A plan can
have every pose reachable and still stall the arm: a large camera roll takes a joint (on the
Panda 7 or 5) to its margin on the arm's branch, and the joints left can be near-singular
there. The same runs for any number of joints (a 6-joint arm has no self-motion: its null
space is empty away from singular configurations).

:func:`dry_run` integrates the arm kinematically (no images, no dynamics) at the camera rate
with the loop's :class:`~vs_mujoco.servo.control.JointCommand` (the same limits, task priority,
joint clamping, posture and posture rate from the time law's IK chain), commanding the
planned camera twist plus ``gain`` times the pose error to the planned pose (the pose-based
stand-in for the image error the loop feeds back). Once the path is done it servos to
``T_world_final``, the pose the loop's last reference row stands for: the desired view as
the arm believes it (forward kinematics of the desired view's joints; the loop's last row is
the measured desired image, not the model's features at the planned end). The plan is
executable if, until the run's time limit, the camera

* comes within ``NEAR_END_M`` of the path's end (the VVS estimate) on the way,
* ends the path (at the time law's duration) with no joint held at its margin (within
  ``HELD_RAD`` of it, and held there by the joint command, which the task asks for more),
* and settles within ``END_TOL_M`` and ``END_TOL_RAD`` of ``T_world_final``.

Why so: the path's end is the estimate, which lies a few cm from the desired view and, where
the desired view is near the edge of the arm's reach, beyond it; a kinematic arm aimed at the
estimate stops short of it where the loop, led by the image to the desired view, converges.
Settling on the desired view accepts those plans. The other two conditions refuse the plans
the loop stalls on: joints held at their margins when the path ends, or an arm that never
comes near the path's end. The joint command's null-space projector is the exact one
(:func:`vs_mujoco.servo.control.null_projector`): with a damped one the loop stalls on more
plans and the dry run misses some of those stalls. A stall is worse than a refusal, so the
check is on by default (``planner.check_execution``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import ControlError
from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.planning.trajectory import TimeLaw, camera_rates
from vs_mujoco.scene.settings import ControllerConfig
from vs_mujoco.servo.control import JointCommand
from vs_mujoco.sim.robot import Kinematics

__all__ = ["END_TOL_M", "END_TOL_RAD", "NEAR_END_M", "DryRun", "dry_run"]

#: how close to the final pose (the desired view, or the path's end) the camera must settle
#: [m], [rad]
END_TOL_M = 2e-3
END_TOL_RAD = 5e-3
#: pose error to the planned pose [m] beyond which the arm counts as having fallen behind
BEHIND_M = 0.01
#: the camera must come this close [m] to the path's end on the way (see the module docstring)
NEAR_END_M = 0.02
#: a joint within this of its margin [rad] counts as held there
HELD_RAD = 0.01


@dataclass(frozen=True)
class DryRun:
    """How the kinematic execution of a plan ended.

    Attributes:
        reached: the plan is executable (the three conditions of the module docstring).
        end_error_m, end_error_rad: the camera's distance to the final pose
            (``T_world_final``: the desired view, or the path's end) at the last step.
        behind_w: the path abscissa where the camera first fell ``BEHIND_M`` behind the
            planned pose (None: never).
        min_limit_margin_rad: the smallest joint-limit margin on the way [rad].
        min_jacobian_smin: the smallest singular value of the camera Jacobian on the way.
        q_end: (n,) the arm's joints at the last step [rad].
        limit_joints: the joints (1-based) within 0.01 rad of their margins at the last step.
        behind_to_end_m, behind_to_end_rad: how far the planned pose at ``behind_w`` is from
            the planned end (None: never behind).
        free_smin: the smallest singular value of the camera Jacobian's columns of the joints
            not in ``limit_joints``, at the last step (what the arm can still correct there).
        closest_to_plan_end_m: the camera's closest approach to the path's end (the planned
            end, the VVS estimate) on the way, the settling included [m]; ``reached`` needs it
            within ``NEAR_END_M``.
        held_at_path_end: the joints (1-based) within ``HELD_RAD`` of their margins and held
            there by the joint command when the path ends (at the time law's duration);
            ``reached`` needs none.
        to_desired_view: the run settled on ``T_world_final`` (the desired view), not on the
            path's end (what the reason names).
    """

    reached: bool
    end_error_m: float
    end_error_rad: float
    behind_w: float | None
    min_limit_margin_rad: float
    min_jacobian_smin: float
    q_end: np.ndarray
    limit_joints: tuple[int, ...]
    behind_to_end_m: float | None = None
    behind_to_end_rad: float | None = None
    free_smin: float = float("nan")
    closest_to_plan_end_m: float = float("nan")
    held_at_path_end: tuple[int, ...] = ()
    to_desired_view: bool = False

    def reason(self) -> str:
        """Why the arm does not execute the plan (empty if it does)."""
        if self.reached:
            return ""
        if self.end_error_m <= END_TOL_M and self.end_error_rad <= END_TOL_RAD:
            if self.held_at_path_end:
                return (f"under its joint command the arm ends the path with joint(s) "
                        f"{', '.join(map(str, self.held_at_path_end))} held at the limit "
                        f"margin (closest to the path's end "
                        f"{100 * self.closest_to_plan_end_m:.1f} cm)")
            return (f"under its joint command the arm comes no nearer than "
                    f"{100 * self.closest_to_plan_end_m:.1f} cm to the path's end (at most "
                    f"{100 * NEAR_END_M:.0f} cm)")
        where = "" if self.behind_w is None else f", behind the plan from w = {self.behind_w:.2f}"
        held = (f"; joint(s) {', '.join(map(str, self.limit_joints))} held at the limit margin, "
                f"where the others move the camera with a smallest singular value of "
                f"{self.free_smin:.3f}" if self.limit_joints else "")
        goal = "the desired view" if self.to_desired_view else "the path's end"
        return (f"under its joint command the arm stops {100 * self.end_error_m:.1f} cm and "
                f"{np.rad2deg(self.end_error_rad):.1f} deg from {goal}{where}{held} "
                f"(smallest singular value of the camera Jacobian on the way "
                f"{self.min_jacobian_smin:.3f})")


def dry_run(path: PolynomialPath, law: TimeLaw, kin: Kinematics, T_world_f0: np.ndarray,
            q0: np.ndarray, cfg: ControllerConfig, settle_s: float | None = None,
            T_world_final: np.ndarray | None = None) -> DryRun:
    """Execute ``path`` timed by ``law`` kinematically from the joints ``q0`` (n,) [rad] at
    the path's start ``T_world_f0`` (4, 4) (see the module docstring); ``cfg`` gives the
    camera rate, the feedback gain, the DLS damping and the time limit (``settle_s``: how
    long after the plan's duration, default what the time limit leaves: with a time limit
    at or below the duration there is no settling, and a plan that ends off
    ``T_world_final`` is not reached, as the loop would time out there too).
    ``T_world_final`` (4, 4): the pose to settle on once the path is done (default the path's
    end). A command the joint command refuses (non-finite) ends the run where it is, as not
    reached."""
    cmd = JointCommand(kin.q_lower, kin.q_upper, kin.v_max, kin.a_max, kin.j_max,
                       damping=cfg.damping, jacobian=kin.camera_jacobian)
    plan = _timed_plan(path, law, T_world_f0, T_world_final)
    if settle_s is None:
        settle_s = max(cfg.time_limit - law.duration, 0.0)
    trace = _integrate(plan, kin, cmd, cfg, np.asarray(q0, dtype=float).copy(), settle_s)
    return _outcome(plan, trace, kin, cmd, to_desired_view=T_world_final is not None)


@dataclass(frozen=True)
class _TimedPlan:
    """The plan as the dry run commands it, on the time law's grid (N,).

    Attributes:
        path, law: the path and its time law.
        T_world_f0: (4, 4) the path's start F0 in the world.
        T_plan_end: (4, 4) the path's end in the world.
        T_end: (4, 4) the pose to settle on once the path is done (world).
        twists: (N, 6) the planned camera twist [m/s, rad/s], camera frame.
        postures, rates: (N, n) the time law's IK chain [rad] and its rate [rad/s]; None
            without a chain.
    """

    path: PolynomialPath
    law: TimeLaw
    T_world_f0: np.ndarray
    T_plan_end: np.ndarray
    T_end: np.ndarray
    twists: np.ndarray
    postures: np.ndarray | None
    rates: np.ndarray | None

    def planned_pose(self, tau: float) -> np.ndarray:
        """The planned camera pose (4, 4, world) at the time ``tau`` [s] of the path."""
        return self.T_world_f0 @ self.path.pose(float(np.interp(tau, self.law.t, self.law.w)))

    def feed_forward(self, cmd: JointCommand, tau: float, moving: bool) -> np.ndarray:
        """The planned twist (6,) at ``tau`` [s] (zero once the path is done); sets the joint
        command's posture and posture rate there (the rate zero once done)."""
        law = self.law
        ff = np.array([np.interp(tau, law.t, self.twists[:, j]) for j in range(6)]) if moving \
            else np.zeros(6)
        if self.postures is not None and self.rates is not None:
            n = self.postures.shape[1]
            cmd.posture = np.array([np.interp(tau, law.t, self.postures[:, j])
                                    for j in range(n)])
            cmd.posture_rate = (np.array([np.interp(tau, law.t, self.rates[:, j])
                                          for j in range(n)]) if moving else np.zeros(n))
        return ff


def _timed_plan(path: PolynomialPath, law: TimeLaw, T_world_f0: np.ndarray,
                T_world_final: np.ndarray | None) -> _TimedPlan:
    """The plan's twists and postures on the time law's grid, its end and the pose to settle
    on (``T_world_final``, default the path's end)."""
    poses = path.poses(law.w)
    twists = camera_rates(poses, law.w) * law.wdot[:, None]
    postures = law.posture(law.w)
    rates = None if postures is None else np.gradient(postures, law.t, axis=0)
    T_plan_end = T_world_f0 @ poses[-1]
    T_end = T_plan_end if T_world_final is None else np.asarray(T_world_final)
    return _TimedPlan(path, law, T_world_f0, T_plan_end, T_end, twists, postures, rates)


@dataclass(frozen=True)
class _Trace:
    """What the integration saw (:func:`_integrate`).

    Attributes:
        q: (n,) the joints at the last step [rad].
        closest_m: the camera's closest approach to the path's end before the last step [m].
        behind_w: see :attr:`DryRun.behind_w`; ``behind_to_end``: (m, rad) from the planned
            pose there to the planned end, (None, None) where never behind.
        held_at_path_end: the joints held when the path ended (None: it did not end).
        min_limit_margin_rad, min_jacobian_smin: the smallest on the way.
    """

    q: np.ndarray
    closest_m: float
    behind_w: float | None
    behind_to_end: tuple[float | None, float | None]
    held_at_path_end: tuple[int, ...] | None
    min_limit_margin_rad: float
    min_jacobian_smin: float


def _held_joints(q: np.ndarray, kin: Kinematics, cmd: JointCommand) -> tuple[int, ...]:
    """The joints (1-based) within HELD_RAD of their margins at q (n,) [rad]."""
    margin = np.minimum(q - kin.q_lower, kin.q_upper - q) - cmd.limit_margin
    return tuple(int(j) + 1 for j in np.flatnonzero(margin < HELD_RAD))


def _integrate(plan: _TimedPlan, kin: Kinematics, cmd: JointCommand, cfg: ControllerConfig,
               q: np.ndarray, settle_s: float) -> _Trace:
    """Step the arm at the camera rate from the joints ``q`` (n,) [rad] along the path, then
    ``settle_s`` [s] on ``plan.T_end``: the planned twist plus ``cfg.gain`` times the pose
    error, through the joint command; until settled, refused or out of time."""
    law, dt, dur = plan.law, 1.0 / cfg.camera_rate_hz, plan.law.duration
    p_plan_end = plan.T_plan_end[:3, 3]
    closest = np.inf
    held_at_end: tuple[int, ...] | None = None
    behind: float | None = None
    behind_end: tuple[float | None, float | None] = (None, None)
    min_m, min_s = kin.limit_margin(q), kin.jacobian_smin(q)
    t = 0.0
    while t < dur + settle_s:
        tau = min(t, dur)
        moving = t < dur
        T_ref = plan.planned_pose(tau) if moving else plan.T_end
        T_cam = kin.camera_pose(q)
        closest = min(closest, float(np.linalg.norm(T_cam[:3, 3] - p_plan_end)))
        E = invert_transform(T_cam) @ T_ref
        e = np.concatenate([E[:3, 3], matrix_to_rotvec(E[:3, :3])])
        if behind is None and moving and np.linalg.norm(e[:3]) > BEHIND_M:
            behind = float(law.w[min(int(np.searchsorted(law.t, tau)), len(law.t) - 1)])
            D = invert_transform(T_ref) @ plan.T_plan_end
            behind_end = (float(np.linalg.norm(D[:3, 3])),
                          float(np.linalg.norm(matrix_to_rotvec(D[:3, :3]))))
        ff = plan.feed_forward(cmd, tau, moving)
        if not moving and np.linalg.norm(e[:3]) < 0.1 * END_TOL_M and \
                np.linalg.norm(e[3:]) < 0.1 * END_TOL_RAD:
            break  # settled on the end
        try:
            qd = cmd(kin.camera_jacobian(q), ff + cfg.gain * e, q, dt)
        except ControlError:
            break
        q = q + qd * dt
        t += dt
        if t >= dur and held_at_end is None:  # the path is done: where is the arm?
            # a joint counts as held where it is at its margin and the command holds it
            # there (the task asks for more); one that merely rests near it is free
            held_at_end = tuple(j for j in _held_joints(q, kin, cmd)
                                if j - 1 in cmd.last_held)
        min_m, min_s = min(min_m, kin.limit_margin(q)), min(min_s, kin.jacobian_smin(q))
    return _Trace(q, closest, behind, behind_end, held_at_end, min_m, min_s)


def _outcome(plan: _TimedPlan, trace: _Trace, kin: Kinematics, cmd: JointCommand,
             to_desired_view: bool) -> DryRun:
    """The dry run's result from the arm's last step: the error to ``plan.T_end``, the joints
    held there and what the others can still correct, and the three conditions."""
    q = trace.q
    T_cam = kin.camera_pose(q)
    closest = min(trace.closest_m, float(np.linalg.norm(T_cam[:3, 3] - plan.T_plan_end[:3, 3])))
    E = invert_transform(T_cam) @ plan.T_end
    de, dr = float(np.linalg.norm(E[:3, 3])), float(np.linalg.norm(matrix_to_rotvec(E[:3, :3])))
    held = _held_joints(q, kin, cmd)
    free = np.delete(kin.camera_jacobian(q), [j - 1 for j in held], axis=1)
    free_smin = float(np.linalg.svd(free, compute_uv=False)[-1]) if free.shape[1] >= 6 \
        else 0.0
    held_at_end = held if trace.held_at_path_end is None else trace.held_at_path_end
    return DryRun(de <= END_TOL_M and dr <= END_TOL_RAD and closest <= NEAR_END_M
                  and not held_at_end, de, dr, trace.behind_w, float(trace.min_limit_margin_rad),
                  float(trace.min_jacobian_smin), q, held, *trace.behind_to_end, free_smin,
                  closest, held_at_end, to_desired_view)
