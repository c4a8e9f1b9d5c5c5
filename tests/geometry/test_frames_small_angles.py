"""The SE(3) exponential below its small-angle threshold, to the last bits.

For |omega| < 1e-9 rad, :func:`se3_exp` uses the first-order series R = I + [w]x,
V = I + [w]x / 2. The first-order terms are about |omega| |v| ~ 1e-10 m there, far below
``test_frames``'s tolerance (its ``assert_allclose`` has the default rtol 1e-7), so they are
checked here with no relative tolerance against two references: scipy's matrix exponential
of the 4x4 twist matrix, and the series written out to second order.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from vs_mujoco.geometry.frames import se3_exp


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@pytest.mark.parametrize("angle", [1e-10, 4e-10, 9.9e-10])
def test_small_rotations_keep_the_first_order_terms(angle):
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= angle / np.linalg.norm(w)
        v = rng.uniform(-1, 1, 3)
        M = np.zeros((4, 4))
        M[:3, :3], M[:3, 3] = _hat(w), v
        T = se3_exp(np.r_[v, w])
        W = _hat(w)
        series = v + W @ v / 2 + W @ W @ v / 6
        # the second-order term is ~ angle^2 ~ 1e-18: below a double's resolution of 1 m
        np.testing.assert_allclose(T[:3, 3], series, rtol=0, atol=1e-15)
        np.testing.assert_allclose(T, expm(M), rtol=0, atol=1e-15)
        # the first-order terms are there (they are 1e5 times the tolerance)
        assert np.linalg.norm(T[:3, 3] - v) > 1e3 * 1e-15 * (angle / 1e-10)

