"""Evaluating a path against its problem's constraints: the sampled margins, the objective g*,
and the certificate, each constraint polynomial's exact minimum on [0, 1].

g* is the smallest margin over constraints and samples of w, each divided by its unit scale
(:func:`~vs_mujoco.planning.constraint.unit_scale`: 100 px; 0.1 m): dimensionless, > 0 iff
every margin holds. A path is certified when every polynomial's exact minimum on [0, 1]
(:func:`poly_min`) is positive.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import Chebyshev
from scipy.optimize import minimize_scalar

from vs_mujoco.geometry.path import PolynomialPath, chebyshev_w
from vs_mujoco.planning.constraint import unit_scale
from vs_mujoco.planning.plan import ConstraintResult
from vs_mujoco.planning.problem import Problem
from vs_mujoco.planning.terms import PathTerms, Term, path_terms

__all__ = ["GRID", "build_terms", "constraint_polynomials", "evaluate", "g_star", "margins",
           "poly_min"]

GRID = 201  # samples for the reported margins


def _chebyshev(p: Chebyshev | float) -> Chebyshev:
    """A constraint polynomial as a Chebyshev polynomial on [0, 1] (constants included)."""
    return p if isinstance(p, Chebyshev) else Chebyshev([p], domain=[0, 1])


def build_terms(path: PolynomialPath, prob: Problem,
                w: Term) -> tuple[dict[str, Term], PathTerms[Term]]:
    """The constraint polynomials (or their values at w) and the path's terms.

    Args:
        w: a numpy array of abscissae (values) or :func:`chebyshev_w` (exact polynomials).

    Returns:
        (polys, terms): ``polys`` maps constraint polynomial name -> polynomial (must be > 0),
        from every constraint of ``prob.constraints``; ``terms`` is :func:`path_terms` of
        ``prob.model``.
    """
    terms = path_terms(path, prob.model, w)
    polys: dict[str, Term] = {}
    for c in prob.constraints:
        polys.update(c.polynomials(terms))
    return polys, terms


def margins(path: PolynomialPath, prob: Problem,
            w: np.ndarray) -> dict[str, tuple[np.ndarray, str]]:
    """Geometric margins on the samples ``w`` (N,): name -> (values (N,), unit). >= 0 is
    satisfied."""
    terms = path_terms(path, prob.model, w)
    return {c.name: (c.margin(terms), c.unit) for c in prob.constraints}


def g_star(path: PolynomialPath, prob: Problem, w: np.ndarray) -> float:
    """The objective on the samples ``w`` (dimensionless; > 0 iff every margin holds)."""
    vals = [np.min(v) / unit_scale(u) for v, u in margins(path, prob, w).values()]
    out = float(np.min(vals))
    return out if np.isfinite(out) else -1e6


def poly_min(p: Chebyshev, n_grid: int | None = None) -> tuple[float, float]:
    """Minimum of a polynomial over [0, 1] and where it lies: a Chebyshev-spaced grid of
    4 (degree + 1) points (denser than the polynomial's oscillations), each grid minimum refined
    by bounded Brent search between its neighbours, plus the end points.

    Returns:
        (minimum value, w in [0, 1] where it is reached).
    """
    deg = max(p.degree(), 1)
    n = n_grid or 4 * (deg + 1) + 8
    w = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    v = p(w)
    best = (float(v.min()), float(w[np.argmin(v)]))
    loc = np.flatnonzero((v[1:-1] <= v[:-2]) & (v[1:-1] <= v[2:])) + 1
    for i in loc[np.argsort(v[loc])][:8]:
        r = minimize_scalar(p, bounds=(w[i - 1], w[i + 1]), method="bounded",
                            options={"xatol": 1e-12})
        if r.fun < best[0]:
            best = (float(r.fun), float(r.x))
    return best


def constraint_polynomials(path: PolynomialPath, prob: Problem) -> dict[str, Chebyshev]:
    """The exact constraint polynomials of ``path`` (Chebyshev basis on [0, 1]), by name."""
    polys, _ = build_terms(path, prob, chebyshev_w())
    return {k: _chebyshev(v) for k, v in polys.items()}


def evaluate(path: PolynomialPath, prob: Problem, certify: bool = True,
             grid: int = GRID) -> tuple[float, list[ConstraintResult]]:
    """g* and every constraint's minima (sampled margins; exact polynomial minima).

    Args:
        certify: also give each constraint polynomial's exact minimum.
        grid: samples of w in [0, 1] for the margins.

    Returns:
        (g*, results): first one result per constraint (its margin), then one per polynomial,
        named ``"<polynomial> (polynomial)"``, with its constraint's margin and its minimum.
    """
    w = np.linspace(0.0, 1.0, grid)
    terms = path_terms(path, prob.model, w)
    ms = [(c, c.margin(terms)) for c in prob.constraints]
    results = []
    for c, v in ms:
        i = int(np.argmin(v))
        results.append(ConstraintResult(c.name, c.unit, float(v[i]), float(w[i])))
    if certify:
        exact = path_terms(path, prob.model, chebyshev_w())
        for c, v in ms:
            i = int(np.argmin(v))
            for name, p in c.polynomials(exact).items():
                pm, pw = poly_min(_chebyshev(p))
                results.append(ConstraintResult(f"{name} (polynomial)", c.unit, float(v[i]),
                                                float(w[i]), pm, pw))
    g = float(min(r.margin_min / unit_scale(r.unit) for r in results if r.poly_min is None))
    return g, results
