"""The common base of the planner's constraints, their units and the target pairs.

A :class:`Constraint` is one condition on the camera path, in two forms from one object:

* :meth:`Constraint.polynomials`: the polynomial(s) in the path abscissa w that must stay
  positive on [0, 1] (eq. 44), built with + - * from the shared terms of
  :mod:`vs_mujoco.planning.terms`: exact ``Chebyshev`` polynomials when the terms were built on
  :func:`~vs_mujoco.geometry.path.chebyshev_w`, their values when built on samples. Sampled-only
  constraints have none.
* :meth:`Constraint.margin`: the geometric margin on samples of w, in the constraint's
  ``unit`` (px in the image, m in space); >= 0 is satisfied.

The objective g* divides each margin by its unit's scale (:func:`unit_scale`: ``PX_SCALE`` px,
``M_SCALE`` m) so that margins in px and m compare.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.planning.terms import PathTerms, Term

__all__ = ["INVALID_PX", "M_SCALE", "PX_SCALE", "Constraint", "TargetPair", "pairs", "unit_scale"]

PX_SCALE = 100.0
M_SCALE = 0.1
INVALID_PX = -1e3  # margin given where the image is not a real ellipse


def unit_scale(unit: str) -> float:
    """The scale a margin in ``unit`` (``"px"`` or ``"m"``) is divided by in g*."""
    return PX_SCALE if unit == "px" else M_SCALE


def pairs(model: tuple[Target, ...], kind: str) -> list[tuple[tuple[int, Target],
                                                                tuple[int, Target]]]:
    """Every unordered pair of the model's targets of ``kind`` (``"sphere"`` or ``"circle"``):
    ``((i, a), (j, b))`` with i > j their indices in ``model``, in the planner's order."""
    idx = [(i, g) for i, g in enumerate(model) if g.kind == kind]
    return [(idx[u], idx[v]) for u in range(len(idx)) for v in range(u)]


class Constraint(ABC):
    """One planner constraint: its polynomials and its sampled margin.

    Subclasses set ``name`` (the margin's name in the plan: ``"<target>.<what>"``,
    ``"obstacle<j>"``, ``"<a>|<b>.occlusion"`` or ``"<a>|<b>.separation"``) and ``unit``
    (``"px"`` or ``"m"``), and define :meth:`polynomials` and :meth:`_margin`.
    """

    unit: str

    @property
    @abstractmethod
    def name(self) -> str:
        """The margin's name in the plan."""

    @property
    def scale(self) -> float:
        """The unit scale of the margin in g* (px or m)."""
        return unit_scale(self.unit)

    @abstractmethod
    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        """Polynomial name -> polynomial that must stay > 0 on [0, 1].

        Args:
            terms: :func:`~vs_mujoco.planning.terms.path_terms` of the path, on
                :func:`~vs_mujoco.geometry.path.chebyshev_w` (exact ``Chebyshev`` polynomials on
                [0, 1]; a constant may come out as a float) or on samples (values, (N,)).

        Returns:
            ``{}`` for a sampled-only constraint. Only the sign of a polynomial matters.
        """

    def margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        """The geometric margin [``unit``] on the samples: (N,), >= 0 where satisfied.

        Args:
            terms: :func:`~vs_mujoco.planning.terms.path_terms` of the path on samples w (N,).
        """
        with np.errstate(all="ignore"):
            return self._margin(terms)

    @abstractmethod
    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        """:meth:`margin` without the floating-point warnings switched off."""


@dataclass(frozen=True)
class TargetPair(Constraint):
    """A constraint on the images of two targets ``a`` and ``b`` (indices ``ia``, ``ib`` in the
    model): ``margin_px`` [px] apart, in px of ``intr``. Named ``"<a>|<b>.<what>"``."""

    ia: int
    a: Target
    ib: int
    b: Target
    intr: Intrinsics
    margin_px: float
    unit = "px"
    what = ""

    @property
    def name(self) -> str:
        return f"{self.a.name}|{self.b.name}.{self.what}"
