"""Circle separation (``circle_separation = true``): the images of two circles stay apart.

The paper's eq. (47) form of :mod:`vs_mujoco.planning.occlusion` applied to circle pairs: the
centre distance minus the two centre-to-boundary distances along the centre line [px], minus
``occlusion_margin_px``; necessary, not sufficient, for disjoint ellipses, on samples only.
"""

from __future__ import annotations

from vs_mujoco.planning.occlusion import Eq47Separation

__all__ = ["CircleSeparation"]


class CircleSeparation(Eq47Separation):
    """Circles ``a`` and ``b`` (indices ``ia``, ``ib`` in the model) whose images are
    ``margin_px`` [px] apart by eq. (47); sampled only (no polynomial). Named
    ``"<a>|<b>.separation"``, as the sphere pairs of ``occlusion = "paper"``."""
