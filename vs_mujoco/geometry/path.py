"""The paper's polynomial camera path (eqs. 20-26).

Quaternions are (x, y, z, w), vector part first and scalar last, as in the paper's eq. (21).
The path runs from F0 = {I, 0} at w = 0 to F* = {R, t} at w = 1 (eq. 20), with

    q(w) = e4 + sum_k b_k (w^k - w^sigma) + (q* - e4) w^sigma,   k = 1 .. sigma - 1
    t(w) =      sum_k d_k (w^k - w^tau)   +  t*        w^tau,    k = 1 .. tau - 1

so that the boundary conditions hold for any free coefficients b (sigma - 1 quaternions) and
d (tau - 1 vectors). For sigma = tau = 2 this is eq. (23): U = [q* - b - e4, b, e4],
V = [t* - d, d, 0]. tau = 1, or d = 0, gives the straight camera path.

A polynomial quaternion is not unit: eq. (25) gives ``Rt(w) = |q(w)|^2 Rot(q/|q|)``
(:func:`scaled_rotation_transpose_apply` works with it, for the planner's polynomials); the
pose at w (:meth:`PolynomialPath.pose`) uses ``q(w)/|q(w)|``.

Everything here is written with ``+``, ``-``, ``*`` only, so the same code evaluates at sample
points (numpy arrays of w) and builds exact polynomials (``numpy.polynomial.Chebyshev`` of w
on [0, 1], where ``*`` is the convolution of eq. 25 in the Chebyshev basis).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.polynomial import Chebyshev
from scipy.spatial.transform import Rotation

__all__ = ["E4", "PolynomialPath", "chebyshev_w", "end_quaternion", "path_pose",
           "scaled_rotation_transpose_apply"]

E4 = np.array([0.0, 0.0, 0.0, 1.0])

#: what the path's components are evaluated on and return: a number, sample points (an array),
#: or an exact polynomial of w
PathValue = TypeVar("PathValue", float, np.ndarray, Chebyshev)


def end_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of R with w >= 0 (the shorter way round)."""
    q = Rotation.from_matrix(R).as_quat()
    return -q if q[3] < 0 else q


