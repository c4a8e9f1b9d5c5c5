"""Lens distortion (vs_mujoco.geometry.distortion): the pixel undistortion against the model."""

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.distortion import distort_normalised, undistort_pixels

#: k1, k2, p1, p2, k3 of a moderate barrel lens
BARREL = [-0.25, 0.06, 0.002, -0.001, 0.0]


def test_undistort_pixels_inverts_the_distortion_model():
    intr = Intrinsics(330, 320, 321.0, 238.0, 640, 480)
    xy = np.random.default_rng(0).uniform([-0.9, -0.7], [0.9, 0.7], (500, 2))
    uv_d = intr.normalised_to_pixels(distort_normalised(xy, BARREL))
    np.testing.assert_allclose(undistort_pixels(uv_d, intr, BARREL),
                               intr.normalised_to_pixels(xy), atol=1e-6)
