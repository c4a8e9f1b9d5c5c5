"""The pixel-weighted least-squares step shared by VVS (:mod:`vs_mujoco.perception.estimation`)
and IBVS (:mod:`vs_mujoco.servo.control`).
"""

from __future__ import annotations

import numpy as np

from vs_mujoco.exceptions import ControlError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout


def pixel_weighted_solve(L: np.ndarray, s: np.ndarray, s_star: np.ndarray,
                         layout: FeatureLayout, intr: Intrinsics, damping_px: float = 0.0
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least-squares step of eqs. (12) and (56) with every row in pixels: x (6,)
    minimising ``|D L x - e|``, with e (F,) the pixel error ``s - s_star`` and D the
    pixel-length Jacobian (so that the areas' 1/m00 do not drown the positions). Returns
    (x, e, D L). The IBVS twist is ``-lambda x``; VVS moves its virtual camera by the same.
    With ``damping_px`` > 0: the damped least squares ``|D L x - e|^2 + damping_px^2 |x|^2``.

    Raises:
        ControlError: the error or L is not finite, or the least squares fails.
    """
    err = layout.pixel_error(s, s_star, intr)
    if not np.all(np.isfinite(err)):
        raise ControlError(f"feature error is not finite ({_bad(err)})")
    Lpx = layout.pixel_length_jacobian(s, intr) @ np.asarray(L, dtype=float)
    if not np.all(np.isfinite(Lpx)):
        raise ControlError(f"interaction matrix is not finite ({_bad(Lpx)})")
    try:
        if damping_px > 0:
            A = np.vstack([Lpx, damping_px * np.eye(Lpx.shape[1])])
            x = np.linalg.lstsq(A, np.concatenate([err, np.zeros(Lpx.shape[1])]),
                                rcond=None)[0]
        else:
            x = np.linalg.lstsq(Lpx, err, rcond=None)[0]
    except np.linalg.LinAlgError as e:
        raise ControlError(f"IBVS least squares failed: {e}") from None
    return x, err, Lpx


def _bad(a: np.ndarray) -> str:
    """Where an array is not finite, in words."""
    idx = np.argwhere(~np.isfinite(np.atleast_1d(a)))
    return f"{len(idx)} non-finite entries, first at index {tuple(int(i) for i in idx[0])}"
