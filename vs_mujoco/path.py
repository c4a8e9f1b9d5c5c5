"""The paper's polynomial camera path (eqs. 20-23), evaluated as poses.

Quaternions are (x, y, z, w), vector part first and scalar last, as in the paper's eq. (21).
With ``U = [q - b - e4, b, e4]`` and ``V = [t - d, d, 0]`` (sigma = tau = 2), ``q(w)`` is not
unit: eq. (25) gives ``|q(w)|^2`` times a rotation, so the pose at w uses ``q(w) / |q(w)|``.
b = d = 0 is the paper's "straight" path.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .frames import make_transform


def path_pose(T_initial_desired: np.ndarray, w: float, b: np.ndarray | None = None,
              d: np.ndarray | None = None) -> np.ndarray:
    """Camera pose (4, 4) at abscissa w in [0, 1], in the initial camera frame."""
    q_end = Rotation.from_matrix(T_initial_desired[:3, :3]).as_quat()
    if q_end[3] < 0:
        q_end = -q_end  # the shorter way round
    t_end = T_initial_desired[:3, 3]
    b = np.zeros(4) if b is None else np.asarray(b, dtype=float)
    d = np.zeros(3) if d is None else np.asarray(d, dtype=float)
    e4 = np.array([0.0, 0.0, 0.0, 1.0])
    q = (q_end - b - e4) * w * w + b * w + e4
    t = (t_end - d) * w * w + d * w
    return make_transform(Rotation.from_quat(q / np.linalg.norm(q)).as_matrix(), t)
