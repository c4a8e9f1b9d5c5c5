"""IBVS law (eq. 56) and the camera-twist to joint-velocity mapping.

* :func:`ibvs_twist`: ``T = -lambda (D L^)^+ e`` with every feature row and error in px
  (``D`` the pixel-length gradient; the paper's ``L^+ (s - s*)`` with the rows weighted so that
  the areas' 1/m00 do not drown the positions, as in :mod:`vs_mujoco.perception.estimation`).
  The twist ``[v, omega]`` (m/s, rad/s) is the camera's, in the current camera frame (OpenCV
  axes).
* :class:`JointCommand`: damped least squares on Pinocchio's camera Jacobian (6, n) of an
  n-joint arm, a 7-joint arm's extra degree of freedom used in the null space (towards the
  planned branch, at its rate, and away from singular configurations; a 6-joint arm has no
  null space but at singular configurations), and the command scaled to the joint
  velocity, acceleration and jerk limits and to the joint position limits (braking ahead of
  each joint's margin: :func:`vs_mujoco.servo.joint_bounds.position_bounds`): the camera's
  part first (one factor, so its direction of motion is kept), then the self-motion with what
  the limits leave.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vs_mujoco.exceptions import ControlError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.least_squares import pixel_weighted_solve
from vs_mujoco.servo.damped_least_squares import (
    MAX_DAMPING,
    NULL_TOL,
    SINGULAR_REGION,
    damped_pinv,
    null_projector,
)
from vs_mujoco.servo.joint_bounds import alpha_bounds, intersect, position_bounds

__all__ = ["AVOID_REGION", "AVOID_SPEED", "MAX_DAMPING", "NULL_TOL", "POSTURE_RATE_FRACTION",
           "SINGULAR_REGION", "JointCommand", "damped_pinv", "ibvs_twist", "null_projector"]

#: below this smallest singular value the null-space motion also climbs the gradient of the
#: manipulability log det(J J^T) (when the command has a Jacobian function)
AVOID_REGION = 2 * SINGULAR_REGION
#: its joint speed [rad/s] at a singularity, ramping linearly from 0 at AVOID_REGION
AVOID_SPEED = 0.3
#: most joints the command holds at their position margins at once (joint clamping)
MAX_LOCKED = 3
#: the posture's rate (the planned branch's joint velocity) is fed forward up to this fraction
#: of each joint's velocity limit (the IK chain the posture interpolates may change branch
#: between two of its points, with rates of several rad/s there, which fed forward whole
#: would take the arm's velocity and acceleration budget from the camera's motion).
POSTURE_RATE_FRACTION = 0.25


def _unit(x: float) -> float:
    """``x`` clipped to [0, 1] (NaN stays NaN), as ``float(np.clip(x, 0.0, 1.0))``."""
    return min(max(x, 0.0), 1.0)


def ibvs_twist(s: np.ndarray, s_star: np.ndarray, L: np.ndarray, gain: float,
               layout: FeatureLayout, intr: Intrinsics, s_star_rate: np.ndarray | None = None,
               feed_forward: float = 1.0, damping_px: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """Camera twist (6,) of eq. (56) and the pixel error (F,) it acts on; with
    ``s_star_rate`` (ds*/dt, (F,), 1/s), plus ``feed_forward`` times the feed-forward twist
    ``(D L^)^+ D ds*/dt`` that moves the features along a moving reference.

    Args:
        s, s_star: (F,) current and desired features, normalised with ``intr``.
        L: (F, 6) the interaction matrix L^ (normalised).
        gain: lambda [1/s].
        damping_px: mu of the feedback's damped least squares, in px per unit twist (m/s or
            rad/s): ``x = argmin |D L x - e|^2 + mu^2 |x|^2``: a direction moving the image by
            sigma px per unit gets sigma / (sigma^2 + mu^2) of the error instead of 1 / sigma
            (at most gain / (2 mu) of twist per px); 0 is eq. (56)'s plain least squares.

    Raises:
        ControlError: the error or L is not finite, or a least squares fails (nothing is
            commanded; the loop ends the run as ``diverged`` with the message)."""
    x, err, Lpx = pixel_weighted_solve(L, s, s_star, layout, intr, damping_px)
    twist = -gain * x
    if s_star_rate is not None and feed_forward > 0 and np.any(s_star_rate):
        rate_px = layout.pixel_length_jacobian(s_star, intr) @ s_star_rate
        try:
            twist = twist + feed_forward * np.linalg.lstsq(Lpx, rate_px, rcond=None)[0]
        except np.linalg.LinAlgError as e:
            raise ControlError(f"feed-forward least squares failed: {e}") from None
    return twist, err


@dataclass
class JointCommand:
    """Joint velocities for a camera twist, within the arm's limits.

    Attributes:
        q_lower, q_upper: joint position limits [rad] (n,) (read at construction).
        v_max, a_max, j_max: velocity [rad/s], acceleration [rad/s^2], jerk [rad/s^3] limits.
        damping: DLS damping (in the units of the twist).
        null_gain: gain [1/s] of the null-space motion towards ``posture``.
        posture: joint angles (n,) [rad] the null-space motion draws the arm towards (the
            planned branch of its self-motion, set each frame by the loop); None: the middle
            of the joint ranges.
        posture_gain: the null-space gain [1/s] while a posture is set: the arm follows the
            planned branch instead of drifting along its self-motion into a singularity.
        posture_rate: d(posture)/dt (n,) [rad/s], fed forward in the null space (set each
            frame by the loop) so that the arm keeps up with the planned branch instead of
            lagging it by rate / gain (falling, where the branch moves fast, onto another
            branch held at joint limits); clipped (POSTURE_RATE_FRACTION).
        limit_margin: joint positions are kept this far inside their limits [rad].
        jacobian: the camera Jacobian (6, n) as a function of q; with it, near a singularity
            (smallest singular value below AVOID_REGION) the null-space motion also climbs the
            manipulability gradient (forward differences, n Jacobians), at up to AVOID_SPEED.
        exact_null_space: the null-space part through :func:`null_projector` (default; the
            loop's trajectory tracking and the execution check's dry run); False: through the
            damped inverse's ``I - J_dls^+ J``, which near a singularity passes part of the
            self-motion into the camera's motion (the climb away from a singularity moves the
            camera off it), kept for classical IBVS and segments mode, where the exact
            projector leaves more runs stalled near singular configurations.
    """

    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    damping: float = 1e-3
    null_gain: float = 0.5
    posture_gain: float = 3.0
    limit_margin: float = 0.02
    jacobian: Callable[[np.ndarray], np.ndarray] | None = None
    posture: np.ndarray | None = None
    posture_rate: np.ndarray | None = None
    posture_rate_fraction: float = POSTURE_RATE_FRACTION
    exact_null_space: bool = True
    _prev_v: np.ndarray = field(init=False, repr=False)
    _prev_a: np.ndarray = field(init=False, repr=False)
    last_scale: float = 1.0
    last_locked: int = -1
    last_held: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        self.n: int = len(self.q_lower)  #: the number of joints
        rng = self.q_upper - self.q_lower
        self._range2 = rng**2  # the posture gradient's weights (constant)
        self._mean_range2 = np.mean(self._range2)
        self._middle = 0.5 * (self.q_lower + self.q_upper)
        self.reset()

    @property
    def last_command(self) -> np.ndarray:
        """The last joint velocities sent (n,) [rad/s] (a copy; zero after :meth:`reset`)."""
        return self._prev_v.copy()

    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Forget the command history (the arm at rest, or moving at ``qdot``)."""
        self._prev_v = np.zeros(self.n) if qdot is None else np.array(qdot, dtype=float)
        self._prev_a = np.zeros(self.n)

    def raw(self, J: np.ndarray, twist: np.ndarray, q: np.ndarray,
            locked: np.ndarray | None = None, held: np.ndarray | None = None) -> np.ndarray:
        """DLS solution plus the null-space term, before any limit (n,).

        The damping grows near a singularity (:func:`damped_pinv`). ``locked`` (n,) bool:
        joints held at the velocities ``held`` (n,) [rad/s] (default 0: still), their Jacobian
        columns removed and their motion's twist taken from the rest, which do the motion.
        """
        task, null = self.parts(J, twist, q, locked, held)
        return task + null

    def parts(self, J: np.ndarray, twist: np.ndarray, q: np.ndarray,
              locked: np.ndarray | None = None, held: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """The two parts (n,) of :meth:`raw`: the DLS solution for the twist (the camera's
        motion; the locked joints' ``held`` velocities included) and the null-space term (the
        self-motion: the posture's pull and rate, and the climb away from singular
        configurations)."""
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(twist))
                and np.all(np.isfinite(q))):
            which = "Jacobian" if not np.all(np.isfinite(J)) else (
                "camera twist" if not np.all(np.isfinite(twist)) else "joint state")
            raise ControlError(f"non-finite {which}; nothing was commanded")
        Jf = J
        fixed = np.zeros(self.n)
        if locked is not None and np.any(locked):
            if held is not None:
                fixed = np.where(locked, held, 0.0)
                twist = twist - J @ fixed  # what the held joints move, the rest need not
            J = J * ~locked  # the locked joints' columns are zero
        J_pinv, smin = damped_pinv(J, self.damping)
        goal = self._middle if self.posture is None else self.posture
        # gradient descent on sum(((q - goal) / range)^2), projected in the null space
        z = -(self.null_gain if self.posture is None else self.posture_gain) * (q - goal) \
            / self._range2 * self._mean_range2
        if self.posture_rate is not None:  # the planned branch's own motion, fed forward
            cap = self.posture_rate_fraction * self.v_max
            z = z + np.clip(self.posture_rate, -cap, cap)
        if self.jacobian is not None and smin < AVOID_REGION:
            g = self._manipulability_gradient(Jf, q)
            n = float(np.linalg.norm(g))
            if np.isfinite(n) and n > 0:
                z = z + AVOID_SPEED * (1.0 - smin / AVOID_REGION) * g / n
        if locked is not None:
            z = np.where(locked, 0.0, z)
        N = null_projector(J) if self.exact_null_space else np.eye(self.n) - J_pinv @ J
        return J_pinv @ twist + fixed, N @ z

    def _manipulability_gradient(self, J: np.ndarray, q: np.ndarray, h: float = 1e-5
                                 ) -> np.ndarray:
        """d/dq of log det(J J^T) (n,), forward differences."""
        assert self.jacobian is not None
        f0 = np.linalg.slogdet(J @ J.T)[1]
        g = np.empty(self.n)
        for i in range(self.n):
            dq = np.zeros(self.n)
            dq[i] = h
            Ji = self.jacobian(q + dq)
            g[i] = (np.linalg.slogdet(Ji @ Ji.T)[1] - f0) / h
        return g

    def __call__(self, J: np.ndarray, twist: np.ndarray, q: np.ndarray, dt: float,
                 dt_prev: float | None = None) -> np.ndarray:
        """Joint velocities (n,) [rad/s] for the camera twist, held for the next ``dt`` s,
        within the velocity, acceleration and jerk limits (relative to the previous command)
        and the position bounds (each joint no faster towards its margin than it can still
        stop there braking at its acceleration limit each dt): joints held at their bounds
        (:meth:`_clamped_parts`), then the camera's part of the command scaled first
        (:meth:`_task_first`) or, where that fails, the whole command (:meth:`_scaled_whole`).

        Args:
            dt: how long the command will be held [s] (the position limits must hold after it).
            dt_prev: time since the previous command [s] (default ``dt``): the acceleration
                and jerk of the command are its changes over this interval.

        Raises:
            ControlError: J, the twist or q is not finite, or the command came out non-finite.
        """
        dp = dt if dt_prev is None else dt_prev
        # the position bounds [rad/s]: the joint velocities from which each joint can still
        # stop at its margin at this period within its acceleration limit (a joint already
        # past its margin may stand still), never tighter than the acceleration window
        lo_p, hi_p = position_bounds(q, self.q_lower, self.q_upper, self.limit_margin,
                                     self.a_max, dt, self._prev_v, dp)
        qt, qn = self._clamped_parts(J, twist, q, lo_p, hi_p, dp)
        out = self._task_first(qt, qn, dp, lo_p, hi_p)
        return out if out is not None else self._scaled_whole(qt + qn, dp, lo_p, hi_p)

    def _clamped_parts(self, J: np.ndarray, twist: np.ndarray, q: np.ndarray,
                       lo_p: np.ndarray, hi_p: np.ndarray, dp: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The two parts (n,) of the raw command (:meth:`parts`), joints clamped: a joint
        whose raw command, scaled into the velocity limits by one factor, passes its
        position bounds ``lo_p``, ``hi_p`` (n,) [rad/s] is held
        (the one most over) at the bound it passed, as far as the acceleration window over
        ``dp`` s and the velocity limit allow (braking towards its margin; still at it), and
        the command solved again with the others, up to
        ``MAX_LOCKED`` joints in turn, so that the camera keeps moving instead of stalling
        at the limits as a scaled whole command would (several joints may reach their
        margins together: on the Panda's large rolls, joints 5 and 7). ``last_locked``: the
        first joint held, -1 if none; ``last_held``: every joint held (0-based indices).

        Raises:
            ControlError: the command came out non-finite.
        """
        qt, qn = self.parts(J, twist, q)
        qd = qt + qn
        self.last_locked = -1
        locked = np.zeros(self.n, dtype=bool)
        held = np.zeros(self.n)
        reach = self.a_max * dp
        for _ in range(MAX_LOCKED):  # up to MAX_LOCKED joints, the most over first
            # the raw command within the velocity limits (one factor) against the bounds: a
            # joint is held only where the speed the arm can give it passes them
            fit = qd * min(1.0, float(np.min(self.v_max / np.maximum(np.abs(qd), 1e-300))))
            over = np.maximum(lo_p - fit, fit - hi_p)
            over[locked] = 0.0
            if not np.any(over > 1e-12):
                break
            k = int(np.argmax(over))
            locked[k] = True
            edge = hi_p[k] if fit[k] > hi_p[k] else lo_p[k]
            edge = np.clip(edge, self._prev_v[k] - reach[k], self._prev_v[k] + reach[k])
            held[k] = np.clip(edge, -self.v_max[k], self.v_max[k])
            qt, qn = self.parts(J, twist, q, locked, held)
            qd = qt + qn
            if self.last_locked < 0:
                self.last_locked = k
        self.last_held = tuple(np.flatnonzero(locked).tolist())
        if not np.all(np.isfinite(qd)):
            raise ControlError("the joint command came out non-finite (singular damped "
                               "least squares); nothing was commanded")
        return qt, qn

    def _task_first(self, qt: np.ndarray, qn: np.ndarray, dp: float, lo_p: np.ndarray,
                    hi_p: np.ndarray) -> np.ndarray | None:
        """The camera's part ``qt`` (n,) times the largest alpha in [0, 1] that keeps every
        limit (one factor: its direction is kept), plus the self-motion ``qn`` times the
        largest factor in [0, 1] that still keeps them (emitted); None if no alpha meets
        them all (``lo_p``, ``hi_p``: the position bounds [rad/s]). Task priority: a fast
        posture rate, where the planned branch changes quickly, never slows the camera."""
        lo, hi = intersect([(0.0, 1.0), *alpha_bounds(qt, -self.v_max, self.v_max),
                             *alpha_bounds(qt, lo_p, hi_p), *self._rate_bounds(qt, dp)])
        if lo > hi:
            return None
        alpha = _unit(hi)
        base = alpha * qt
        (a0, a1), (j0, j1) = self._rate_windows(dp)
        lo2, hi2 = intersect([(0.0, 1.0)] + [
            b for a, z in ((-self.v_max, self.v_max), (lo_p, hi_p), (a0, a1), (j0, j1))
            for b in alpha_bounds(qn, a - base, z - base)])
        out = base + (_unit(hi2) if lo2 <= hi2 else 0.0) * qn
        return self._emit(out, alpha, dp)

    def _scaled_whole(self, qd: np.ndarray, dp: float, lo_p: np.ndarray,
                      hi_p: np.ndarray) -> np.ndarray:
        """The whole raw command ``qd`` (n,) scaled by one factor into every limit, or a step
        from the previous command towards it (emitted)."""
        bounds = [(0.0, 1.0)]
        bounds += alpha_bounds(qd, -self.v_max, self.v_max)
        bounds += alpha_bounds(qd, lo_p, hi_p)
        hard = intersect(bounds)
        soft = bounds + self._rate_bounds(qd, dp)
        lo, hi = intersect(soft)
        if lo <= hi:
            alpha = _unit(hi)
            out = alpha * qd
        else:
            # no scaling meets the acceleration bound (the command reverses faster than the
            # arm may brake): step from the previous command towards the hard-limited one,
            # as far as the rate limits allow. A common step keeps the camera's twist on the
            # segment between the previous twist and the commanded one (clipping each joint
            # on its own would send the camera in a direction nobody commanded).
            alpha = _unit(hard[1]) if hard[0] <= hard[1] else 0.0
            out, beta = self._toward(alpha * qd, dp, lo_p, hi_p)
            alpha *= beta
        return self._emit(out, alpha, dp)

    def brake(self, dt_prev: float) -> np.ndarray:
        """The next command of a stop (n,) [rad/s]: the previous one scaled down by one factor
        (the camera keeps its direction while it slows), as hard as the acceleration and jerk
        limits allow over ``dt_prev`` s; zero once they allow it (each frame: rest in limits)."""
        v = self._prev_v
        if not np.any(v):
            return self._emit(np.zeros(self.n), 0.0, dt_prev)
        lo, hi = intersect([(0.0, 1.0), *self._rate_bounds(v, dt_prev)])
        if lo > hi:  # the jerk bound cannot be met as well: acceleration alone
            lo = intersect([(0.0, 1.0), *alpha_bounds(v, *self._rate_windows(dt_prev)[0])])[0]
        beta = _unit(lo)
        return self._emit(beta * v if beta > 0.0 else np.zeros(self.n), beta, dt_prev)

    def _toward(self, target: np.ndarray, dt: float, lo_q: np.ndarray,
                hi_q: np.ndarray) -> tuple[np.ndarray, float]:
        """(``prev + beta (target - prev)``, beta) with the largest beta in [0, 1] that meets the
        acceleration, jerk, velocity and position bounds (the jerk bound dropped, then the
        position bound clipped per joint, where no common beta meets them)."""
        v = self._prev_v
        delta = target - v
        box = [(lo_q, hi_q), (-self.v_max, self.v_max)]
        acc, jerk = self._rate_windows(dt)
        for sets in ([acc, jerk, *box], [acc, *box], [acc]):
            lo, hi = intersect([(0.0, 1.0), *(b for a, z in sets
                                               for b in alpha_bounds(delta, a - v, z - v))])
            if lo <= hi:
                break
        beta = _unit(hi) if lo <= hi else 0.0
        out = np.clip(np.clip(v + beta * delta, lo_q, hi_q), -self.v_max, self.v_max)
        return out, beta

    def _rate_windows(self, dt: float) -> tuple[tuple[np.ndarray, np.ndarray],
                                                tuple[np.ndarray, np.ndarray]]:
        """The (lo, hi) joint velocities [rad/s] (n,) the acceleration and the jerk limits
        allow for the next command, dt after the last one."""
        v, a = self._prev_v, self._prev_a
        return ((v - self.a_max * dt, v + self.a_max * dt),
                (v + (a - self.j_max * dt) * dt, v + (a + self.j_max * dt) * dt))

    def _rate_bounds(self, qd: np.ndarray, dt: float) -> list[tuple[float, float]]:
        """Bounds on alpha from the acceleration and jerk limits over dt (vs the last command)."""
        (a0, a1), (j0, j1) = self._rate_windows(dt)
        return alpha_bounds(qd, a0, a1) + alpha_bounds(qd, j0, j1)

    def _emit(self, out: np.ndarray, scale: float, dt: float) -> np.ndarray:
        self.last_scale = scale
        self._prev_a = (out - self._prev_v) / dt
        self._prev_v = out.copy()
        return out

