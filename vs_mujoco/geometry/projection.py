"""Analytic elliptical projections of circles and spheres (the paper's Sections 2.2, 2.3, 3).

All geometry here is in the *camera frame* (x right, y down, z forward; metres) and the image
in *normalised coordinates* (K = I: X = x/z, Y = y/z) unless a name says ``px``.

Conic convention (eq. 6): ``K0 X^2 + K1 Y^2 + 2 K2 XY + 2 K3 X + 2 K4 Y + K5 = 0``.
Eq. (7) (circle) gives a positive-definite 2x2 block; eq. (9) (sphere) a negative-definite one.
Nothing below depends on that sign except where noted.

Moment convention: the paper's mu20, mu11, mu02 (eqs. 11, 14-17) are **four times the
area-normalised central moments**, ``mu_ij = 4 / m00 * integral (X - Xbar)^i (Y - Ybar)^j``.
With it, ``[[mu20, mu11], [mu11, mu02]]`` is the ellipse's shape matrix (eigenvalues A^2, B^2),
``Xbar +- sqrt(mu20)`` are the true extreme abscissae, and eq. (15) holds. (Sect. 2.3 of the
paper defines mu_ij as raw sums, which is inconsistent with its eq. 11 by a factor m00/4.)

Corrections to the paper, each checked against sampled 3-D points in the tests:

* eq. (10) A is missing a square: ``A = r sqrt(xo^2 + yo^2 + zo^2 - r^2) / (zo^2 - r^2)``;
* eq. (10) phi is ``arctan(yo / xo)`` (the major axis is radial), not ``arccos(yo / xo)``;
* eq. (5) labels A and B by the eigen-direction of slope E, which is the *minor* axis for
  circles; here A >= B always and the major-axis angle is ``0.5 atan2(2 mu11, mu20 - mu02)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, ProjectionError
from vs_mujoco.geometry.camera import Intrinsics

__all__ = ["GAP_DIRECTIONS", "Ellipse", "Projection", "conic_circle", "conic_sphere",
           "ellipse_from_conic", "ellipse_gap_px", "ellipse_gaps_px", "project_circle",
           "project_sphere", "smallest_gaps_px", "sphere_cone_gap",
           "sphere_ellipse_closed_form"]


@dataclass(frozen=True)
class Ellipse:
    """An image ellipse by centroid and second-order moments (paper convention, 4 n_ij).

    Attributes:
        xc, yc: centroid.
        mu20, mu11, mu02: shape matrix entries (eigenvalues A^2, B^2).
        units: ``"normalised"`` (K = I) or ``"px"``.
    """

    xc: float
    yc: float
    mu20: float
    mu11: float
    mu02: float
    units: str = "normalised"

    @property
    def row(self) -> np.ndarray:
        """(5,) ``[xc, yc, mu20, mu11, mu02]``, the row form of :func:`ellipse_gaps_px`."""
        return np.array([self.xc, self.yc, self.mu20, self.mu11, self.mu02])

    @property
    def centroid(self) -> np.ndarray:
        """(2,) centroid."""
        return np.array([self.xc, self.yc])

    @property
    def shape_matrix(self) -> np.ndarray:
        """(2, 2) matrix M with the ellipse ``{p : (p - c)^T M^-1 (p - c) <= 1}``."""
        return np.array([[self.mu20, self.mu11], [self.mu11, self.mu02]])

    @property
    def semi_axes(self) -> tuple[float, float]:
        """(A, B), semi-major >= semi-minor."""
        ev = np.linalg.eigvalsh(self.shape_matrix)
        return float(np.sqrt(max(ev[1], 0.0))), float(np.sqrt(max(ev[0], 0.0)))

    @property
    def angle(self) -> float:
        """Angle [rad] from the +X axis to the major axis, in (-pi/2, pi/2] (y down)."""
        return float(0.5 * np.arctan2(2.0 * self.mu11, self.mu20 - self.mu02))

    @property
    def m00(self) -> float:
        """Area pi A B."""
        return float(np.pi * np.sqrt(max(self.mu20 * self.mu02 - self.mu11**2, 0.0)))

    @property
    def extremes(self) -> tuple[float, float, float, float]:
        """(Xmax, Ymax, Xmin, Ymin) of eq. (14)."""
        sx, sy = np.sqrt(self.mu20), np.sqrt(self.mu02)
        return (self.xc + sx, self.yc + sy, self.xc - sx, self.yc - sy)

    def boundary(self, n: int = 100) -> np.ndarray:
        """(n, 2) points on the ellipse, counter-clockwise in a y-up view."""
        t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        L = np.linalg.cholesky(self.shape_matrix)
        return self.centroid + np.stack([np.cos(t), np.sin(t)], -1) @ L.T

    def to_pixels(self, intr: Intrinsics) -> Ellipse:
        """The same ellipse in pixels through K."""
        if self.units != "normalised":
            raise InvalidArgumentError(f"ellipse is already in {self.units}")
        fx, fy = intr.fx, intr.fy
        return Ellipse(fx * self.xc + intr.cx, fy * self.yc + intr.cy, fx * fx * self.mu20,
                       fx * fy * self.mu11, fy * fy * self.mu02, "px")

    def to_normalised(self, intr: Intrinsics) -> Ellipse:
        """The same ellipse in normalised coordinates through K^-1."""
        if self.units != "px":
            raise InvalidArgumentError(f"ellipse is already in {self.units}")
        fx, fy = intr.fx, intr.fy
        return Ellipse((self.xc - intr.cx) / fx, (self.yc - intr.cy) / fy, self.mu20 / fx**2,
                       self.mu11 / (fx * fy), self.mu02 / fy**2, "normalised")

    @classmethod
    def from_axes(cls, xc: float, yc: float, a: float, b: float, angle: float,
                  units: str = "px") -> Ellipse:
        """From centre, semi-axes a (along ``angle``) and b, and the angle [rad] from +X."""
        c, s = np.cos(angle), np.sin(angle)
        return cls(xc, yc, a * a * c * c + b * b * s * s, (a * a - b * b) * c * s,
                   a * a * s * s + b * b * c * c, units)

    def to_dict(self) -> dict:
        """JSON form: centre, semi-axes, angle and moments."""
        A, B = self.semi_axes
        return {"units": self.units, "center": [self.xc, self.yc], "semi_axes": [A, B],
                "angle_rad": self.angle, "mu20": self.mu20, "mu11": self.mu11,
                "mu02": self.mu02}


@dataclass(frozen=True)
class Projection:
    """The image of a primitive: its conic, ellipse, and limb-plane parameters.

    Attributes:
        conic: (6,) K0..K5 of eq. (6), normalised coordinates.
        ellipse: the ellipse in normalised coordinates.
        plane: (3,) a, b, c with ``1/z = a X + b Y + c`` on the plane of the circle (eq. 7) or
            of the sphere's limb circle (Sect. 3).
        inv_z: ``a Xbar + b Ybar + c``: inverse depth of the plane point on the centroid ray.
    """

    conic: np.ndarray
    ellipse: Ellipse
    plane: np.ndarray
    inv_z: float


def conic_circle(center: np.ndarray, normal: np.ndarray, radius: float) -> np.ndarray:
    """K0..K5 of a circle (eq. 7): camera-frame centre (3,), unit normal (3,), radius [m]."""
    xo, yo, zo = center
    delta = float(np.dot(center, normal))
    if abs(delta) < 1e-12:
        raise ProjectionError("the camera centre lies in the circle's plane (delta = 0)")
    a, b, c = np.asarray(normal, dtype=float) / delta
    D = float(np.dot(center, center)) - radius**2
    return np.array([a * a * D + 1 - 2 * a * xo, b * b * D + 1 - 2 * b * yo,
                     a * b * D - b * xo - a * yo, a * c * D - c * xo - a * zo,
                     b * c * D - c * yo - b * zo, c * c * D + 1 - 2 * c * zo])


def conic_sphere(center: np.ndarray, radius: float) -> np.ndarray:
    """K0..K5 of a sphere's outline (eq. 9): camera-frame centre (3,), radius [m]."""
    xo, yo, zo = center
    r2 = radius**2
    return np.array([r2 - yo * yo - zo * zo, r2 - xo * xo - zo * zo, xo * yo, xo * zo,
                     yo * zo, r2 - xo * xo - yo * yo])


