"""Kinematic dry run: can the arm, under the loop's own joint command, execute a timed plan?

The plan's IK check (:func:`vs_mujoco.stages.check_reachable`) asks whether each sampled pose
has *a* configuration within the limits; the arm, though, moves continuously from its start,
its self-motion drawn by the null space, joints clamped at their margins. On the family
sweep's seeds 8500-8599 all four runs that timed out on a feasible plan had every pose
reachable and still stalled: the camera rolled by 130-170 degrees took joint 7 (or 5) to its
margin on the arm's branch, and the joints left were near-singular there (the smallest
singular value of the six remaining columns 0.013 on rotation_circles_08523).

:func:`dry_run` integrates the arm kinematically (no images, no dynamics) at the camera rate
with the loop's :class:`~vs_mujoco.control.JointCommand` (the same limits, task priority,
joint clamping, posture and posture rate from the time law's IK chain), commanding the
planned camera twist plus ``gain`` times the pose error to the planned pose (the pose-based
stand-in for the image error the loop feeds back), until the run's time limit. The plan is
executable if the camera ends within ``END_TOL_M`` and ``END_TOL_RAD`` of the planned end.

Measured on the first plans of 203 scenes that pass the IK check (the four timeouts and 50
converged runs, drawn at random, of seeds 8500-8599, and the 150 tuning scenes of seeds
8200-8229, every family; tuning data since): 196 reach their end (all within 0.6 mm); of the
seven that do not, four are the timeouts (18-220 mm left) and three converged in the loop
(spheres_08215, fov_spheres_08218, 08228: 7-63 mm left). There the loop's image error, not the
planned end (the VVS estimate), decides where the arm stops. On the untuned seeds 8600-8699
(``scripts/execution_check.py``, 500 scenes) the check refused all six plans that timed out
and three that converged. A stall is worse than a refusal, so it is on by default
(``planner.check_execution``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ControllerConfig
from .control import JointCommand
from .exceptions import ControlError
from .frames import invert_transform, matrix_to_rotvec
from .path import PolynomialPath
from .robot import PANDA_ACCELERATION_LIMITS, PANDA_JERK_LIMITS, Kinematics
from .trajectory import TimeLaw, camera_rates

__all__ = ["END_TOL_M", "END_TOL_RAD", "DryRun", "dry_run"]
#: how close to the planned end the camera must come [m], [rad]
END_TOL_M = 2e-3
END_TOL_RAD = 5e-3
#: pose error to the planned pose [m] beyond which the arm counts as having fallen behind
BEHIND_M = 0.01


@dataclass(frozen=True)
class DryRun:
    """How the kinematic execution of a plan ended.

    Attributes:
        reached: the camera came within the tolerances of the planned end.
        end_error_m, end_error_rad: its distance to the planned end at the last step.
        behind_w: the path abscissa where the camera first fell ``BEHIND_M`` behind the
            planned pose (None: never).
        min_limit_margin_rad: the smallest joint-limit margin on the way [rad].
        min_jacobian_smin: the smallest singular value of the camera Jacobian on the way.
        q_end: (7,) the arm's joints at the last step [rad].
        limit_joints: the joints (1-based) within 0.01 rad of their margins at the last step.
        behind_to_end_m, behind_to_end_rad: how far the planned pose at ``behind_w`` is from
            the planned end (None: never behind).
        free_smin: the smallest singular value of the camera Jacobian's columns of the joints
            not in ``limit_joints``, at the last step (what the arm can still correct there).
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

    def reason(self) -> str:
        """Why the arm does not execute the plan (empty if it does)."""
        if self.reached:
            return ""
        where = "" if self.behind_w is None else f", behind the plan from w = {self.behind_w:.2f}"
        held = (f"; joint(s) {', '.join(map(str, self.limit_joints))} held at the limit margin, "
                f"where the others move the camera with a smallest singular value of "
                f"{self.free_smin:.3f}" if self.limit_joints else "")
        return (f"under its joint command the arm stops {100 * self.end_error_m:.1f} cm and "
                f"{np.rad2deg(self.end_error_rad):.1f} deg from the planned end{where}{held} "
                f"(smallest singular value of the camera Jacobian on the way "
                f"{self.min_jacobian_smin:.3f})")


