"""The terms every constraint is built from: the path's q(w), t(w) and, per target, the
scaled camera-frame centre, the conic and the ellipse terms.

With ``Q = |q(w)|^2`` (degree 2 sigma; |q(w)| != 1) the camera-frame centre and normal built
from eq. (25) are ``x = Q x_c`` and ``n = Q n_c``; the radius terms are scaled to match, so the
conic is ``k = Q^4 delta^2 K(eq. 7)`` for a circle and ``k = -Q^2 K(eq. 9)`` for a sphere
(positive-definite convention). All is built with + - * only, so the same code gives exact
``numpy.polynomial.Chebyshev`` polynomials on [0, 1] (w =
:func:`~vs_mujoco.geometry.path.chebyshev_w`) or values at sample points (w a numpy array (N,)):
each term has the type ``Term`` of w.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
from numpy.polynomial import Chebyshev

from vs_mujoco.geometry.path import PolynomialPath, scaled_rotation_transpose_apply
from vs_mujoco.geometry.primitives import Circle, Target

__all__ = ["EllipseMoments", "PathTerms", "TargetTerms", "dot", "ellipse_moments",
           "norm_sq", "path_terms"]

#: a term: an exact polynomial in w (``Chebyshev`` on [0, 1]) or its values on samples (N,)
Term = TypeVar("Term", Chebyshev, np.ndarray)
#: a 3-vector of terms (x, y, z)
Vector3 = tuple[Term, Term, Term]
#: a conic of terms (k0..k5)
Conic = tuple[Term, Term, Term, Term, Term, Term]


def norm_sq(v: Sequence[Term]) -> Term:
    """|v|^2 of a 3-vector given as three polynomials or arrays."""
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def dot(a: Sequence[Term], b: Sequence[Term]) -> Term:
    """a . b of two 3-vectors given as three polynomials or arrays."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@dataclass(frozen=True)
class TargetTerms(Generic[Term]):
    """The terms of one target along the path (each a polynomial in w or (N,) values).

    Attributes:
        x: the scaled centre ``Q x_c`` in the camera frame (x, y, z) [m].
        k: the scaled conic (k0..k5), positive-definite convention.
        gd: ``k0 k1 - k2^2``, > 0 for a real ellipse.
        Nx, Ny: the centroid's numerators, ``Xbar = Nx / gd`` and ``Ybar = Ny / gd``
            (normalised image coordinates).
        V: the moments' numerator, ``(mu20, mu11, mu02) = (k1, -k2, k0) V / gd^3``.
    """

    x: Vector3[Term]
    k: Conic[Term]
    gd: Term
    Nx: Term
    Ny: Term
    V: Term


@dataclass(frozen=True)
class PathTerms(Generic[Term]):
    """The shared terms of a path (each a polynomial in w or (N,) values).

    Attributes:
        w: the abscissae: :func:`~vs_mujoco.geometry.path.chebyshev_w` or (N,) samples in
            [0, 1].
        q: q(w) (x, y, z, w), not unit.
        Q: ``|q(w)|^2``.
        t: t(w) (x, y, z) in F0 [m].
        targets: per target of the model, in its order, its :class:`TargetTerms`.
    """

    w: Term
    q: tuple[Term, Term, Term, Term]
    Q: Term
    t: Vector3[Term]
    targets: tuple[TargetTerms[Term], ...]


@dataclass(frozen=True)
class EllipseMoments:
    """The image ellipse of a target on samples (N,) (normalised image coordinates, K = I).

    Attributes:
        X, Y: the centroid (Xbar, Ybar).
        mu20, mu11, mu02: the centred second-order moments.
        valid: a real ellipse (g_d > 0, mu20 > 0, mu02 > 0).
    """

    X: np.ndarray
    Y: np.ndarray
    mu20: np.ndarray
    mu11: np.ndarray
    mu02: np.ndarray
    valid: np.ndarray


def _circle_conic(radius: float, x: Vector3[Term], n: Vector3[Term], Q: Term) -> Conic[Term]:
    """Scaled conic (k0..k5) of a circle from the scaled camera-frame centre x = Q x_c and
    normal n = Q n_c -- positive-definite convention."""
    dl = dot(n, x)
    D = norm_sq(x) - radius**2 * Q * Q
    nx, ny, nz = n
    xo, yo, zo = x
    return (nx * nx * D + dl * dl - 2.0 * nx * dl * xo,
            ny * ny * D + dl * dl - 2.0 * ny * dl * yo,
            nx * ny * D - dl * (ny * xo + nx * yo),
            nx * nz * D - dl * (nz * xo + nx * zo),
            ny * nz * D - dl * (nz * yo + ny * zo),
            nz * nz * D + dl * dl - 2.0 * nz * dl * zo)


def _sphere_conic(radius: float, x: Vector3[Term], Q: Term) -> Conic[Term]:
    """Scaled conic (k0..k5) of a sphere from the scaled camera-frame centre x = Q x_c --
    positive-definite convention."""
    r2 = radius**2 * Q
    xo, yo, zo = x
    return (yo * yo + zo * zo - r2 * Q, xo * xo + zo * zo - r2 * Q, -(xo * yo), -(xo * zo),
            -(yo * zo), xo * xo + yo * yo - r2 * Q)


def _target_terms(x: Vector3[Term], k: Conic[Term]) -> TargetTerms[Term]:
    """The target's terms from its scaled centre and conic: g_d, Nx, Ny and V (see
    :class:`TargetTerms`)."""
    k0, k1, k2, k3, k4, k5 = k
    gd = k0 * k1 - k2 * k2
    Nx = k2 * k4 - k1 * k3
    Ny = k2 * k3 - k0 * k4
    V = k0 * Nx * Nx + 2.0 * k2 * Nx * Ny + k1 * Ny * Ny - k5 * gd * gd
    return TargetTerms(x, k, gd, Nx, Ny, V)


def path_terms(path: PolynomialPath, model: Sequence[Target], w: Term) -> PathTerms[Term]:
    """The shared terms of ``path`` for the targets of ``model`` (in F0).

    Args:
        w: a numpy array (N,) of abscissae in [0, 1] (values) or :func:`chebyshev_w` (exact
            polynomials).
    """
    q = path.q(w)
    t = path.t(w)
    Q = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    targets = []
    for g in model:
        xs = scaled_rotation_transpose_apply(q, [g.center[i] - t[i] for i in range(3)])
        x = (xs[0], xs[1], xs[2])
        if isinstance(g, Circle):
            ns = scaled_rotation_transpose_apply(q, list(g.normal))
            n = (ns[0], ns[1], ns[2])
            k = _circle_conic(g.radius, x, n, Q)
        else:
            k = _sphere_conic(g.radius, x, Q)
        targets.append(_target_terms(x, k))
    return PathTerms(w, (q[0], q[1], q[2], q[3]), Q, (t[0], t[1], t[2]), tuple(targets))


def ellipse_moments(piece: TargetTerms[np.ndarray]) -> EllipseMoments:
    """The image ellipse of a target on samples (normalised image coordinates, K = I).

    Args:
        piece: the target's terms on samples (N,).

    Returns:
        its moments, each (N,). Call under ``np.errstate(all="ignore")``.
    """
    gd = piece.gd
    valid = gd > 0
    X, Y = piece.Nx / gd, piece.Ny / gd
    m20, m11, m02 = (piece.k[1] * piece.V / gd**3, -piece.k[2] * piece.V / gd**3,
                     piece.k[0] * piece.V / gd**3)
    valid &= (m20 > 0) & (m02 > 0)
    return EllipseMoments(X, Y, m20, m11, m02, valid)
