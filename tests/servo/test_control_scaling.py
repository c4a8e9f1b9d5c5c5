"""How :class:`JointCommand` scales a command into the joint limits, against a brute-force
search.

The documented rule: the camera's part ``qt`` is scaled by the largest alpha in [0, 1] that
keeps every limit (velocity, position, acceleration and jerk against the previous command),
then the self-motion ``qn`` by the largest factor in [0, 1] that still keeps them; where no
alpha keeps them, the whole command ``qt + qn`` by the largest such factor; where none does
either, a step ``prev + beta (alpha_h qd - prev)`` from the previous command, alpha_h the
largest factor keeping the velocity and position limits, beta the largest keeping the
acceleration, jerk, velocity and position limits (then without the jerk, then the
acceleration alone). A brake scales the previous command by the smallest factor the
acceleration and jerk limits allow.

Here every factor is found by brute force: the limits are checked, from their definitions,
on a grid of 20001 factors in [0, 1], the largest (smallest) feasible one refined by
bisection. The previous acceleration comes from two earlier commands, so the jerk limit is
the command's own history.
"""

import numpy as np
import pytest
from brute_force import stopping_speed_by_bisection
from scipy.linalg import null_space

from vs_mujoco.servo.control import JointCommand

DT = 0.02
GRID = np.linspace(0.0, 1.0, 20001)


def _position_bounds(cmd, q, prev_v, dp):
    """The position bounds [rad/s] from their definition: the largest speeds from which each
    joint still stops at its margin braking at a_max per DT frame (by bisection on the
    summed travel), never tighter than the acceleration window prev_v -+ a_max dp."""
    hi = stopping_speed_by_bisection(cmd.q_upper - cmd.limit_margin - q, cmd.a_max, DT)
    lo = -stopping_speed_by_bisection(q - cmd.q_lower - cmd.limit_margin, cmd.a_max, DT)
    return np.minimum(lo, prev_v + cmd.a_max * dp), np.maximum(hi, prev_v - cmd.a_max * dp)


class Limits:
    """The limits of one command, checked on candidate commands U (n, 7)."""

    def __init__(self, cmd, q, prev_v, prev_a, dp):
        self.cmd, self.prev_v, self.prev_a, self.dp = cmd, prev_v, prev_a, dp
        self.lo_p, self.hi_p = _position_bounds(cmd, q, prev_v, dp)

    def ok(self, U, which=("v", "p", "a", "j"), tol=1e-9):
        c, U = self.cmd, np.atleast_2d(U)
        acc = (U - self.prev_v) / self.dp
        checks = {"v": np.abs(U) <= c.v_max + tol,
                  "p": (self.lo_p - tol <= U) & (self.hi_p + tol >= U),
                  "a": np.abs(acc) <= c.a_max + tol,
                  "j": np.abs((acc - self.prev_a) / self.dp) <= c.j_max + tol}
        return np.all(np.logical_and.reduce([checks[k] for k in which]), axis=1)


def _extreme(feasible, largest=True):
    """The largest (smallest) f in [0, 1] with feasible(f) (a convex set), or None."""
    mask = feasible(GRID[:, None])
    if not np.any(mask):
        return None
    i = np.flatnonzero(mask)[-1 if largest else 0]
    inside, out = GRID[i], (GRID[i + 1] if largest and i + 1 < len(GRID) else
                           GRID[i - 1] if not largest and i > 0 else None)
    if out is None:
        return inside
    for _ in range(60):
        mid = 0.5 * (inside + out)
        inside, out = (mid, out) if feasible(np.array([[mid]]))[0] else (inside, mid)
    return inside


#: (acceleration limits [rad/s^2], jerk limits [rad/s^3], first speed as a fraction of v_max):
#: "free" leaves the camera's part room, "tight" makes it fail so the other branches run
REGIMES = {"free": ((10.0, 30.0), (2e3, 1e4), 0.1), "tight": ((0.5, 3.0), (20.0, 400.0), 1.0)}


def _command(rng, regime):
    a, j, _ = REGIMES[regime]
    return JointCommand(q_lower=np.full(7, -2.5), q_upper=np.full(7, 2.5),
                        v_max=rng.uniform(0.5, 2.0, 7), a_max=rng.uniform(*a, 7),
                        j_max=rng.uniform(*j, 7), posture=rng.uniform(-1, 1, 7),
                        posture_rate=rng.normal(0, 0.3, 7))


