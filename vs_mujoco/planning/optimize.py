"""Choosing the path: the free coefficients (b, d) by Nelder-Mead on g*, with random restarts.

The objective raises g* (:func:`~vs_mujoco.planning.certify.g_star`, on ``OPT_GRID`` samples)
up to ``g_star_target``, minus ``LENGTH_WEIGHT`` per chord length of path beyond the straight
one (both keep the path close to the straight one: the paper maximises g* alone), with random
restarts while g* stays below ``g_star_margin``. The result is re-checked on ``GRID`` samples
and certified (:func:`~vs_mujoco.planning.certify.evaluate`).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.planning.certify import evaluate, g_star
from vs_mujoco.planning.plan import Plan, finish
from vs_mujoco.planning.problem import Problem

__all__ = ["LENGTH_WEIGHT", "OPT_GRID", "evaluate_path", "plan_path"]

OPT_GRID = 61  # samples while optimising (the result is re-checked on GRID and certified)
#: objective penalty per chord length of extra path (keeps the planned path short).
LENGTH_WEIGHT = 0.05


def plan_path(T_end: np.ndarray, prob: Problem, rng: np.random.Generator | None = None,
              segment_length: float | None = None, random_first: bool = False) -> Plan:
    """Plan the camera path from F0 to ``T_end`` (4, 4; the estimated displacement).

    Args:
        rng: draws the restarts (default: seed 0).
        segment_length: path length per segment [m] (default: the planner's).
        random_first: start from a random (b, d) drawn by ``rng`` instead of the straight
            path (to find another feasible path: the arm could not follow the first).

    Returns a :class:`Plan`, feasible or not (``plan.feasible``, ``plan.binding``).
    """
    t0 = time.perf_counter()
    cfg = prob.config
    rng = rng if rng is not None else np.random.default_rng(0)
    sigma, tau = cfg.sigma, (1 if cfg.straight_line else cfg.tau)
    base = PolynomialPath(T_end, sigma, tau)
    w = np.linspace(0.0, 1.0, OPT_GRID)
    n_eval = 0

    chord = max(float(np.linalg.norm(T_end[:3, 3])), 1e-3)

    def objective(x: np.ndarray) -> float:
        nonlocal n_eval
        n_eval += 1
        p = base.with_free(x)
        extra = np.sum(np.linalg.norm(np.diff(np.stack(p.t(w), axis=1), axis=0), axis=1))
        return (-min(g_star(p, prob, w), cfg.g_star_target)
                + LENGTH_WEIGHT * (extra / chord - 1.0))

    nb, nd = 4 * (sigma - 1), 3 * (tau - 1)
    steps = np.concatenate([np.full(nb, 0.2), np.full(nd, 0.1)])
    first = rng.normal(0, 1, nb + nd) * steps if random_first else np.zeros(nb + nd)
    best_x, best_f = first, objective(first)
    starts = [first] + [rng.normal(0, 1, nb + nd) * steps for _ in range(cfg.max_restarts)]
    if nb + nd:
        for x0 in starts:
            if g_star(base.with_free(best_x), prob, w) > cfg.g_star_margin:
                break  # feasible: restarts only rescue a failed start
            simplex = np.vstack([x0] + [x0 + np.eye(nb + nd)[i] * steps[i]
                                        for i in range(nb + nd)])
            r = minimize(objective, x0, method="Nelder-Mead",
                         options={"initial_simplex": simplex, "maxfev": 200 * (nb + nd),
                                  "xatol": 1e-5, "fatol": 1e-6})
            if r.fun < best_f:
                best_x, best_f = r.x, r.fun
    path = base.with_free(best_x)
    g, results = evaluate(path, prob)
    return finish(path, prob, g, results, t0, n_eval, cfg.straight_line,
                  segment_length or cfg.segment_length)


def evaluate_path(path: PolynomialPath, prob: Problem,
                  segment_length: float | None = None) -> Plan:
    """A given path (e.g. the straight one, b = d = 0) evaluated as a :class:`Plan`."""
    t0 = time.perf_counter()
    g, results = evaluate(path, prob)
    return finish(path, prob, g, results, t0, 0, path.tau == 1,
                  segment_length or prob.config.segment_length)
