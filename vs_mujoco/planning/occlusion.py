"""Sphere occlusion: the images of two spheres stay apart.

* Exact (``occlusion = "exact"``, :class:`SphereOcclusion`): the images of two spheres are
  disjoint iff the angle between the centre rays exceeds the sum of the half-angles of their
  tangent cones: ``s < 0 or P1 P2 - s^2 > 0`` with ``s = o1.o2 + r1 r2`` and
  ``Pi = |oi|^2 - ri^2`` (o the camera-frame centres; scaled by Q here; degree 24 for
  sigma = tau = 2). The polynomial certified is ``P1 P2 - s^2`` (sufficient; and necessary when
  s > 0, i.e. centre rays less than 90 degrees apart, always so for targets in one image). The
  margin [px] is the cone gap (:func:`~vs_mujoco.geometry.projection.sphere_cone_gap`) times
  sqrt(fx fy), minus ``occlusion_margin_px``.
* The paper's eq. (47) (``occlusion = "paper"``, :class:`Eq47Separation`): the centre distance
  minus the two centre-to-boundary distances along the centre line [px], minus
  ``occlusion_margin_px``; necessary, not sufficient, for disjoint ellipses, and on samples
  only (no polynomial). :mod:`vs_mujoco.planning.separation` applies it to circles.
"""

from __future__ import annotations

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.projection import sphere_cone_gap
from vs_mujoco.planning.constraint import INVALID_PX, TargetPair
from vs_mujoco.planning.terms import EllipseMoments, PathTerms, Term, dot, ellipse_moments, norm_sq

__all__ = ["Eq47Separation", "SphereOcclusion", "eq47_gap_px"]


class SphereOcclusion(TargetPair):
    """Spheres ``a`` and ``b`` (indices ``ia``, ``ib`` in the model) with disjoint images,
    ``margin_px`` [px] apart (checked on the samples only)."""

    what = "occlusion"

    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        Q = terms.Q
        xa, xb = terms.targets[self.ia].x, terms.targets[self.ib].x
        s = dot(xa, xb) + self.a.radius * self.b.radius * Q * Q
        Pa = norm_sq(xa) - self.a.radius**2 * Q * Q
        Pb = norm_sq(xb) - self.b.radius**2 * Q * Q
        return {self.name: Pa * Pb - s * s}

    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        Q = terms.Q
        gap = sphere_cone_gap(np.array(terms.targets[self.ia].x) / Q, self.a.radius,
                              np.array(terms.targets[self.ib].x) / Q, self.b.radius)
        return np.sqrt(self.intr.fx * self.intr.fy) * gap - self.margin_px


def eq47_gap_px(e1: EllipseMoments, e2: EllipseMoments, intr: Intrinsics) -> np.ndarray:
    """The paper's eq. (47): centre distance minus the two centre-to-boundary distances along
    the centre line [px] (necessary, not sufficient, for disjoint ellipses).

    Args:
        e1, e2: :func:`~vs_mujoco.planning.terms.ellipse_moments` of the two targets
            (normalised coordinates), each field (N,).
        intr: gives the px (fx, fy).

    Returns:
        (N,) [px], INVALID_PX where either image is not a real ellipse.
    """
    dx, dy = intr.fx * (e2.X - e1.X), intr.fy * (e2.Y - e1.Y)
    dist = np.hypot(dx, dy)
    ux, uy = dx / dist, dy / dist

    def reach(e: EllipseMoments) -> np.ndarray:  # 1 / sqrt(u^T S^-1 u), S the px shape matrix
        A, Bm, C = e.mu20 * intr.fx**2, e.mu11 * intr.fx * intr.fy, e.mu02 * intr.fy**2
        det = A * C - Bm * Bm
        return 1.0 / np.sqrt((C * ux * ux - 2 * Bm * ux * uy + A * uy * uy) / det)

    return np.where(e1.valid & e2.valid, dist - reach(e1) - reach(e2), INVALID_PX)


class Eq47Separation(TargetPair):
    """Targets ``a`` and ``b`` (indices ``ia``, ``ib`` in the model) whose images are apart by
    eq. (47), ``margin_px`` [px]; sampled only (no polynomial)."""

    what = "separation"

    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        return {}

    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        e1 = ellipse_moments(terms.targets[self.ia])
        e2 = ellipse_moments(terms.targets[self.ib])
        return eq47_gap_px(e1, e2, self.intr) - self.margin_px