def ellipse_from_conic(k: np.ndarray) -> Ellipse:
    """Centroid (eq. 5) and moments of the ellipse of a conic, whatever its scale or sign.

    Raises:
        ProjectionError: the conic is not a real ellipse.
    """
    K0, K1, K2, K3, K4, K5 = k
    gd = K0 * K1 - K2 * K2
    if not gd > 0:
        raise ProjectionError(f"conic is not an ellipse (K0 K1 - K2^2 = {gd:.3g})")
    xc = (K1 * K3 - K2 * K4) / -gd
    yc = (K0 * K4 - K2 * K3) / -gd
    v = K0 * xc * xc + 2 * K2 * xc * yc + K1 * yc * yc - K5
    mu20, mu11, mu02 = K1 * v / gd, -K2 * v / gd, K0 * v / gd
    if not (mu20 > 0 and mu02 > 0):
        raise ProjectionError("conic has no real points (imaginary ellipse)")
    return Ellipse(float(xc), float(yc), float(mu20), float(mu11), float(mu02))


def project_circle(center: np.ndarray, normal: np.ndarray, radius: float) -> Projection:
    """Image of a circle given in the camera frame.

    Raises:
        ProjectionError: some of the circle is at or behind the camera plane, or it is seen
            edge-on.
    """
    center = np.asarray(center, dtype=float)
    normal = np.asarray(normal, dtype=float)
    # The lowest point of the circle in z must be in front of the camera.
    n_perp = np.array([0.0, 0.0, 1.0]) - normal[2] * normal
    z_min = center[2] - radius * np.linalg.norm(n_perp)
    if z_min <= 1e-9:
        raise ProjectionError(f"circle reaches behind the camera (lowest depth {z_min:.3g} m)")
    k = conic_circle(center, normal, radius)
    ell = ellipse_from_conic(k)
    plane = normal / float(np.dot(center, normal))
    return Projection(k, ell, plane, float(plane @ [ell.xc, ell.yc, 1.0]))


