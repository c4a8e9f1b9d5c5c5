"""The damped least-squares inverse of the camera Jacobian and the exact null-space projector
of the joint command (:class:`vs_mujoco.servo.control.JointCommand`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_DAMPING", "NULL_TOL", "SINGULAR_REGION", "damped_pinv", "null_projector"]

#: below this smallest singular value of J the DLS damping grows, up to MAX_DAMPING.
SINGULAR_REGION = 0.04
MAX_DAMPING = 0.04
#: singular values of J below this [m/s or rad/s per rad/s] count as zero in the null-space
#: projector (a direction that moves the camera by less is left to the self-motion)
NULL_TOL = 1e-9


def null_projector(J: np.ndarray) -> np.ndarray:
    """The orthogonal projector (n, n) onto the null space of J (6, n), ``I - J^+ J`` with the
    exact (undamped) pseudo-inverse: a joint velocity it passes moves the camera by nothing,
    also near a singularity.

    The damped inverse's ``I - J_dls^+ J`` does not: it passes lambda^2 / (sigma^2 + lambda^2)
    of the self-motion along J's weak directions into the camera's motion. Near a singular
    configuration (sigma ~ 0.02, where the damping is about 0.035) the self-motion (mostly
    the climb away from the singularity) then holds the camera off its goal against the
    feedback, a few px from the desired view.
    """
    _, sv, Vt = np.linalg.svd(J)
    rank = int(np.sum(sv > NULL_TOL))
    V = Vt[:rank]
    return np.eye(J.shape[1]) - V.T @ V


def damped_pinv(J: np.ndarray, damping: float = 1e-3) -> tuple[np.ndarray, float]:
    """The damped least-squares inverse (n, 6) of the camera Jacobian J (6, n), and J's
    smallest singular value: ``J^T (J J^T + lambda^2 I)^-1``, with lambda^2 = damping^2 +
    (1 - (sigma_min / SINGULAR_REGION)^2) MAX_DAMPING^2 when sigma_min < SINGULAR_REGION
    (Nakamura-Hanafusa / Maciejewski-Klein), damping^2 elsewhere."""
    smin = float(np.linalg.svd(J, compute_uv=False)[-1])
    lam2 = damping**2
    if smin < SINGULAR_REGION:
        lam2 += (1.0 - (smin / SINGULAR_REGION) ** 2) * MAX_DAMPING**2
    JJt = J @ J.T + lam2 * np.eye(J.shape[0])
    return J.T @ np.linalg.solve(JJt, np.eye(J.shape[0])), smin
