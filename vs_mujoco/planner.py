"""Polynomial path planning with depth, obstacle, field-of-view and occlusion constraints
(the paper's Sections 4.1-4.2).

Every constraint is a polynomial in the path abscissa w that must stay positive on [0, 1]
(eq. 44). They are built with + - * from the path's q(w) and t(w) (:mod:`vs_mujoco.path`):
as exact ``numpy.polynomial.Chebyshev`` polynomials on [0, 1] (the products are convolutions
in the Chebyshev basis, well conditioned where the paper's monomial coefficients reach 1e35),
or, by the very same code, as values at sample points.

Corrections to the paper (../shared/notes/seed-math.md, checked in tests/test_planner.py):

* |q(w)| != 1. With ``Q = |q(w)|^2`` (degree 2 sigma) the camera-frame centre and normal built
  from eq. (25) are ``Q x`` and ``Q n``; the radius terms are scaled to match (``r Q``,
  ``r^2 Q^2``), so each polynomial is a positive multiple of the true-geometry condition:
  depth ``g1 = Q (z_o - r - margin)``, circle conic ``k = Q^4 delta^2 K(eq. 7)``, sphere conic
  ``k = -Q^2 K(eq. 9)`` (sign flipped to the positive-definite convention), and the obstacle
  ``g2 = |l - t(w)|^2 - S^2`` needs no rotation at all.
* Field of view: the true image box (principal point where it is, not at the centre, eq. 36)
  shrunk by ``fov_margin_px``, and with each ``g5..g8 = g_d^3 ((zeta - Xbar)^2 - mu20)`` the
  sign condition ``h5..h8`` (the centroid on the right side of the border) and ``g_d > 0`` (a
  real ellipse), without which g5 > 0 also holds for an ellipse entirely outside the image.
* Sphere occlusion, exact (``occlusion = "exact"``): the images of two spheres are disjoint
  iff the angle between the centre rays exceeds the sum of the half-angles of their cones:
  ``s < 0 or P1 P2 - s^2 > 0`` with ``s = o1.o2 + r1 r2`` and ``Pi = |oi|^2 - ri^2``
  (degree 24 for sigma = tau = 2). The polynomial certified is ``P1 P2 - s^2`` (sufficient; and
  necessary when s > 0, i.e. centre rays less than 90 degrees apart, always so for targets in
  one image). The pixel margin ``occlusion_margin_px`` is checked on the samples. The paper's
  eq. (47) (necessary, not sufficient) is offered as ``occlusion = "paper"``, on samples only.

The objective. Each constraint also has a geometric margin in its own unit (px in the image,
m in space), computed on a dense grid of w. ``g*`` is the smallest margin over constraints and
w, each divided by its unit scale (100 px; 0.1 m): dimensionless, > 0 iff every margin holds.
The free coefficients (b, d) are chosen by Nelder-Mead to raise g* up to ``g_star_target``,
minus ``LENGTH_WEIGHT`` per chord length of path beyond the straight one (both keep the path
close to the straight one: the paper maximises g* alone), with random restarts while g*
stays below ``g_star_margin``. A plan is
feasible when g* > ``g_star_margin`` on the grid *and* every polynomial's exact minimum on
[0, 1] is positive (:func:`poly_min`).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import Chebyshev
from scipy.optimize import minimize, minimize_scalar

from .camera import Intrinsics
from .config import MAX_SEGMENTS, PlannerConfig
from .exceptions import PlanInfeasibleError, ProjectionError
from .features import FeatureLayout
from .path import PolynomialPath, chebyshev_w, scaled_rotation_transpose_apply
from .primitives import Circle, Obstacle, Target
from .projection import sphere_cone_gap
from .targets import default_layout, project_targets, stacked_features

PX_SCALE = 100.0
M_SCALE = 0.1
INVALID_PX = -1e3  # margin given where the image is not a real ellipse
GRID = 201  # samples for the reported margins
OPT_GRID = 61  # samples while optimising (the result is re-checked on GRID and certified)
#: objective penalty per chord length of extra path (keeps the planned path short).
LENGTH_WEIGHT = 0.05


@dataclass(frozen=True)
class ConstraintResult:
    """One constraint of a plan.

    Attributes:
        name: ``"<target>.<what>"``, ``"obstacle<j>"`` or ``"<a>|<b>.occlusion"``.
        unit: of the margin, ``"px"`` or ``"m"``.
        margin_min: smallest geometric margin on the grid (in ``unit``), and ``w_margin`` where.
        poly_min: exact minimum on [0, 1] of its polynomial (None if sampled only), and
            ``w_poly`` where; its scale is arbitrary, only its sign matters.
    """

    name: str
    unit: str
    margin_min: float
    w_margin: float
    poly_min: float | None = None
    w_poly: float | None = None

    @property
    def ok(self) -> bool:
        return self.margin_min >= 0 and (self.poly_min is None or self.poly_min > 0)

    def to_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "margin_min": self.margin_min,
                "w_margin_min": self.w_margin, "poly_min": self.poly_min,
                "w_poly_min": self.w_poly, "ok": self.ok}


@dataclass
class Plan:
    """A planned camera path and its evaluation.

    Attributes:
        path: the polynomial path (b, d, ends).
        g_star: the objective (see the module docstring); > 0 iff every margin holds.
        feasible: g* > g_star_margin and every polynomial certified positive.
        constraints: per constraint, its minima.
        length_m: arc length of t(w) [m].
        num_seg: round(length / segment_length) (Sect. 4.3), at least 1.
        w: (num_seg + 1,) segment ends i / num_seg.
        poses: (num_seg + 1, 4, 4) camera poses in F0 at the segment ends (q normalised).
        features: (num_seg + 1, F) planned features s_i* (normalised, estimated K).
        layout: their layout.
        planning_time_s: wall time of :func:`plan_path`.
        evaluations: objective evaluations.
    """

    path: PolynomialPath
    g_star: float
    feasible: bool
    constraints: list[ConstraintResult]
    length_m: float
    num_seg: int
    w: np.ndarray
    poses: np.ndarray
    features: np.ndarray
    layout: FeatureLayout
    planning_time_s: float
    evaluations: int
    straight_line: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def binding(self) -> list[ConstraintResult]:
        """Violated constraints (or, if none, the tightest three)."""
        bad = [c for c in self.constraints if not c.ok]
        if bad:
            return bad
        return sorted(self.constraints, key=lambda c: c.margin_min / _unit_scale(c.unit))[:3]

    def infeasibility(self) -> str:
        """Why the plan is not feasible: g*, the binding constraints, the notes."""
        worst = ", ".join(f"{c.name} ({c.margin_min:.3g} {c.unit} at w = {c.w_margin:.2f})"
                          for c in self.binding)
        return (f"no feasible path (g* = {self.g_star:.3g}); binding: {worst}"
                + "".join(f"; {n}" for n in self.notes))

    def to_dict(self, intr: Intrinsics) -> dict:
        """The plan.json record (planned features in px of ``intr``)."""
        return {
            "sigma": self.path.sigma, "tau": self.path.tau, "straight_line": self.straight_line,
            "b": self.path.b, "d": self.path.d, "g_star": self.g_star, "feasible": self.feasible,
            "constraints": [c.to_dict() for c in self.constraints],
            "binding": [c.name for c in self.binding],
            "path_length_m": self.length_m, "path_length_cm": 100 * self.length_m,
            "num_seg": self.num_seg, "planning_time_s": self.planning_time_s,
            "evaluations": self.evaluations, "feature_names": list(self.layout.names),
            "segments": [{"w": float(w), "T_initial_camera": T,
                          "features_px": self.layout.to_pixels(s, intr)}
                         for w, T, s in zip(self.w, self.poses, self.features, strict=True)],
            "notes": self.notes,
        }


def _unit_scale(unit: str) -> float:
    return PX_SCALE if unit == "px" else M_SCALE


@dataclass(frozen=True)
class Problem:
    """What the planner needs: model and obstacles in F0, the estimated intrinsics, settings."""

    model: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...]
    intr: Intrinsics
    config: PlannerConfig

    def box(self) -> tuple[float, float, float, float]:
        """Normalised image box shrunk by the margin: (left, right, top, bottom)."""
        m, k = self.config.fov_margin_px, self.intr
        return ((-0.5 + m - k.cx) / k.fx, (k.width - 0.5 - m - k.cx) / k.fx,
                (-0.5 + m - k.cy) / k.fy, (k.height - 0.5 - m - k.cy) / k.fy)


def _sq(v):
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _conic(g: Target, x, n, Q):
    """Scaled conic (k0..k5) of a target from the scaled camera-frame centre x = Q x_c and
    normal n = Q n_c (circle) -- positive-definite convention."""
    if isinstance(g, Circle):
        dl = _dot(n, x)
        D = _sq(x) - g.radius**2 * Q * Q
        nx, ny, nz = n
        xo, yo, zo = x
        return (nx * nx * D + dl * dl - 2.0 * nx * dl * xo,
                ny * ny * D + dl * dl - 2.0 * ny * dl * yo,
                nx * ny * D - dl * (ny * xo + nx * yo),
                nx * nz * D - dl * (nz * xo + nx * zo),
                ny * nz * D - dl * (nz * yo + ny * zo),
                nz * nz * D + dl * dl - 2.0 * nz * dl * zo)
    r2 = g.radius**2 * Q
    xo, yo, zo = x
    return (yo * yo + zo * zo - r2 * Q, xo * xo + zo * zo - r2 * Q, -(xo * yo), -(xo * zo),
            -(yo * zo), xo * xo + yo * yo - r2 * Q)


def _ellipse_terms(k):
    """g_d, Nx, Ny, V: Xbar = Nx/g_d, Ybar = Ny/g_d, (mu20, mu11, mu02) = (k1, -k2, k0) V/g_d^3."""
    k0, k1, k2, k3, k4, k5 = k
    gd = k0 * k1 - k2 * k2
    Nx = k2 * k4 - k1 * k3
    Ny = k2 * k3 - k0 * k4
    V = k0 * Nx * Nx + 2.0 * k2 * Nx * Ny + k1 * Ny * Ny - k5 * gd * gd
    return gd, Nx, Ny, V


def build_terms(path: PolynomialPath, prob: Problem, w):
    """The constraint polynomials (or their values at w) and the per-target pieces.

    Args:
        w: a numpy array of abscissae (values) or :func:`chebyshev_w` (exact polynomials).

    Returns:
        (polys, pieces): ``polys`` maps constraint name -> polynomial (must be > 0);
        ``pieces`` holds Q, the scaled centres, conics and ellipse terms per target.
    """
    q = path.q(w)
    t = path.t(w)
    Q = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    L, R, T, B = prob.box()
    dm = prob.config.depth_margin
    polys, pieces = {}, {"Q": Q, "t": t, "targets": []}
    for g in prob.model:
        x = scaled_rotation_transpose_apply(q, [g.center[i] - t[i] for i in range(3)])
        n = scaled_rotation_transpose_apply(q, list(g.normal)) if isinstance(g, Circle) else None
        k = _conic(g, x, n, Q)
        gd, Nx, Ny, V = _ellipse_terms(k)
        pieces["targets"].append({"x": x, "k": k, "gd": gd, "Nx": Nx, "Ny": Ny, "V": V})
        nm = g.name
        polys[f"{nm}.depth"] = x[2] - (g.radius + dm) * Q
        polys[f"{nm}.ellipse"] = gd
        polys[f"{nm}.fov_right"] = gd * (R * gd - Nx) * (R * gd - Nx) - k[1] * V
        polys[f"{nm}.fov_right_side"] = R * gd - Nx
        polys[f"{nm}.fov_left"] = gd * (Nx - L * gd) * (Nx - L * gd) - k[1] * V
        polys[f"{nm}.fov_left_side"] = Nx - L * gd
        polys[f"{nm}.fov_bottom"] = gd * (B * gd - Ny) * (B * gd - Ny) - k[0] * V
        polys[f"{nm}.fov_bottom_side"] = B * gd - Ny
        polys[f"{nm}.fov_top"] = gd * (Ny - T * gd) * (Ny - T * gd) - k[0] * V
        polys[f"{nm}.fov_top_side"] = Ny - T * gd
    for j, o in enumerate(prob.obstacles):
        dlt = [o.center[i] - t[i] for i in range(3)]
        polys[f"obstacle{j}"] = _sq(dlt) - o.safe_distance**2 + 0.0 * Q
    if prob.config.occlusion == "exact":
        for (i, a), (j, b) in _pairs(prob.model, "sphere"):
            xa, xb = pieces["targets"][i]["x"], pieces["targets"][j]["x"]
            s = _dot(xa, xb) + a.radius * b.radius * Q * Q
            Pa = _sq(xa) - a.radius**2 * Q * Q
            Pb = _sq(xb) - b.radius**2 * Q * Q
            polys[f"{a.name}|{b.name}.occlusion"] = Pa * Pb - s * s
    return polys, pieces


def _pairs(model, kind):
    idx = [(i, g) for i, g in enumerate(model) if g.kind == kind]
    return [(idx[u], idx[v]) for u in range(len(idx)) for v in range(u)]


def margins(path: PolynomialPath, prob: Problem,
            w: np.ndarray) -> dict[str, tuple[np.ndarray, str]]:
    """Geometric margins on the samples ``w``: name -> (values (N,), unit). >= 0 is satisfied."""
    polys, pieces = build_terms(path, prob, w)
    intr, cfg = prob.intr, prob.config
    Q = pieces["Q"]
    L, R, T, B = prob.box()
    out = {}
    ells = []
    with np.errstate(all="ignore"):
        for g, p in zip(prob.model, pieces["targets"], strict=True):
            nm = g.name
            out[f"{nm}.depth"] = (polys[f"{nm}.depth"] / Q, "m")
            gd = p["gd"]
            valid = gd > 0
            X, Y = p["Nx"] / gd, p["Ny"] / gd
            m20, m11, m02 = (p["k"][1] * p["V"] / gd**3, -p["k"][2] * p["V"] / gd**3,
                             p["k"][0] * p["V"] / gd**3)
            valid &= (m20 > 0) & (m02 > 0)
            sx, sy = np.sqrt(np.where(valid, m20, 1.0)), np.sqrt(np.where(valid, m02, 1.0))
            fov = np.minimum.reduce([intr.fx * (R - X - sx), intr.fx * (X - sx - L),
                                     intr.fy * (B - Y - sy), intr.fy * (Y - sy - T)])
            out[f"{nm}.fov"] = (np.where(valid, fov, INVALID_PX), "px")
            ells.append((X, Y, m20, m11, m02, valid))
        for j, o in enumerate(prob.obstacles):
            dist = np.sqrt(_sq([o.center[i] - pieces["t"][i] for i in range(3)]))
            out[f"obstacle{j}"] = (dist - o.safe_distance + 0.0 * w, "m")
        f = np.sqrt(intr.fx * intr.fy)
        if cfg.occlusion == "exact":
            for (i, a), (j, b) in _pairs(prob.model, "sphere"):
                gap = sphere_cone_gap(np.array(pieces["targets"][i]["x"]) / Q, a.radius,
                                      np.array(pieces["targets"][j]["x"]) / Q, b.radius)
                out[f"{a.name}|{b.name}.occlusion"] = (f * gap - cfg.occlusion_margin_px, "px")
        pair_kinds = (["sphere"] if cfg.occlusion == "paper" else []) + (
            ["circle"] if cfg.circle_separation else [])
        for kind in pair_kinds:
            for (i, a), (j, b) in _pairs(prob.model, kind):
                out[f"{a.name}|{b.name}.separation"] = (
                    _eq47_gap_px(ells[i], ells[j], intr) - cfg.occlusion_margin_px, "px")
    return out


def _eq47_gap_px(e1, e2, intr: Intrinsics) -> np.ndarray:
    """The paper's eq. (47): centre distance minus the two centre-to-boundary distances along
    the centre line [px] (necessary, not sufficient, for disjoint ellipses)."""
    X1, Y1, a1, b1, c1, v1 = e1
    X2, Y2, a2, b2, c2, v2 = e2
    dx, dy = intr.fx * (X2 - X1), intr.fy * (Y2 - Y1)
    dist = np.hypot(dx, dy)
    ux, uy = dx / dist, dy / dist

    def reach(a, b, c):  # 1 / sqrt(u^T S^-1 u), S the px shape matrix
        A, Bm, C = a * intr.fx**2, b * intr.fx * intr.fy, c * intr.fy**2
        det = A * C - Bm * Bm
        return 1.0 / np.sqrt((C * ux * ux - 2 * Bm * ux * uy + A * uy * uy) / det)

    return np.where(v1 & v2, dist - reach(a1, b1, c1) - reach(a2, b2, c2), INVALID_PX)


def g_star(path: PolynomialPath, prob: Problem, w: np.ndarray) -> float:
    """The objective on the samples ``w`` (dimensionless; > 0 iff every margin holds)."""
    vals = [np.min(v) / _unit_scale(u) for v, u in margins(path, prob, w).values()]
    out = float(np.min(vals))
    return out if np.isfinite(out) else -1e6


def poly_min(p: Chebyshev, n_grid: int | None = None) -> tuple[float, float]:
    """Minimum of a polynomial over [0, 1] and where it lies: a Chebyshev-spaced grid of
    4 (degree + 1) points (denser than the polynomial's oscillations), each grid minimum refined
    by bounded Brent search between its neighbours, plus the end points."""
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
    """The exact constraint polynomials of ``path`` (Chebyshev basis on [0, 1])."""
    polys, _ = build_terms(path, prob, chebyshev_w())
    return {k: (v if isinstance(v, Chebyshev) else Chebyshev([v], domain=[0, 1]))
            for k, v in polys.items()}


def evaluate(path: PolynomialPath, prob: Problem, certify: bool = True,
             grid: int = GRID) -> tuple[float, list[ConstraintResult]]:
    """g* and every constraint's minima (sampled margins; exact polynomial minima)."""
    w = np.linspace(0.0, 1.0, grid)
    ms = margins(path, prob, w)
    polys = constraint_polynomials(path, prob) if certify else {}
    results = []
    for name, (v, unit) in ms.items():
        i = int(np.argmin(v))
        results.append(ConstraintResult(name, unit, float(v[i]), float(w[i])))
    for name, p in polys.items():
        pm, pw = poly_min(p)
        m, unit = ms[_margin_of(name)]
        i = int(np.argmin(m))
        results.append(ConstraintResult(f"{name} (polynomial)", unit, float(m[i]), float(w[i]),
                                        pm, pw))
    g = float(min(r.margin_min / _unit_scale(r.unit) for r in results if r.poly_min is None))
    return g, results


def _margin_of(poly_name: str) -> str:
    """The sampled margin a constraint polynomial stands for."""
    target, _, what = poly_name.rpartition(".")
    if what.startswith("fov") or what == "ellipse":
        return f"{target}.fov"
    return poly_name


def plan_path(T_end: np.ndarray, prob: Problem, rng: np.random.Generator | None = None,
              segment_length: float | None = None) -> Plan:
    """Plan the camera path from F0 to ``T_end`` (4, 4; the estimated displacement).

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

    def objective(x):
        nonlocal n_eval
        n_eval += 1
        p = base.with_free(x)
        extra = np.sum(np.linalg.norm(np.diff(np.stack(p.t(w), axis=1), axis=0), axis=1))
        return (-min(g_star(p, prob, w), cfg.g_star_target)
                + LENGTH_WEIGHT * (extra / chord - 1.0))

    nb, nd = 4 * (sigma - 1), 3 * (tau - 1)
    steps = np.concatenate([np.full(nb, 0.2), np.full(nd, 0.1)])
    best_x, best_f = np.zeros(nb + nd), objective(np.zeros(nb + nd))
    starts = [np.zeros(nb + nd)] + [rng.normal(0, 1, nb + nd) * steps
                                    for _ in range(cfg.max_restarts)]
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
    feasible = g > cfg.g_star_margin and all(r.ok for r in results)
    return _finish(path, prob, g, feasible, results, t0, n_eval, cfg.straight_line,
                   segment_length or cfg.segment_length)


def evaluate_path(path: PolynomialPath, prob: Problem,
                  segment_length: float | None = None) -> Plan:
    """A given path (e.g. the straight one, b = d = 0) evaluated as a :class:`Plan`."""
    t0 = time.perf_counter()
    g, results = evaluate(path, prob)
    feasible = g > prob.config.g_star_margin and all(r.ok for r in results)
    return _finish(path, prob, g, feasible, results, t0, 0, path.tau == 1,
                   segment_length or prob.config.segment_length)


def _finish(path, prob, g, feasible, results, t0, n_eval, straight, seg_len) -> Plan:
    length = path.length()
    if not length / seg_len <= MAX_SEGMENTS:
        raise PlanInfeasibleError(f"the {length:.4g} m path would be cut into "
                                  f"{length / seg_len:.3g} segments of {seg_len:g} m, more "
                                  f"than {MAX_SEGMENTS}; use a longer planner.segment_length")
    num_seg = max(1, int(round(length / seg_len)))
    ws = np.arange(num_seg + 1) / num_seg
    poses = path.poses(ws)
    layout = default_layout(prob.model)
    feats = np.full((len(poses), layout.size), np.nan)
    for i, T in enumerate(poses):
        # a target with no image there (only on an infeasible path) leaves NaN
        with contextlib.suppress(ProjectionError):
            feats[i] = stacked_features(project_targets(prob.model, T), layout)[0]
    notes = []
    if prob.config.occlusion == "paper":
        notes.append("occlusion = paper: eq. (47), necessary but not sufficient, sampled only")
    return Plan(path, g, feasible, results, length, num_seg, ws, poses, feats, layout,
                time.perf_counter() - t0, n_eval, straight, notes)


def require_feasible(plan: Plan) -> Plan:
    """The plan, or PlanInfeasibleError naming the binding constraints."""
    if not plan.feasible:
        raise PlanInfeasibleError(plan.infeasibility())
    return plan
