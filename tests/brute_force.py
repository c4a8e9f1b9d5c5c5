"""Independent references for the tests: brute-force projection and finite differences.

Nothing here uses the formulas under test: silhouettes are sampled in 3-D and projected point by
point; moments come from Green's theorem on the projected polygon; Jacobians from central
differences of a function under an exactly integrated camera motion.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def circle_points(center, normal, radius, n=4000):
    """(n, 3) points of a 3-D circle."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)[:, None]
    return center + radius * (np.cos(t) * u + np.sin(t) * v)


def sphere_silhouette_rays(center, radius, n=4000):
    """(n, 3) directions of the rays tangent to a sphere (angle asin(r/|o|) from the centre)."""
    o = np.asarray(center, float)
    d = o / np.linalg.norm(o)
    half = np.arcsin(radius / np.linalg.norm(o))
    u = np.cross(d, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(d, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)[:, None]
    return np.cos(half) * d + np.sin(half) * (np.cos(t) * u + np.sin(t) * v)


def project(P):
    """Pinhole projection X = x/z, Y = y/z of (n, 3) points or directions."""
    P = np.asarray(P, float)
    return P[:, :2] / P[:, 2:3]


def target_outlines_px(targets, T_wc, intr, n=4000):
    """Each target's outline (n, 2) [px, through ``intr``] from the camera at ``T_wc``
    (world), sampled in 3-D (circle points, sphere tangent rays) and projected one by one."""
    Ti = np.linalg.inv(T_wc)
    out = []
    for g in targets:
        c = Ti[:3, :3] @ g.center + Ti[:3, 3]
        P = (circle_points(c, Ti[:3, :3] @ g.normal, g.radius, n) if g.kind == "circle"
             else sphere_silhouette_rays(c, g.radius, n))
        out.append(intr.normalised_to_pixels(project(P)))
    return out


def polygon_signed_gap(A, B):
    """Signed gap between the convex hulls of two 2-D point sets (n, 2), (m, 2): the origin's
    signed distance to the hull of their Minkowski difference B - A (every a_i - b_j):
    > 0 the sets' distance, < 0 minus the smallest translation separating them. Brute force
    over the hull's edges (scipy's Qhull); uses no support function."""
    from scipy.spatial import ConvexHull

    D = (np.asarray(B, float)[:, None, :] - np.asarray(A, float)[None, :, :]).reshape(-1, 2)
    hull = ConvexHull(D)
    P = D[hull.vertices]  # counter-clockwise
    Q = np.roll(P, -1, axis=0)
    e = Q - P
    s = np.clip(np.einsum("ij,ij->i", -P, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
    dist = np.min(np.linalg.norm(P + s[:, None] * e, axis=1))
    inside = np.all(e[:, 0] * -P[:, 1] - e[:, 1] * -P[:, 0] >= 0)
    return -dist if inside else dist


def fit_conic(XY):
    """Least-squares conic through points: (6,) K0..K5 of eq. (6), unit norm (SVD)."""
    X, Y = XY[:, 0], XY[:, 1]
    A = np.stack([X * X, Y * Y, 2 * X * Y, 2 * X, 2 * Y, np.ones_like(X)], -1)
    return np.linalg.svd(A, full_matrices=False)[2][-1]


def polygon_moments(XY):
    """Area, centroid and 4 x normalised central moments of a closed polygon (Green)."""
    x, y = XY[:, 0], XY[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = 0.5 * cr.sum()
    cx = ((x + xn) * cr).sum() / (6 * a)
    cy = ((y + yn) * cr).sum() / (6 * a)
    ixx = ((x * x + x * xn + xn * xn) * cr).sum() / 12
    iyy = ((y * y + y * yn + yn * yn) * cr).sum() / 12
    ixy = ((x * yn + 2 * x * y + 2 * xn * yn + xn * y) * cr).sum() / 24
    a_abs = abs(a)
    s = np.sign(a)
    mu20 = 4 * (s * ixx / a_abs - cx * cx)
    mu02 = 4 * (s * iyy / a_abs - cy * cy)
    mu11 = 4 * (s * ixy / a_abs - cx * cy)
    return a_abs, cx, cy, mu20, mu11, mu02


def move_camera(twist, h):
    """Transform (R, t) of the camera after moving with body twist [v, w] for time h
    (exact: scipy rotation exponential, translation integrated by quadrature)."""
    v, w = np.asarray(twist[:3], float), np.asarray(twist[3:], float)
    ts = np.linspace(0, h, 201)
    Rs = Rotation.from_rotvec(np.outer(ts, w)).as_matrix()
    vel = Rs @ v
    # Simpson's rule on the world-frame velocity (exact enough for h ~ 1e-4).
    wts = np.ones(201)
    wts[1:-1:2], wts[2:-1:2] = 4, 2
    t = (wts[:, None] * vel).sum(0) * (ts[1] - ts[0]) / 3
    return Rs[-1], t


def central_difference(f, x, h=1e-6, richardson=False):
    """Central-difference Jacobian (F, n) of a vector function f: (n,) -> (F,) at x (n,).

    ``h`` is the step, a scalar or one per coordinate (n,). With ``richardson``, each column
    is extrapolated from the steps h and h/2, ``(4 D(h/2) - D(h)) / 3`` (error O(h^4)).
    This is the tests' one finite-difference helper; :func:`numeric_interaction` uses it for
    functions of a camera twist.
    """
    x = np.asarray(x, dtype=float)
    hs = np.broadcast_to(np.asarray(h, dtype=float), x.shape)
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = 1.0

        def d(hh, e=e):
            return (np.asarray(f(x + hh * e), float) - np.asarray(f(x - hh * e), float)) / (
                2 * hh)

        cols.append((4 * d(hs[j] / 2) - d(hs[j])) / 3 if richardson else d(hs[j]))
    return np.stack(cols, -1)


def numeric_interaction(f, h=1e-4):
    """Central-difference Jacobian (F, 6) of f(R, t) -> (F,) with respect to the camera twist.

    ``f(R, t)`` evaluates features of the scene seen from the camera displaced by (R, t);
    column j is d f / d twist_j at zero: :func:`central_difference` (with Richardson
    extrapolation) of f after the exactly integrated motion :func:`move_camera` of the twist.
    """
    return central_difference(lambda xi: f(*move_camera(xi, 1.0)), np.zeros(6), h,
                              richardson=True)


def random_circle(rng, oblique=False):
    """A random circle (centre, unit normal, radius) in front of a camera."""
    z = rng.uniform(0.3, 2.0)
    c = np.array([rng.uniform(-0.7, 0.7) * z, rng.uniform(-0.6, 0.6) * z, z])
    r = rng.uniform(0.02, 0.25) * z / 2
    while True:
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        cos_view = abs(n @ c) / np.linalg.norm(c)
        lo = 0.08 if oblique else 0.3
        # seen from the camera at an angle, and entirely in front of it
        if cos_view > lo and c[2] - r * np.sqrt(1 - n[2] ** 2) > 0.05 and (
                not oblique or cos_view < 0.3):
            return c, n, r


def random_sphere(rng, far_off_axis=False):
    """A random sphere (centre, radius) entirely in front of a camera."""
    z = rng.uniform(0.3, 2.0)
    k = 1.0 if far_off_axis else 0.6
    c = np.array([rng.uniform(-k, k) * z, rng.uniform(-k, k) * z, z])
    r = rng.uniform(0.02, 0.3) * z / 2
    return c, r


def cracks_by_full_scan(labels, i, origin, sides):
    """Cracks of label i towards each label in ``sides`` by scanning every pixel pair of the
    array in each of the four directions (row-major): {label: (midpoints, unit steps)}."""
    x0, y0 = origin
    m = labels == i
    groups = []
    for a, b, other, dx in ((m[:, :-1], m[:, 1:], labels[:, 1:], 1.0),
                            (m[:, 1:], m[:, :-1], labels[:, :-1], -1.0)):
        ys, xs = np.nonzero(a & ~b)
        groups.append(((xs + x0) + 0.5, (ys + y0).astype(float), dx, 0.0, other[ys, xs]))
    for a, b, other, dy in ((m[:-1, :], m[1:, :], labels[1:, :], 1.0),
                            (m[1:, :], m[:-1, :], labels[:-1, :], -1.0)):
        ys, xs = np.nonzero(a & ~b)
        groups.append(((xs + x0).astype(float), (ys + y0) + 0.5, 0.0, dy, other[ys, xs]))
    out = {}
    for v in sides:
        pts = [np.column_stack([x[o == v], y[o == v]]) for x, y, _, _, o in groups]
        dirs = [np.tile([sx, sy], (int(np.sum(o == v)), 1)) for _, _, sx, sy, o in groups]
        out[v] = (np.concatenate(pts), np.concatenate(dirs))
    return out


def wilson_bounds(k, n, z=1.959963984540054):
    """The 95 % Wilson score interval of k successes in n, written out: (p + z^2/2n -+
    z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), p = k/n."""
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


def stop_travel(v, a_max, dt):
    """The distance [rad] a joint travels under the commands v, v - a dt, v - 2 a dt, ...
    (each held dt s; the last positive one, then 0), summed command by command."""
    travel, step = 0.0, a_max * dt
    while v > 0.0:
        travel += v * dt
        v -= step
    return travel


def fastest_arrival_frames(distance, v_max, a_max, dt, tol=1e-6):
    """The fewest commands (each held dt s) that take a joint at rest ``distance`` [rad] to
    within ``tol`` of it and leave it able to stop there: velocities |v_i| <= v_max, changes
    |v_i - v_(i-1)| <= a_max dt (from rest), every partial travel <= distance and the last
    command <= a_max dt. Each N is a linear programme (maximise the travel); the smallest N
    whose optimum reaches distance - tol. The optimum never falls as N grows (a zero command
    appended keeps a plan feasible), so N is found by doubling and bisection."""
    from scipy.optimize import linprog

    def arrives(n: int) -> bool:
        D = np.eye(n) - np.eye(n, k=-1)  # v_i - v_(i-1), v_(-1) = 0
        A_ub = np.vstack([D, -D, np.tril(np.ones((n, n))) * dt])
        b_ub = np.concatenate([np.full(2 * n, a_max * dt), np.full(n, distance)])
        bounds = [(0.0, v_max)] * (n - 1) + [(0.0, min(v_max, a_max * dt))]
        res = linprog(-np.full(n, dt), A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
        return bool(res.status == 0 and -res.fun >= distance - tol)

    lo, hi = 0, 1  # lo never arrives (no command), hi is tried
    while not arrives(hi):
        lo, hi = hi, 2 * hi
        if hi > 10_000:
            raise AssertionError("no arrival within 10000 frames")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if arrives(mid) else (mid, hi)
    return hi


def stopping_speed_by_bisection(distance, a_max, dt):
    """The largest v >= 0 with ``stop_travel(v) <= distance``, by bisection (n,) from
    (n,) distances and limits."""
    out = []
    for d, a in zip(np.atleast_1d(distance), np.broadcast_to(a_max, np.shape(distance)),
                    strict=True):
        lo, hi = 0.0, 1.0
        while stop_travel(hi, a, dt) <= d:
            hi *= 2.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stop_travel(mid, a, dt) <= d else (lo, mid)
        out.append(lo)
    return np.array(out)
