"""Bounds on the joint command: the position bounds that brake ahead of a joint's margin, and
the interval arithmetic of the command's scaling factors.

* :func:`stopping_speed`: the largest speed from which a joint, commanded a piecewise-constant
  velocity for ``dt`` per frame and changing it by at most ``a_max dt`` per frame, still stops
  within a distance (the discrete form of ``v <= sqrt(2 a_max d)``).
* :func:`position_bounds`: the joint velocities [rad/s] the position margins allow for the
  next command, never tighter than what the acceleration window can reach (so the two are
  always jointly feasible).
* :func:`alpha_bounds`, :func:`intersect`: the factors alpha with ``lo <= alpha qd <= hi``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["alpha_bounds", "intersect", "position_bounds", "stopping_speed"]


def stopping_speed(distance: np.ndarray, a_max: np.ndarray, dt: float) -> np.ndarray:
    """The largest v >= 0 (n,) [rad/s] such that the commands v, v - a dt, v - 2 a dt, ...
    (each held dt s, the last positive one followed by 0) travel at most ``distance`` (n,)
    [rad] in all (0 where the distance is not positive).

    With c = v / (a dt) and m = floor(c), the travel is ``a dt^2 ((m + 1) c - m (m + 1) / 2)``,
    increasing and piecewise linear in c; the inverse at x = distance / (a dt^2) takes the m
    with ``m (m + 1) / 2 <= x < (m + 1) (m + 2) / 2``. For m = 0 it is distance / dt (the
    joint reaches the margin in one frame and stops); as dt -> 0 it tends to
    ``sqrt(2 a_max distance)``.

    Args:
        distance: to the margin [rad] (n,), along the direction of motion.
        a_max: acceleration limits [rad/s^2] (n,), > 0.
        dt: the period of the commands [s], > 0.
    """
    unit = np.asarray(a_max, dtype=float) * dt * dt
    x = np.maximum(np.asarray(distance, dtype=float), 0.0) / unit
    m = np.floor(0.5 * (np.sqrt(8.0 * x + 1.0) - 1.0))
    # rounding at the boundaries: keep m(m+1)/2 <= x (both pieces agree there)
    m = np.where(0.5 * m * (m + 1.0) > x, m - 1.0, m)
    m = np.where(0.5 * (m + 1.0) * (m + 2.0) <= x, m + 1.0, m)
    c = (x + 0.5 * m * (m + 1.0)) / (m + 1.0)
    return c * np.asarray(a_max, dtype=float) * dt


def position_bounds(q: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray, margin: float,
                    a_max: np.ndarray, dt: float, prev_v: np.ndarray, dt_prev: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The (lo, hi) joint velocities [rad/s] (n,) the position margins allow for the command
    held for the next ``dt`` s at the joint positions ``q`` (n,) [rad].

    ``hi`` is the :func:`stopping_speed` towards ``q_upper - margin`` (the joint can still stop
    there with the acceleration limits ``a_max`` (n,) [rad/s^2] at this period), ``lo`` minus
    that towards ``q_lower + margin``; a joint at or past its margin may stand still (0 stays
    inside). Neither is tighter than the acceleration window
    ``prev_v -+ a_max dt_prev`` (``prev_v`` (n,) the previous command [rad/s], ``dt_prev`` [s]
    since it) reaches: where the joint is closer to its margin than it can stop from
    (the arm moved more than commanded), the bound is the hardest braking allowed, and the
    acceleration limit holds.
    """
    n = len(q)
    both = stopping_speed(np.concatenate([q_upper - margin - q, q - (q_lower + margin)]),
                          np.concatenate([a_max, a_max]), dt)
    hi, lo = both[:n], -both[n:]
    reach = a_max * dt_prev
    return np.minimum(lo, prev_v + reach), np.maximum(hi, prev_v - reach)


def alpha_bounds(qd: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, float]]:
    """The factors alpha with ``lo <= alpha qd <= hi`` on every joint ((n,) each), as one
    interval (lo, hi) in a list (to chain with other bounds in :func:`intersect`): joint by
    joint ``(lo / qd, hi / qd)`` (swapped where qd < 0), and where qd's entry is zero
    (below 1e-15) [0, 1] if 0 lies in [lo, hi], else nothing (inf, -inf); intersected over
    the joints. (Scalar arithmetic: for n of 6 or 7 faster than array operations.)"""
    low, high = -math.inf, math.inf
    for v, a, b in zip(*(np.asarray(x, dtype=float).tolist() for x in (qd, lo, hi)),
                       strict=True):
        if -1e-15 < v < 1e-15:
            if not a <= 0.0 <= b:
                return [(math.inf, -math.inf)]
            x, y = 0.0, 1.0
        elif v > 0:
            x, y = a / v, b / v
        else:
            x, y = b / v, a / v
        if x > low:
            low = x
        if y < high:
            high = y
    return [(low, high)]


def intersect(bounds: list[tuple[float, float]]) -> tuple[float, float]:
    """The intersection (lo, hi) of the intervals ``bounds`` (empty where lo > hi)."""
    return max(b[0] for b in bounds), min(b[1] for b in bounds)
