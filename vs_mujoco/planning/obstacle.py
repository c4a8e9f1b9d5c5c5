"""Obstacle constraint g2 (the paper's eqs. 33-35): the camera centre t(w) stays at least the
safe distance S from each obstacle's centre l (both in F0).

Polynomial ``g2 = |l - t(w)|^2 - S^2`` (no rotation involved); margin [m] ``|l - t(w)| - S``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.primitives import Obstacle
from vs_mujoco.planning.constraint import Constraint
from vs_mujoco.planning.terms import PathTerms, Term, norm_sq

__all__ = ["ObstacleClearance"]


@dataclass(frozen=True)
class ObstacleClearance(Constraint):
    """Obstacle ``index`` of the problem (its ``safe_distance`` S [m], centre in F0)."""

    index: int
    obstacle: Obstacle
    unit = "m"

    @property
    def name(self) -> str:
        return f"obstacle{self.index}"

    def _distance_sq(self, terms: PathTerms[Term]) -> Term:
        """``|l - t(w)|^2`` [m^2]: a polynomial or (N,) values, as ``terms``."""
        return norm_sq([self.obstacle.center[i] - terms.t[i] for i in range(3)])

    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        # + 0 Q: a polynomial (not a constant) even where t(w) is constant
        return {self.name: self._distance_sq(terms) - self.obstacle.safe_distance**2
                + 0.0 * terms.Q}

    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        return np.sqrt(self._distance_sq(terms)) - self.obstacle.safe_distance + 0.0 * terms.w
