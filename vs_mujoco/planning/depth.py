"""Depth constraint g1 (the paper's eq. 32): each target stays in front of the camera.

Polynomial ``g1 = Q (z_o - r - margin)`` (a positive multiple, Q = |q(w)|^2, of the true
condition); margin [m] ``z_o - r - margin``, the same expression divided by Q. ``z_o`` is the
depth of the target's centre in the camera frame, ``r`` its radius, ``margin`` the planner's
``depth_margin``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.primitives import Target
from vs_mujoco.planning.constraint import Constraint
from vs_mujoco.planning.terms import PathTerms, Term

__all__ = ["Depth"]


@dataclass(frozen=True)
class Depth(Constraint):
    """Target ``index`` of the model, ``depth_margin`` [m] beyond its radius in front of the
    camera."""

    index: int
    target: Target
    depth_margin: float
    unit = "m"

    @property
    def name(self) -> str:
        return f"{self.target.name}.depth"

    def _value(self, terms: PathTerms[Term]) -> Term:
        """``Q (z_o - r - margin)``: a polynomial or (N,) values, as ``terms``."""
        x = terms.targets[self.index].x
        return x[2] - (self.target.radius + self.depth_margin) * terms.Q

    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        return {self.name: self._value(terms)}

    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        return self._value(terms) / terms.Q
