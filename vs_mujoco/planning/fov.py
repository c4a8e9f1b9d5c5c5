"""Field-of-view constraints g5..g8 (the paper's eqs. 36-43), with the sign conditions h5..h8
and g_d.

The image box is the true one (principal point where it is, eq. 36), in normalised
coordinates, shrunk by ``fov_margin_px``: (L, R, T, B) = (left, right, top, bottom). With the
ellipse terms of :mod:`vs_mujoco.planning.terms` (Xbar = Nx/g_d, mu20 = k1 V/g_d^3, ...), a
target's ellipse lies inside the box iff

* ``g_d > 0`` (a real ellipse; polynomial ``<target>.ellipse``),
* ``g5..g8 = g_d^3 ((zeta - Xbar)^2 - mu20) > 0`` for each border zeta (``<target>.fov_right``,
  ``fov_left``, ``fov_bottom``, ``fov_top``), and
* ``h5..h8``: the centroid on the inner side of each border (``<target>.fov_right_side``, ...),
  without which g5 > 0 also holds for an ellipse entirely outside the image.

The margin [px] is the smallest distance from the ellipse's extent (centroid +- sqrt(mu20),
sqrt(mu02)) to the shrunk box, INVALID_PX where the image is not a real ellipse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.planning.constraint import INVALID_PX, Constraint
from vs_mujoco.planning.terms import PathTerms, Term, ellipse_moments

__all__ = ["FieldOfView"]


@dataclass(frozen=True)
class FieldOfView(Constraint):
    """Target ``index`` of the model inside ``box`` (normalised (L, R, T, B), already shrunk by
    the margin), ``intr`` the (estimated) intrinsics giving the margin in px."""

    index: int
    target: Target
    box: tuple[float, float, float, float]
    intr: Intrinsics
    unit = "px"

    @property
    def name(self) -> str:
        return f"{self.target.name}.fov"

    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        p = terms.targets[self.index]
        k, gd, Nx, Ny, V = p.k, p.gd, p.Nx, p.Ny, p.V
        L, R, T, B = self.box
        nm = self.target.name
        return {
            f"{nm}.ellipse": gd,
            f"{nm}.fov_right": gd * (R * gd - Nx) * (R * gd - Nx) - k[1] * V,
            f"{nm}.fov_right_side": R * gd - Nx,
            f"{nm}.fov_left": gd * (Nx - L * gd) * (Nx - L * gd) - k[1] * V,
            f"{nm}.fov_left_side": Nx - L * gd,
            f"{nm}.fov_bottom": gd * (B * gd - Ny) * (B * gd - Ny) - k[0] * V,
            f"{nm}.fov_bottom_side": B * gd - Ny,
            f"{nm}.fov_top": gd * (Ny - T * gd) * (Ny - T * gd) - k[0] * V,
            f"{nm}.fov_top_side": Ny - T * gd,
        }

    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        e = ellipse_moments(terms.targets[self.index])
        X, Y, valid = e.X, e.Y, e.valid
        L, R, T, B = self.box
        intr = self.intr
        sx, sy = np.sqrt(np.where(valid, e.mu20, 1.0)), np.sqrt(np.where(valid, e.mu02, 1.0))
        fov = np.minimum.reduce([intr.fx * (R - X - sx), intr.fx * (X - sx - L),
                                 intr.fy * (B - Y - sy), intr.fy * (Y - sy - T)])
        return np.where(valid, fov, INVALID_PX)