@dataclass(frozen=True)
class PolynomialPath:
    """A camera path of degrees (sigma, tau) between F0 and ``T_end``.

    Attributes:
        T_end: (4, 4) the desired camera frame F* in F0.
        sigma, tau: degrees of q(w) and t(w) (>= 1).
        b: (sigma - 1, 4) free quaternion coefficients.
        d: (tau - 1, 3) free translation coefficients [m].
        q_end: (4,) q*, unit, scalar last (derived).
    """

    T_end: np.ndarray
    sigma: int = 2
    tau: int = 2
    b: np.ndarray = None  # type: ignore[assignment]  # None: zeros (set in __post_init__)
    d: np.ndarray = None  # type: ignore[assignment]
    q_end: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = np.zeros((self.sigma - 1, 4)) if self.b is None else np.asarray(self.b, float)
        d = np.zeros((self.tau - 1, 3)) if self.d is None else np.asarray(self.d, float)
        object.__setattr__(self, "b", b.reshape(self.sigma - 1, 4))
        object.__setattr__(self, "d", d.reshape(self.tau - 1, 3))
        object.__setattr__(self, "q_end", end_quaternion(self.T_end[:3, :3]))

    def with_free(self, x: np.ndarray, straight_line: bool = False) -> PolynomialPath:
        """The same path with free coefficients from a flat vector (b, then d unless
        ``straight_line``)."""
        nb = 4 * (self.sigma - 1)
        d = np.zeros((self.tau - 1, 3)) if straight_line else np.asarray(x[nb:], float)
        new = object.__new__(PolynomialPath)
        for k, v in (("T_end", self.T_end), ("sigma", self.sigma), ("tau", self.tau),
                     ("b", np.asarray(x[:nb], float).reshape(self.sigma - 1, 4)),
                     ("d", d.reshape(self.tau - 1, 3)), ("q_end", self.q_end)):
            object.__setattr__(new, k, v)
        return new

    def free(self, straight_line: bool = False) -> np.ndarray:
        """Flat vector of the free coefficients (b, then d unless ``straight_line``)."""
        return np.concatenate([self.b.ravel()] + ([] if straight_line else [self.d.ravel()]))

    def q(self, w: PathValue) -> list[PathValue]:
        """The 4 components of q(w) (not unit); w: float, array, or Chebyshev identity."""
        qe = self.q_end
        out = []
        for i in range(4):
            p = E4[i] + (qe[i] - E4[i]) * w**self.sigma
            for k in range(1, self.sigma):
                p = p + self.b[k - 1, i] * (w**k - w**self.sigma)
            out.append(p)
        return out

    def t(self, w: PathValue) -> list[PathValue]:
        """The 3 components of t(w) [m]."""
        te = self.T_end[:3, 3]
        out = []
        for i in range(3):
            p = te[i] * w**self.tau
            for k in range(1, self.tau):
                p = p + self.d[k - 1, i] * (w**k - w**self.tau)
            out.append(p)
        return out

    def poses(self, w: np.ndarray) -> np.ndarray:
        """Camera poses (N, 4, 4) in F0 at abscissae ``w`` (N,), with q normalised."""
        w = np.atleast_1d(np.asarray(w, dtype=float))
        q = np.stack(self.q(w), axis=-1)
        R = Rotation.from_quat(q / np.linalg.norm(q, axis=-1, keepdims=True)).as_matrix()
        T = np.tile(np.eye(4), (len(w), 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = np.stack(self.t(w), axis=-1)
        return T

    def positions_in(self, T_world_f0: np.ndarray, n: int = 200) -> np.ndarray:
        """(n, 3) camera positions [m] at ``n`` even abscissae, in the frame where F0 (the
        initial camera frame) has pose ``T_world_f0`` (4, 4): the path drawn in the world."""
        return (T_world_f0 @ self.poses(np.linspace(0.0, 1.0, n)))[:, :3, 3]

    def pose(self, w: float) -> np.ndarray:
        """Camera pose (4, 4) in F0 at abscissa w."""
        return self.poses(np.array([w]))[0]

    def length(self, n: int = 2001) -> float:
        """Arc length [m] of the translation t(w) for w in [0, 1]: the sum of the chords of an
        n-point polyline (a slight under-estimate)."""
        p = self.poses(np.linspace(0.0, 1.0, n))[:, :3, 3]
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def chebyshev_w() -> Chebyshev:
    """The polynomial w on [0, 1], in the Chebyshev basis."""
    return Chebyshev.identity(domain=[0.0, 1.0])


def scaled_rotation_transpose_apply(q: Sequence[PathValue], p: Sequence[PathValue]
                                    ) -> list[PathValue]:
    """``Rt(w)^T p`` for the scaled rotation ``Rt = |q|^2 Rot(q/|q|)`` of eq. (25), with
    q = (x, y, z, w) and p a 3-vector, using only + - * (degree 2 in q):
    ``(q4^2 - |v|^2) p + 2 v (v . p) - 2 q4 (v x p)``."""
    v, q4 = q[:3], q[3]
    vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    vp = v[0] * p[0] + v[1] * p[1] + v[2] * p[2]
    s = q4 * q4 - vv
    cross = (v[1] * p[2] - v[2] * p[1], v[2] * p[0] - v[0] * p[2], v[0] * p[1] - v[1] * p[0])
    return [s * p[i] + 2.0 * v[i] * vp - 2.0 * q4 * cross[i] for i in range(3)]


def path_pose(T_initial_desired: np.ndarray, w: float, b: np.ndarray | None = None,
              d: np.ndarray | None = None) -> np.ndarray:
    """Camera pose (4, 4) at abscissa w in [0, 1] of the sigma = tau = 2 path, in F0."""
    return PolynomialPath(T_initial_desired, 2, 2, b, d).pose(w)  # type: ignore[arg-type]
