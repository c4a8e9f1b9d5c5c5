"""The position bounds that brake ahead of a joint's margin, against brute force: the travel
of a braking sequence summed command by command, and the fewest frames to a margin from a
linear programme per frame count."""

import numpy as np
import pytest
from brute_force import fastest_arrival_frames, stop_travel, stopping_speed_by_bisection

from vs_mujoco.servo.control import JointCommand
from vs_mujoco.servo.joint_bounds import position_bounds, stopping_speed


def test_the_stopping_speed_is_the_largest_that_stops_in_the_distance():
    rng = np.random.default_rng(0)
    d = np.concatenate([rng.uniform(0, 3, 200), rng.uniform(0, 1e-3, 20), [0.0, -0.1]])
    a = rng.uniform(0.5, 30.0, len(d))
    for dt in (0.002, 0.02, 1 / 30, 0.034):
        v = stopping_speed(d, a, dt)
        np.testing.assert_allclose(v, stopping_speed_by_bisection(d, a, dt), rtol=1e-9,
                                   atol=1e-12)
        for vi, di, ai in zip(v, d, a, strict=True):
            assert stop_travel(vi, ai, dt) <= max(di, 0.0) + 1e-12
            assert stop_travel(vi * (1 + 1e-7) + 1e-12, ai, dt) > max(di, 0.0)


def test_the_stopping_speed_is_one_frames_reach_near_the_margin_and_tends_to_the_continuous():
    a, dt = np.array([10.0]), 0.02
    d = np.array([0.5 * a[0] * dt * dt])  # less than a dt^2: reached in one frame
    np.testing.assert_allclose(stopping_speed(d, a, dt), d / dt, rtol=1e-12)
    d = np.array([0.7])
    cont = np.sqrt(2 * a * d)
    assert stopping_speed(d, a, 1e-5)[0] == pytest.approx(cont[0], rel=1e-4)
    assert stopping_speed(d, a, dt)[0] < cont[0]  # the discrete law brakes a little earlier


def test_the_position_bounds_never_leave_the_acceleration_window_empty():
    """A joint closer to its margin than it can stop from (the arm moved more than
    commanded): the bound is the hardest braking the acceleration limit allows, on both
    sides; elsewhere the stopping speed, and a joint past its margin may stand still."""
    lo_q, hi_q, a, dt = np.full(3, -1.0), np.full(3, 1.0), np.full(3, 10.0), 0.02
    q = np.array([1.0 - 0.02 - 0.01, -1.0 + 0.02 + 0.01, 0.0])
    prev = np.array([2.0, -2.0, 0.0])
    lo, hi = position_bounds(q, lo_q, hi_q, 0.02, a, dt, prev, dt)
    assert hi[0] == pytest.approx(prev[0] - a[0] * dt)
    assert lo[1] == pytest.approx(prev[1] + a[1] * dt)
    np.testing.assert_allclose([hi[2], -lo[2]], stopping_speed_by_bisection([0.98, 0.98], 10.0,
                                                                             dt))
    past = np.array([1.0 - 0.01, -1.0 + 0.01, 0.0])
    lo, hi = position_bounds(past, lo_q, hi_q, 0.02, a, dt, np.zeros(3), dt)
    assert hi[0] == 0.0 and lo[1] == 0.0 and lo[0] < 0.0 < hi[1]


def _drive(a_max, v_max, dt, start=-2.0, gain=1.0, frames=300, dts=None):
    """A 6-joint arm whose Jacobian is the identity, its third joint commanded at 100 rad/s
    towards its upper limit (2.5 rad, margin 0.02 rad) from rest at ``start``; the joint
    integrated exactly (``gain`` times the commanded travel per frame). The commands, the
    positions and the frame intervals."""
    n = 6
    cmd = JointCommand(np.full(n, -2.5), np.full(n, 2.5), np.full(n, v_max), np.full(n, a_max),
                       np.full(n, 1e9), null_gain=0.0)
    q, twist = np.zeros(n), np.zeros(n)
    q[2], twist[2] = start, 100.0
    vs, qs, steps = [], [], []
    for k in range(frames):
        h = dt if dts is None else dts[k % len(dts)]
        v = cmd(np.eye(n), twist, q, h, dt_prev=steps[-1] if steps else h)
        q = q + gain * v * h
        vs.append(v)
        qs.append(q.copy())
        steps.append(h)
    return np.array(vs), np.array(qs), np.array(steps)


@pytest.mark.parametrize("a_max,v_max,dt", [(10.0, 3.0, 1 / 30), (2.0, 3.0, 1 / 30),
                                            (15.0, 2.61, 0.02), (7.5, 2.175, 1 / 30),
                                            (20.0, 2.61, 0.002)])
def test_a_joint_driven_at_full_speed_stops_at_its_margin_as_early_as_it_can(a_max, v_max, dt):
    """Never past the margin, never beyond the acceleration limit on any frame, at rest on
    the margin at the end, and there within two frames of the fewest the limits allow."""
    vs, qs, _ = _drive(a_max, v_max, dt, frames=int(4.0 / dt))
    margin = 2.5 - 0.02
    dv = np.diff(np.vstack([np.zeros(6), vs]), axis=0)
    assert np.all(np.abs(dv) <= a_max * dt * (1 + 1e-9))
    assert np.all(np.abs(vs) <= v_max * (1 + 1e-12))
    assert np.all(qs[:, 2] <= margin + 1e-9)
    assert qs[-1, 2] == pytest.approx(margin, abs=1e-9) and vs[-1, 2] == pytest.approx(0.0)
    arrived = int(np.argmax(qs[:, 2] >= margin - 1e-6)) + 1
    fewest = fastest_arrival_frames(margin + 2.0, v_max, a_max, dt)
    assert fewest <= arrived <= fewest + 2
    np.testing.assert_allclose(np.delete(vs, 2, axis=1), 0.0, atol=1e-12)


def test_with_varying_frame_times_and_a_lagging_model_the_acceleration_limit_holds():
    """Frames of 32 and 34 ms in turn (each bound assumes the next frames as long as this
    one), alone and with the joint moving 5 % more than commanded: the acceleration limit
    holds on every frame; the margin is passed by less than 1 mrad with exact travel, and the
    limit (0.02 rad further) never."""
    for gain, past in ((1.0, 1e-3), (1.05, 0.02)):
        vs, qs, steps = _drive(10.0, 2.61, 1 / 30, gain=gain, frames=200, dts=(0.032, 0.034))
        dv = np.diff(np.vstack([np.zeros(6), vs]), axis=0)
        since = np.concatenate([steps[:1], steps[:-1]])  # each change over the time since
        assert np.all(np.abs(dv[:, 2]) <= 10.0 * since * (1 + 1e-9))
        assert np.max(qs[:, 2]) <= 2.5 - 0.02 + past