def project_sphere(center: np.ndarray, radius: float) -> Projection:
    """Image of a sphere given in the camera frame.

    The limb (the circle of contact of the viewing cone) lies on the plane
    ``o . P = |o|^2 - r^2``, so ``a, b, c = o / (|o|^2 - r^2)``; the depth on the centroid
    ray is ``z = zo - r^2 / zo``, a point of that plane, inside the sphere (not on its surface,
    as Sect. 3 says).

    Raises:
        ProjectionError: the sphere is not entirely in front of the camera.
    """
    center = np.asarray(center, dtype=float)
    dist = float(np.linalg.norm(center))
    if dist <= radius:
        raise ProjectionError(f"the camera is inside the sphere (its centre is {dist:.3g} m "
                              f"away, radius {radius:.3g} m)")
    if center[2] <= radius + 1e-9:
        raise ProjectionError(f"sphere is not in front of the camera (zo = {center[2]:.3g} m, "
                              f"r = {radius:.3g} m)")
    k = conic_sphere(center, radius)
    ell = ellipse_from_conic(k)
    plane = center / (float(center @ center) - radius**2)
    return Projection(k, ell, plane, float(plane @ [ell.xc, ell.yc, 1.0]))


def sphere_ellipse_closed_form(center: np.ndarray, radius: float) -> tuple[float, ...]:
    """Eq. (10) corrected: (Xbar, Ybar, A, B, phi) of a sphere's image.

    ``A = r sqrt(|o|^2 - r^2) / (zo^2 - r^2)`` (the paper drops a square root's argument's
    square: its A is this times sqrt(zo^2 - r^2)), ``B = r / sqrt(zo^2 - r^2)``, and the major
    axis is radial: ``phi = arctan(yo / xo)`` (the paper's ``arccos`` is undefined for
    |yo/xo| > 1).
    """
    xo, yo, zo = center
    r = radius
    d = zo * zo - r * r
    A = r * np.sqrt(xo * xo + yo * yo + zo * zo - r * r) / d
    B = r / np.sqrt(d)
    phi = np.arctan(yo / xo) if xo != 0 else np.pi / 2
    return xo * zo / d, yo * zo / d, float(A), float(B), float(phi)


def sphere_cone_gap(center_a: np.ndarray, radius_a: float, center_b: np.ndarray,
                    radius_b: float) -> np.ndarray:
    """Angular gap [rad] between the images of two spheres: the angle between the centre rays
    minus the half-angles asin(r / |o|) of their tangent cones. > 0 iff the images are
    disjoint (a ray touches a sphere iff its distance to the centre is r).

    Args:
        center_a, center_b: camera-frame centres [m], (3,) or (3, N) for N poses.
    """
    oa, ob = np.asarray(center_a, dtype=float), np.asarray(center_b, dtype=float)
    na, nb = np.linalg.norm(oa, axis=0), np.linalg.norm(ob, axis=0)
    angle = np.arccos(np.clip(np.sum(oa * ob, axis=0) / (na * nb), -1.0, 1.0))
    return (angle - np.arcsin(np.clip(radius_a / na, 0.0, 1.0))
            - np.arcsin(np.clip(radius_b / nb, 0.0, 1.0)))