def dry_run(path: PolynomialPath, law: TimeLaw, kin: Kinematics, T_world_f0: np.ndarray,
            q0: np.ndarray, cfg: ControllerConfig, settle_s: float | None = None) -> DryRun:
    """Execute ``path`` timed by ``law`` kinematically from the joints ``q0`` (7,) [rad] at
    the path's start ``T_world_f0`` (4, 4) (see the module docstring); ``cfg`` gives the
    camera rate, the feedback gain, the DLS damping and the time limit (``settle_s``: how
    long after the plan's duration, default what the time limit leaves). A command the joint command
    refuses (non-finite) ends the run where it is, as not reached."""
    cmd = JointCommand(kin.q_lower, kin.q_upper, kin.v_max, PANDA_ACCELERATION_LIMITS,
                       PANDA_JERK_LIMITS, damping=cfg.damping, jacobian=kin.camera_jacobian)
    dt = 1.0 / cfg.camera_rate_hz
    poses = path.poses(law.w)
    twists = camera_rates(poses, law.w) * law.wdot[:, None]
    postures = law.posture(law.w)
    rates = None if postures is None else np.gradient(postures, law.t, axis=0)
    T_end = T_world_f0 @ poses[-1]
    q = np.asarray(q0, dtype=float).copy()
    dur = law.duration
    if settle_s is None:
        settle_s = max(cfg.time_limit - dur, 0.0)
    behind: float | None = None
    behind_end: tuple[float | None, float | None] = (None, None)
    min_m, min_s = kin.limit_margin(q), kin.jacobian_smin(q)
    t = 0.0
    while t < dur + settle_s:
        tau = min(t, dur)
        k = min(int(np.searchsorted(law.t, tau)), len(law.t) - 1)
        T_ref = T_world_f0 @ path.pose(float(np.interp(tau, law.t, law.w)))
        E = invert_transform(kin.camera_pose(q)) @ T_ref
        e = np.concatenate([E[:3, 3], matrix_to_rotvec(E[:3, :3])])
        if behind is None and np.linalg.norm(e[:3]) > BEHIND_M:
            behind = float(law.w[k])
            D = invert_transform(T_ref) @ T_end
            behind_end = (float(np.linalg.norm(D[:3, 3])),
                          float(np.linalg.norm(matrix_to_rotvec(D[:3, :3]))))
        moving = t < dur
        ff = np.array([np.interp(tau, law.t, twists[:, j]) for j in range(6)]) if moving \
            else np.zeros(6)
        if postures is not None and rates is not None:
            cmd.posture = np.array([np.interp(tau, law.t, postures[:, j]) for j in range(7)])
            cmd.posture_rate = (np.array([np.interp(tau, law.t, rates[:, j])
                                          for j in range(7)]) if moving else np.zeros(7))
        if not moving and np.linalg.norm(e[:3]) < 0.1 * END_TOL_M and \
                np.linalg.norm(e[3:]) < 0.1 * END_TOL_RAD:
            break  # settled on the end
        try:
            qd = cmd(kin.camera_jacobian(q), ff + cfg.gain * e, q, dt)
        except ControlError:
            break
        q = q + qd * dt
        t += dt
        min_m, min_s = min(min_m, kin.limit_margin(q)), min(min_s, kin.jacobian_smin(q))
    E = invert_transform(kin.camera_pose(q)) @ T_end
    de, dr = float(np.linalg.norm(E[:3, 3])), float(np.linalg.norm(matrix_to_rotvec(E[:3, :3])))
    margin = np.minimum(q - kin.q_lower, kin.q_upper - q) - cmd.limit_margin
    held = tuple(int(j) + 1 for j in np.flatnonzero(margin < 0.01))
    free = np.delete(kin.camera_jacobian(q), [j - 1 for j in held], axis=1)
    free_smin = float(np.linalg.svd(free, compute_uv=False)[-1]) if free.shape[1] >= 6 \
        else 0.0
    return DryRun(de <= END_TOL_M and dr <= END_TOL_RAD, de, dr, behind, float(min_m),
                  float(min_s), q, held, *behind_end, free_smin)
