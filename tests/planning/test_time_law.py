"""The time-optimal time law (:mod:`vs_mujoco.planning.time_law`): against the analytic
trapezoid of a straight joint motion, and its joint accelerations, curvature term included,
by finite differences of the timed positions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.planning.time_law import RateLimits, optimal_wdot, times_of

W = np.linspace(0.0, 1.0, 401)


def _limits(v: float = 1.0, a: float = 2.0, cam: float = 100.0) -> RateLimits:
    return RateLimits(np.full(7, v), np.full(7, a), cam, cam, cam, cam)


def _rates(first: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dq/dw (N, 7) with joint 0 set to ``first`` (N,), the camera rates zero."""
    dq = np.zeros((len(W), 7))
    dq[:, 0] = first
    return dq, np.zeros(len(W)), np.zeros(len(W))


@pytest.mark.parametrize(("dist", "v", "a"), [(1.0, 1.0, 2.0), (0.3, 1.0, 2.0)])
def test_a_straight_joint_motion_takes_the_analytic_trapezoid_time(dist, v, a):
    """One joint moving ``dist`` rad at a constant rate per unit w: the fastest motion from
    rest to rest is the trapezoid dist / v + v / a where dist >= v^2 / a (1.0 rad: 1.5 s),
    else the triangle 2 sqrt(dist / a) (0.3 rad: 0.775 s)."""
    u = optimal_wdot(W, *_rates(np.full(len(W), dist)), _limits(v, a))
    t = times_of(W, u)
    want = dist / v + v / a if dist >= v * v / a else 2.0 * np.sqrt(dist / a)
    assert u[0] == 0.0 and u[-1] == 0.0 and np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx(want, rel=0.01)
    assert np.max(u * dist) <= v * (1 + 1e-6)


def test_joint_accelerations_hold_with_the_curvature_term():
    """A joint path q(w) = 0.5 sin(3 pi w) / (3 pi)-like wave (dq/dw changes sign): timed by
    the law, the positions resampled uniformly in time and differentiated twice stay within
    the velocity and acceleration bounds (2 %), as the reference computes them: q by the
    trapezoid rule of dq/dw, no use of the law's own derivatives."""
    first = 0.5 * np.cos(3 * np.pi * W) + 0.2
    q_of_w = np.concatenate([[0.0], np.cumsum(0.5 * (first[1:] + first[:-1]) * np.diff(W))])
    u = optimal_wdot(W, *_rates(first), _limits(1.0, 2.0))
    t = times_of(W, u)
    ts = np.linspace(0.0, t[-1], 4001)
    q = CubicSpline(W, q_of_w)(_w_at(ts, t, u))
    qd = np.gradient(q, ts)
    qdd = np.gradient(qd, ts)
    assert np.max(np.abs(qd)) <= 1.0 * 1.02
    assert np.max(np.abs(qdd[2:-2])) <= 2.0 * 1.05
    # and it is no slower than it must be: somewhere the velocity or acceleration bound binds
    assert np.max(np.abs(qd)) > 0.95 or np.max(np.abs(qdd)) > 1.9


def _w_at(ts: np.ndarray, t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """w at the times ``ts`` under the law (grid times ``t``, rates ``u``): constant path
    acceleration between grid points, integrated exactly."""
    i = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 2)
    acc = (u[1:] ** 2 - u[:-1] ** 2) / (2.0 * np.diff(W))
    tau = ts - t[i]
    return W[i] + u[i] * tau + 0.5 * acc[i] * tau ** 2


def test_the_camera_speed_bounds_the_law():
    """A camera moving 0.5 m per unit w, its speed bound 0.1 m/s and acceleration 10 m/s^2:
    about 5 s (0.5 m at 0.1 m/s, plus 0.01 s to accelerate), whatever the joints allow."""
    dq, v, om = _rates(np.zeros(len(W)))
    v[:] = 0.5
    lim = RateLimits(np.full(7, 1.0), np.full(7, 1.0), 0.1, 1.0, 10.0, 10.0)
    t = times_of(W, optimal_wdot(W, dq, v, om, lim))
    assert t[-1] == pytest.approx(0.5 / 0.1 + 0.1 / 10.0, rel=0.01)


def test_bad_bounds_are_refused():
    with pytest.raises(InvalidArgumentError, match="bounds must be finite and > 0"):
        optimal_wdot(W, *_rates(np.ones(len(W))), _limits(v=0.0))
