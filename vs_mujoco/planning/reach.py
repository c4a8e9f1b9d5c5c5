"""The arm's reach: the wrist point of the camera pose stays within the arm's reach.

The wrist point (:meth:`vs_mujoco.sim.robot.Kinematics.wrist_in_camera`, fixed in the camera
frame ``p_c``) is at ``W(w) = t(w) + R(w) p_c`` in F0; the arm reaches it only within
``radius`` of the shoulder ``s`` (in F0). With the scaled rotation ``Rt = Q R`` of eq. (25)
(``Q = |q(w)|^2``) the condition is the polynomial ``radius^2 Q^2 - |Q (t - s) + Rt p_c|^2``
(a positive multiple, Q^2, of ``radius^2 - |W - s|^2``); margin [m] ``radius - |W - s|``.

It is a necessary condition (inside it the IK may still fail on the joint limits), so a path
that keeps it is still checked on the arm (:func:`vs_mujoco.planning.arm.check_reachable`); it
steers the optimiser away from paths the arm cannot take at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.path import scaled_rotation_transpose_apply
from vs_mujoco.planning.constraint import Constraint
from vs_mujoco.planning.terms import PathTerms, Term, norm_sq

__all__ = ["ArmReach", "Reach"]


@dataclass(frozen=True)
class Reach:
    """The arm's reach in F0.

    Attributes:
        shoulder: (3,) the centre the reach is measured from [m], in F0 (the planner's) or
            the world.
        wrist_in_camera: (3,) the wrist point in the camera frame (OpenCV axes) [m].
        radius: the wrist point's largest distance from the shoulder [m].
    """

    shoulder: np.ndarray
    wrist_in_camera: np.ndarray
    radius: float

    def distance(self, T_camera: np.ndarray) -> float:
        """The wrist point's distance [m] from the shoulder at a camera pose (4, 4), in the
        frame the shoulder is given in (F0 for the planner, the world for the generators)."""
        T = np.asarray(T_camera, dtype=float)
        return float(np.linalg.norm(T[:3, :3] @ self.wrist_in_camera + T[:3, 3]
                                    - self.shoulder))


@dataclass(frozen=True)
class ArmReach(Constraint):
    """The wrist point within ``reach.radius`` of the shoulder (``reach``, in F0)."""

    reach: Reach
    unit = "m"

    @property
    def name(self) -> str:
        return "arm.reach"

    def _scaled_offset(self, terms: PathTerms[Term]) -> list[Term]:
        """``Q (t - s) + Rt p_c`` (3 terms): Q times the wrist point's offset from the
        shoulder. ``Rt p = Rt(q*)^T p`` with the conjugate quaternion q*."""
        q = terms.q
        rp = scaled_rotation_transpose_apply([-q[0], -q[1], -q[2], q[3]],
                                             list(self.reach.wrist_in_camera))
        Q, t, s = terms.Q, terms.t, self.reach.shoulder
        return [Q * (t[i] - s[i]) + rp[i] for i in range(3)]

    def polynomials(self, terms: PathTerms[Term]) -> dict[str, Term]:
        Q = terms.Q
        return {self.name: self.reach.radius**2 * Q * Q - norm_sq(self._scaled_offset(terms))}

    def _margin(self, terms: PathTerms[np.ndarray]) -> np.ndarray:
        return self.reach.radius - np.sqrt(norm_sq(self._scaled_offset(terms))) / terms.Q