def _expected(cmd, lim, qt, qn):
    """The command the documented rule gives, which branch gave it, and its factor (the
    camera's part's alpha; the whole command's; alpha_h beta for a step)."""
    alpha = _extreme(lambda f: lim.ok(f * qt))
    if alpha is not None:
        beta = _extreme(lambda f: lim.ok(alpha * qt + f * qn))
        return alpha * qt + (beta or 0.0) * qn, "task first", alpha
    qd = qt + qn
    whole = _extreme(lambda f: lim.ok(f * qd))
    if whole is not None:
        return whole * qd, "whole", whole
    alpha_h = _extreme(lambda f: lim.ok(f * qd, ("v", "p")))
    delta = alpha_h * qd - lim.prev_v
    for which in (("a", "j", "v", "p"), ("a", "v", "p"), ("a",)):
        beta = _extreme(lambda f, w=which: lim.ok(lim.prev_v + f * delta, w))
        if beta is not None:
            break
    out = np.clip(lim.prev_v + (beta or 0.0) * delta, lim.lo_p, lim.hi_p)
    return np.clip(out, -cmd.v_max, cmd.v_max), "step", alpha_h * (beta or 0.0)


@pytest.mark.parametrize("regime", ["free", "tight"])
def test_each_command_is_the_documented_scaling_of_its_parts(regime):
    rng = np.random.default_rng({"free": 1, "tight": 2}[regime])
    branches = {"task first": 0, "whole": 0, "step": 0}
    for _ in range(60):
        cmd = _command(rng, regime)
        q = rng.uniform(-0.5, 0.5, 7)
        J = rng.normal(0, 0.3, (6, 7))
        v0 = rng.uniform(-1, 1, 7) * cmd.v_max * REGIMES[regime][2]
        cmd.reset(v0)
        dp1, dp = rng.choice([0.02, 0.035]), rng.choice([0.02, 0.03])
        twist1, twist = rng.normal(0, 0.3, 6), rng.normal(0, 0.3, 6)
        out1 = cmd(J, twist1, q, DT, dt_prev=dp1)
        prev_a = (out1 - v0) / dp1
        qt, qn = cmd.parts(J, twist, q)
        lim = Limits(cmd, q, out1, prev_a, dp)
        if np.any(qt + qn < lim.lo_p) or np.any(qt + qn > lim.hi_p):
            continue  # joints would be clamped: other parts
        expected, branch, scale = _expected(cmd, lim, qt, qn)
        out = cmd(J, twist, q, DT, dt_prev=dp)
        np.testing.assert_allclose(out, expected, atol=1e-7, err_msg=branch)
        np.testing.assert_allclose(cmd.last_scale, scale, atol=1e-7, err_msg=branch)
        np.testing.assert_allclose(cmd.last_command, out, atol=0)
        assert cmd.last_locked == -1
        branches[branch] += 1
    if regime == "free":
        assert branches["task first"] > 30, branches
    else:
        assert branches["step"] > 30, branches


@pytest.mark.parametrize("self_motion", [True, False])
def test_a_command_near_the_one_the_arm_follows(self_motion):
    """The arm moving at f times the whole command (the previous command, acceleration zero
    after :meth:`JointCommand.reset`), f in [0.5, 1.5], under tight acceleration limits.
    With self-motion, the camera's part alone is out of reach and the whole command is
    scaled; without (posture at q, no rate: qn = 0), f < 1 is the camera's part scaled and
    f > 1 needs a factor above 1, which no branch but the step may take."""
    rng = np.random.default_rng(3 if self_motion else 4)
    branches = {"task first": 0, "whole": 0, "step": 0}
    for _ in range(60):
        cmd = _command(rng, "tight")
        q, J, twist = rng.uniform(-0.5, 0.5, 7), rng.normal(0, 0.3, (6, 7)), rng.normal(0, 0.3, 6)
        if not self_motion:
            cmd.posture, cmd.posture_rate = q.copy(), None
        qt, qn = cmd.parts(J, twist, q)
        qd = qt + qn
        # within the velocity limits
        f = rng.uniform(0.5, 0.8) if rng.uniform() < 0.5 else rng.uniform(1.2, 1.5)
        v0 = qd * f * min(1.0, 0.6 * np.min(cmd.v_max / np.abs(qd)))
        cmd.reset(v0)
        dp = rng.choice([0.02, 0.03])
        lim = Limits(cmd, q, v0, np.zeros(7), dp)
        if np.any(qd < lim.lo_p) or np.any(qd > lim.hi_p):
            continue
        expected, branch, scale = _expected(cmd, lim, qt, qn)
        np.testing.assert_allclose(cmd(J, twist, q, DT, dt_prev=dp), expected, atol=1e-7,
                                   err_msg=branch)
        np.testing.assert_allclose(cmd.last_scale, scale, atol=1e-7, err_msg=branch)
        branches[branch] += 1
    if self_motion:
        assert branches["whole"] > 10, branches
    else:
        assert branches["task first"] > 5 and branches["step"] > 2, branches
        assert branches["whole"] == 0, branches  # the whole command is the camera's part


