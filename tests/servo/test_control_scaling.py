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

from vs_mujoco.servo.control import JointCommand

DT = 0.02
GRID = np.linspace(0.0, 1.0, 20001)


class Limits:
    """The limits of one command, checked on candidate commands U (n, 7)."""

    def __init__(self, cmd, q, prev_v, prev_a, dp):
        self.cmd, self.prev_v, self.prev_a, self.dp = cmd, prev_v, prev_a, dp
        self.lo_p = np.minimum((cmd.q_lower + cmd.limit_margin - q) / DT, 0.0)
        self.hi_p = np.maximum((cmd.q_upper - cmd.limit_margin - q) / DT, 0.0)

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
    """The command the documented rule gives, and which branch gave it."""
    alpha = _extreme(lambda f: lim.ok(f * qt))
    if alpha is not None:
        beta = _extreme(lambda f: lim.ok(alpha * qt + f * qn))
        return alpha * qt + (beta or 0.0) * qn, "task first"
    qd = qt + qn
    whole = _extreme(lambda f: lim.ok(f * qd))
    if whole is not None:
        return whole * qd, "whole"
    alpha_h = _extreme(lambda f: lim.ok(f * qd, ("v", "p")))
    delta = alpha_h * qd - lim.prev_v
    for which in (("a", "j", "v", "p"), ("a", "v", "p"), ("a",)):
        beta = _extreme(lambda f, w=which: lim.ok(lim.prev_v + f * delta, w))
        if beta is not None:
            break
    out = np.clip(lim.prev_v + (beta or 0.0) * delta, lim.lo_p, lim.hi_p)
    return np.clip(out, -cmd.v_max, cmd.v_max), "step"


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
        expected, branch = _expected(cmd, lim, qt, qn)
        out = cmd(J, twist, q, DT, dt_prev=dp)
        np.testing.assert_allclose(out, expected, atol=1e-7, err_msg=branch)
        np.testing.assert_allclose(cmd.last_command, out, atol=0)
        branches[branch] += 1
    if regime == "free":
        assert branches["task first"] > 30, branches
    else:
        assert branches["step"] > 30, branches


def test_a_command_the_arm_already_follows_is_scaled_whole():
    """The arm moving at the whole command (the previous command, acceleration zero after
    :meth:`JointCommand.reset`) under tight acceleration limits: the camera's part alone is
    out of reach, the whole command is not."""
    rng = np.random.default_rng(3)
    branches = {"task first": 0, "whole": 0, "step": 0}
    for _ in range(30):
        cmd = _command(rng, "tight")
        q, J, twist = rng.uniform(-0.5, 0.5, 7), rng.normal(0, 0.3, (6, 7)), rng.normal(0, 0.3, 6)
        qt, qn = cmd.parts(J, twist, q)
        # within the velocity limits; the whole command's factor is then this one's
        v0 = (qt + qn) * rng.uniform(0.5, 1.0) * min(1.0, np.min(cmd.v_max / np.abs(qt + qn)))
        cmd.reset(v0)
        dp = rng.choice([0.02, 0.03])
        lim = Limits(cmd, q, v0, np.zeros(7), dp)
        if np.any(qt + qn < lim.lo_p) or np.any(qt + qn > lim.hi_p):
            continue
        expected, branch = _expected(cmd, lim, qt, qn)
        np.testing.assert_allclose(cmd(J, twist, q, DT, dt_prev=dp), expected, atol=1e-7,
                                   err_msg=branch)
        branches[branch] += 1
    assert branches["whole"] > 10, branches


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
