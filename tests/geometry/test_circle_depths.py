"""A circle's depths: the lowest point that decides whether it has an image, and the plane
1/z = a X + b Y + c its projection carries, against the circle's points sampled in 3-D
(``tests/brute_force.py``)."""

import numpy as np
import pytest
from brute_force import circle_points

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.geometry.projection import project_circle


def _circle(rng):
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    return np.r_[rng.uniform(-0.2, 0.2, 2), rng.uniform(0.3, 1.0)], n, rng.uniform(0.03, 0.2)


def test_a_circle_reaching_behind_the_camera_is_refused_with_its_lowest_depth():
    rng = np.random.default_rng(0)
    n_front = n_behind = 0
    while min(n_front, n_behind) < 10:
        c, n, r = _circle(rng)
        z_min = np.min(circle_points(c, n, r, 20000)[:, 2])
        # move the circle so that its lowest point is 1 cm in front of or behind the camera
        for dz in (0.01, -0.01):
            c2 = c + [0.0, 0.0, dz - z_min]
            if dz > 0:
                project_circle(c2, n, r)
                n_front += 1
            else:
                with pytest.raises(ProjectionError, match=r"lowest depth -0\.01 m"):
                    project_circle(c2, n, r)
                n_behind += 1


def test_the_plane_gives_the_inverse_depth_of_every_point_of_the_circle():
    rng = np.random.default_rng(1)
    for _ in range(10):
        c, n, r = _circle(rng)
        c[2] += 1.0
        p = project_circle(c, n, r)
        P = circle_points(c, n, r, 200)
        XY1 = np.column_stack([P[:, :2] / P[:, 2:], np.ones(len(P))])
        np.testing.assert_allclose(XY1 @ p.plane, 1.0 / P[:, 2], rtol=1e-10)