#: directions sampled by :func:`ellipse_gaps_px` before its parabolic refinement.
GAP_DIRECTIONS = 72


def ellipse_gaps_px(E1: np.ndarray, E2: np.ndarray, n: int = GAP_DIRECTIONS) -> np.ndarray:
    """(K,) signed gaps between K pairs of ellipses given as rows ``[xc, yc, mu20, mu11,
    mu02]`` (E1, E2: (K, 5), both in one unit, pixels in every caller; the result in it).

    By the separating-axis theorem for convex sets, the signed gap is the largest, over unit
    directions u, of the gap between the two ellipses' projections on u,
    ``g(u) = u . (c2 - c1) - sqrt(u^T M1 u) - sqrt(u^T M2 u)`` (``sqrt(u^T M u)`` is an
    ellipse's support half-width): the distance between the ellipses when they are apart,
    minus the smallest translation that separates them (the penetration depth) when they
    overlap. An image inside another is thus overlapped by the larger image's width there,
    not by the thin ring between their outlines. The largest of ``n`` directions over [0,
    2 pi) is refined twice by a parabola through it and its neighbours (error well under
    0.01 px for the images here; the tests check against Minkowski differences of sampled
    outlines).
    """
    E1, E2 = np.asarray(E1, dtype=float), np.asarray(E2, dtype=float)
    dc = E2[:, :2] - E1[:, :2]

    def g(th: np.ndarray) -> np.ndarray:
        c, s = np.cos(th), np.sin(th)
        w1 = E1[:, 2, None] * c * c + 2 * E1[:, 3, None] * c * s + E1[:, 4, None] * s * s
        w2 = E2[:, 2, None] * c * c + 2 * E2[:, 3, None] * c * s + E2[:, 4, None] * s * s
        return (c * dc[:, :1] + s * dc[:, 1:]) - np.sqrt(np.maximum(w1, 0.0)) \
            - np.sqrt(np.maximum(w2, 0.0))

    h = 2.0 * np.pi / n
    th = np.broadcast_to(np.arange(n) * h, (len(E1), n))
    vals = g(th)
    k = np.argmax(vals, axis=1)
    t0 = th[np.arange(len(E1)), k][:, None]
    best = vals[np.arange(len(E1)), k]
    for _ in range(2):
        gm, g0, gp = g(t0 - h)[:, 0], g(t0)[:, 0], g(t0 + h)[:, 0]
        curv = gm - 2.0 * g0 + gp
        step = np.where(curv < 0, 0.5 * h * (gm - gp) / np.where(curv < 0, curv, -1.0), 0.0)
        t0 = t0 + np.clip(step, -h, h)[:, None]
        best = np.maximum(best, g(t0)[:, 0])
        h *= 0.25
    return best


def smallest_gaps_px(ellipses: np.ndarray) -> np.ndarray:
    """(N,) smallest signed gap (:func:`ellipse_gaps_px`) between two of the S ellipses of
    each of N rows, ``ellipses`` (N, S, 5) ``[xc, yc, mu20, mu11, mu02]`` in one unit (pixels
    in every caller; the result in it); an ellipse with NaN entries is left out of its row,
    and a row with fewer than two left has inf. Every pair of every row in one call."""
    E = np.asarray(ellipses, dtype=float)
    if E.ndim != 3 or E.shape[2] != 5:
        raise InvalidArgumentError(f"ellipses must be (N, S, 5); got shape {E.shape}")
    pairs = [(a, b) for a in range(E.shape[1]) for b in range(a)]
    if not pairs or not len(E):
        return np.full(len(E), np.inf)
    ia, ib = (np.array(x) for x in zip(*pairs, strict=True))
    A, B = E[:, ia].reshape(-1, 5), E[:, ib].reshape(-1, 5)  # (N * P, 5), row-major
    ok = ~(np.isnan(A).any(axis=1) | np.isnan(B).any(axis=1))
    gaps = np.full(len(A), np.inf)
    if np.any(ok):
        gaps[ok] = ellipse_gaps_px(A[ok], B[ok])
    return gaps.reshape(len(E), len(pairs)).min(axis=1)


def ellipse_gap_px(e1: Ellipse, e2: Ellipse) -> float:
    """Signed gap between two ellipses (in their unit, pixels in every caller): the distance
    between them if apart, minus the smallest translation that separates them if they overlap
    (:func:`ellipse_gaps_px`)."""
    if e1.units != e2.units:
        raise InvalidArgumentError(f"ellipses in {e1.units} and {e2.units}")
    return float(ellipse_gaps_px(e1.row[None], e2.row[None])[0])