def test_a_brake_scales_the_previous_command_by_the_smallest_allowed_factor():
    rng = np.random.default_rng(7)
    n_jerk = n_acc_only = 0
    for _ in range(40):
        cmd = _command(rng, "tight")
        cmd.j_max = np.full(7, 1e5)  # the first command accelerates as the limit allows
        v0 = rng.uniform(-1, 1, 7) * cmd.v_max
        cmd.reset(v0)
        q, J = rng.uniform(-0.5, 0.5, 7), rng.normal(0, 0.3, (6, 7))
        out1 = cmd(J, rng.normal(0, 0.3, 6), q, DT)
        prev_a = (out1 - v0) / DT
        # then a jerk limit the brake can meet, or one it cannot
        cmd.j_max = rng.uniform(1.0, 5.0, 7) if rng.uniform() < 0.5 else np.full(7, 1e4)
        dp = rng.choice([0.02, 0.04])
        lim = Limits(cmd, q, out1, prev_a, dp)
        beta = _extreme(lambda f, lim=lim, v=out1: lim.ok(f * v, ("a", "j")), largest=False)
        if beta is None:
            beta = _extreme(lambda f, lim=lim, v=out1: lim.ok(f * v, ("a",)), largest=False)
            n_acc_only += 1
        else:
            n_jerk += 1
        out = cmd.brake(dp)
        np.testing.assert_allclose(out, beta * out1, atol=1e-7)
        np.testing.assert_allclose(cmd.last_scale, beta, atol=1e-7)
    assert n_jerk > 5 and n_acc_only > 5, (n_jerk, n_acc_only)


def test_a_brake_at_rest_stays_at_rest():
    cmd = _command(np.random.default_rng(8), "free")
    cmd.reset()
    np.testing.assert_array_equal(cmd.last_command, np.zeros(7))
    np.testing.assert_array_equal(cmd.brake(DT), np.zeros(7))
    assert cmd.last_scale == 0.0


def _clamping_case(seed, n_over, first=None):
    """A command, J, twist and q where the raw command (the camera's part and a self-motion
    towards a posture offset from q) of the ``n_over`` joints of largest raw speed passes its
    position bound, the first the most (``first``: that joint); and those joints."""
    rng = np.random.default_rng(seed)
    cmd = JointCommand(q_lower=np.full(7, -2.5), q_upper=np.full(7, 2.5), v_max=np.full(7, 3.0),
                       a_max=np.full(7, 1e3), j_max=np.full(7, 1e6))
    J, twist = rng.normal(0, 0.3, (6, 7)), rng.normal(0, 0.03, 6)
    # a posture offset along J's null direction: a self-motion as large as the camera's part
    q, offset = rng.uniform(-0.3, 0.3, 7), 0.1 * null_space(J)[:, 0] * rng.choice([-1, 1])
    cmd.posture = q + offset  # the pull depends on the offset only (J does not on q)
    raw = np.sum(cmd.parts(J, twist, q), axis=0)
    order = [int(k) for k in np.argsort(-np.abs(raw)) if k != first]
    joints = ([] if first is None else [first]) + order
    joints = joints[:n_over]
    for k, room in zip(joints, (0.1, 0.9), strict=False):
        gap = room * abs(raw[k]) * DT  # the bound: this fraction of the raw speed
        q[k] = (2.5 - cmd.limit_margin - gap) if raw[k] > 0 else (-2.5 + cmd.limit_margin + gap)
    cmd.posture = q + offset
    return cmd, J, twist, q, joints


