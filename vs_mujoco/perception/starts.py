"""The starts of the virtual visual servoing (:mod:`vs_mujoco.perception.estimation`) besides
the initial camera frame F0 = {I, 0}: F0 rolled about its optical axis by the turn of the image
centroids, and F0 rotated rigidly about the targets' centroid at random. Poses are (4, 4), of
the virtual camera in F0 (OpenCV camera axes).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import make_transform
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.targets import project_targets, stacked_features

__all__ = ["random_starts", "roll_aligned_start"]


def random_starts(model: tuple[Target, ...], n: int, rng: np.random.Generator,
                  max_angle_rad: float = np.pi) -> list[np.ndarray]:
    """n poses of F0 rotated rigidly about the targets' centroid by random rotations (angle
    uniform up to ``max_angle_rad``, axis uniform): the targets stay in front of the camera."""
    c = np.mean([g.center for g in model], axis=0)
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.from_rotvec(axis * rng.uniform(0.0, max_angle_rad)).as_matrix()
        # rotate the camera about c: x -> R (x - c) + c
        out.append(make_transform(R, c - R @ c))
    return out


def roll_aligned_start(model: tuple[Target, ...], s_desired: np.ndarray,
                       layout: FeatureLayout) -> np.ndarray | None:
    """F0 rolled about its optical axis by the angle that best turns the targets' image
    centroids at F0 into the desired ones (2-D Procrustes about their means, in normalised
    coordinates), as a (4, 4) pose in F0; None with fewer than two targets or no image at F0.

    A large roll about the optical axis (the rotation family: 90-170 degrees) is outside the
    basin of the start at F0, and random starts seldom land near it. The image shows the roll
    directly: the centroids turn by theta in the image when the camera turns by -theta about
    z."""
    names = layout.names
    rows_x = [i for i, n in enumerate(names) if n.endswith(".Xbar")]
    rows_y = [i for i, n in enumerate(names) if n.endswith(".Ybar")]
    if len(rows_x) < 2 or len(rows_x) != len(rows_y):
        return None
    try:
        s0, _ = stacked_features(project_targets(model, np.eye(4)), layout)
    except ProjectionError:
        return None
    a = np.column_stack([s0[rows_x], s0[rows_y]])
    b = np.column_stack([s_desired[rows_x], s_desired[rows_y]])
    a, b = a - a.mean(axis=0), b - b.mean(axis=0)
    theta = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    return make_transform(Rotation.from_rotvec([0.0, 0.0, -theta]).as_matrix(), np.zeros(3))
