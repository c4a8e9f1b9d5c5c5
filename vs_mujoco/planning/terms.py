"""The terms every constraint is built from: the path's q(w), t(w) and, per target, the
scaled camera-frame centre, the conic and the ellipse terms.

With ``Q = |q(w)|^2`` (degree 2 sigma; |q(w)| != 1) the camera-frame centre and normal built
from eq. (25) are ``x = Q x_c`` and ``n = Q n_c``; the radius terms are scaled to match, so the
conic is ``k = Q^4 delta^2 K(eq. 7)`` for a circle and ``k = -Q^2 K(eq. 9)`` for a sphere
(positive-definite convention). All is built with + - * only, so the same code gives exact
``numpy.polynomial.Chebyshev`` polynomials on [0, 1] (w =
:func:`~vs_mujoco.geometry.path.chebyshev_w`)
or values at sample points (w a numpy array).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vs_mujoco.geometry.path import PolynomialPath, scaled_rotation_transpose_apply
from vs_mujoco.geometry.primitives import Circle, Target

if TYPE_CHECKING:
    from vs_mujoco.planning.problem import Problem

__all__ = ["build_terms", "ellipse_moments", "path_terms"]


def _sq(v):
    """|v|^2 of a 3-vector given as three polynomials or arrays."""
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _dot(a, b):
    """a . b of two 3-vectors given as three polynomials or arrays."""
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


def path_terms(path: PolynomialPath, prob: Problem, w) -> dict:
    """The shared terms of ``path`` for the targets of ``prob``.

    Args:
        w: a numpy array (N,) of abscissae in [0, 1] (values) or :func:`chebyshev_w` (exact
            polynomials).

    Returns:
        ``{"w": w, "q": q(w) (4 terms, x y z w), "Q": |q(w)|^2, "t": t(w) (3 terms, F0, m),
        "targets": [...]}``, per target
        of ``prob.model`` a dict ``x`` (scaled centre Q x_c, camera frame, 3 terms), ``k``
        (conic k0..k5), ``gd``, ``Nx``, ``Ny``, ``V`` (:func:`_ellipse_terms`).
    """
    q = path.q(w)
    t = path.t(w)
    Q = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    targets = []
    for g in prob.model:
        x = scaled_rotation_transpose_apply(q, [g.center[i] - t[i] for i in range(3)])
        n = scaled_rotation_transpose_apply(q, list(g.normal)) if isinstance(g, Circle) else None
        k = _conic(g, x, n, Q)
        gd, Nx, Ny, V = _ellipse_terms(k)
        targets.append({"x": x, "k": k, "gd": gd, "Nx": Nx, "Ny": Ny, "V": V})
    return {"w": w, "q": q, "Q": Q, "t": t, "targets": targets}


def ellipse_moments(piece: dict) -> tuple[np.ndarray, ...]:
    """The image ellipse of a target on samples (normalised image coordinates, K = I).

    Args:
        piece: one entry of ``path_terms(...)["targets"]`` on samples (N,).

    Returns:
        (Xbar, Ybar, mu20, mu11, mu02, valid), each (N,); ``valid``: a real ellipse
        (g_d > 0, mu20 > 0, mu02 > 0). Call under ``np.errstate(all="ignore")``.
    """
    gd = piece["gd"]
    valid = gd > 0
    X, Y = piece["Nx"] / gd, piece["Ny"] / gd
    m20, m11, m02 = (piece["k"][1] * piece["V"] / gd**3, -piece["k"][2] * piece["V"] / gd**3,
                     piece["k"][0] * piece["V"] / gd**3)
    valid &= (m20 > 0) & (m02 > 0)
    return X, Y, m20, m11, m02, valid


def build_terms(path: PolynomialPath, prob: Problem, w):
    """The constraint polynomials (or their values at w) and the per-target pieces.

    Args:
        w: a numpy array of abscissae (values) or :func:`chebyshev_w` (exact polynomials).

    Returns:
        (polys, pieces): ``polys`` maps constraint polynomial name -> polynomial (must be > 0),
        from every constraint of ``prob.constraints``; ``pieces`` is :func:`path_terms`.
    """
    pieces = path_terms(path, prob, w)
    polys = {}
    for c in prob.constraints:
        polys.update(c.polynomials(pieces))
    return polys, pieces