@pytest.mark.parametrize("seed,n_over,first", [(0, 1, None), (1, 1, None), (2, 2, None),
                                               (3, 2, None), (4, 2, 0), (5, 2, 0)])
def test_joints_past_their_position_bounds_are_held(seed, n_over, first):
    """The joint whose raw command passes its position bound most is held at that bound
    (braking towards its margin; the acceleration window here is wide) and ``last_locked``
    names it, also where another is held after it; the command keeps every position
    bound."""
    cmd, J, twist, q, joints = _clamping_case(seed, n_over, first)
    raw_t, raw_n = cmd.parts(J, twist, q)
    assert np.linalg.norm(raw_n) > 0.3 * np.linalg.norm(raw_t)  # the self-motion counts
    lo_p, hi_p = _position_bounds(cmd, q, np.zeros(7), DT)
    over = np.maximum(lo_p - (raw_t + raw_n), raw_t + raw_n - hi_p)
    assert np.sum(over > 0) == n_over and int(np.argmax(over)) == joints[0]
    out = cmd(J, twist, q, DT)
    k = joints[0]
    assert cmd.last_locked == k
    bound = hi_p[k] if raw_t[k] + raw_n[k] > 0 else lo_p[k]
    assert abs(bound) > 1e-3
    assert out[k] == pytest.approx(cmd.last_scale * bound, abs=1e-12)
    assert np.all(out >= lo_p - 1e-12) and np.all(out <= hi_p + 1e-12)


def test_where_the_arm_cannot_brake_in_time_the_acceleration_limit_holds():
    """A joint moving fast towards its upper margin, closer to it than it can stop from (as
    when the arm moved more than commanded): the position bound gives way to the
    acceleration limit, and the joint brakes as hard as that allows."""
    cmd = JointCommand(q_lower=np.full(7, -2.5), q_upper=np.full(7, 2.5), v_max=np.full(7, 2.0),
                       a_max=np.full(7, 0.5), j_max=np.full(7, 1e3), posture=np.zeros(7))
    rng = np.random.default_rng(9)
    J, q = rng.normal(0, 0.3, (6, 7)), rng.uniform(-0.3, 0.3, 7)
    q[3] = 2.5 - cmd.limit_margin - 0.004  # 0.2 rad/s of room over DT
    v0 = np.zeros(7)
    v0[3] = 1.5
    cmd.reset(v0)
    out = cmd(J, np.zeros(6), q, DT)
    assert out[3] == pytest.approx(v0[3] - cmd.a_max[3] * DT, abs=1e-12)
    assert np.all(np.abs(out - v0) <= cmd.a_max * DT * (1 + 1e-12))


def test_a_command_that_overflows_is_refused():
    from vs_mujoco.exceptions import ControlError

    cmd = _command(np.random.default_rng(10), "free")
    J = np.random.default_rng(11).normal(size=(6, 7)) * 1e200
    with np.errstate(over="ignore", invalid="ignore"), \
            pytest.raises(ControlError, match=r"^the joint command came out non-finite \(singular "
                                              r"damped least squares\); nothing was commanded$"):
        cmd(J, np.ones(6), np.zeros(7), DT)


def test_a_joint_past_its_margin_may_stand_still():
    """A joint already past its position margin (the bound is "no further out", not "back
    inside now"): with nothing commanded the arm stays at rest."""
    cmd = JointCommand(q_lower=np.full(7, -2.5), q_upper=np.full(7, 2.5), v_max=np.full(7, 2.0),
                       a_max=np.full(7, 10.0), j_max=np.full(7, 1e3))
    q = np.zeros(7)
    q[1] = -2.5 + 0.5 * cmd.limit_margin  # inside the limit, past the margin
    q[4] = 2.5 - 0.2 * cmd.limit_margin
    cmd.posture = q  # no self-motion
    J = np.random.default_rng(12).normal(0, 0.3, (6, 7))
    out = cmd(J, np.zeros(6), q, DT)
    np.testing.assert_allclose(out, 0.0, atol=1e-12)
    assert cmd.last_locked == -1
