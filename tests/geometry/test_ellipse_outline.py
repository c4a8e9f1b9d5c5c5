"""An ellipse's outline, units and JSON form, and the angular gap of two spheres' images, against
independent values: the outline's points on the conic, its orientation by the shoelace
formula, the JSON form against the axes it was built from, and the cone gap against the
smallest angle between the spheres' sampled silhouette rays (``tests/brute_force.py``).
"""

import numpy as np
import pytest
from brute_force import sphere_silhouette_rays

from vs_mujoco.geometry.projection import Ellipse, sphere_cone_gap


@pytest.mark.parametrize("angle", [0.0, 0.4, -1.2, np.pi / 2])
def test_boundary_points_lie_on_the_ellipse_counter_clockwise_in_a_y_up_view(angle):
    e = Ellipse.from_axes(320.0, 240.0, 80.0, 30.0, angle)
    P = e.boundary(360)
    assert P.shape == (360, 2)
    d = P - e.centroid
    q = np.einsum("ni,ij,nj->n", d, np.linalg.inv(e.shape_matrix), d)
    np.testing.assert_allclose(q, 1.0, rtol=1e-12)
    # drawn with v up (as a plot's y axis): the shoelace area of (u, v) is positive,
    # pi A B up to the polygon's error
    x, y = P[:, 0], P[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    np.testing.assert_allclose(area, np.pi * 80 * 30, rtol=1e-3)
    # evenly spread: no duplicate of the first point at the end
    assert np.linalg.norm(P[-1] - P[0]) > 0.5


def test_to_dict_gives_back_the_axes_and_the_moments():
    e = Ellipse.from_axes(100.0, 50.0, 40.0, 25.0, 0.3)
    d = e.to_dict()
    assert d["units"] == "px"
    np.testing.assert_allclose(d["center"], [100.0, 50.0])
    np.testing.assert_allclose(d["semi_axes"], [40.0, 25.0], rtol=1e-12)
    np.testing.assert_allclose(d["angle_rad"], 0.3, rtol=1e-12)
    np.testing.assert_allclose([d["mu20"], d["mu11"], d["mu02"]], [e.mu20, e.mu11, e.mu02])


def test_units_change_only_through_k_and_only_once():
    """px -> normalised -> px by hand (u = fx X + cx, moments times fx^2, fx fy, fy^2); each
    conversion refuses an ellipse already in its target units, naming them."""
    from vs_mujoco.exceptions import InvalidArgumentError
    from vs_mujoco.geometry.camera import Intrinsics

    intr = Intrinsics(fx=610.0, fy=540.0, cx=331.0, cy=228.0, width=640, height=480)
    e = Ellipse.from_axes(100.0, 50.0, 40.0, 25.0, 0.3)
    n = e.to_normalised(intr)
    assert n.units == "normalised"
    np.testing.assert_allclose([n.xc, n.yc, n.mu20, n.mu11, n.mu02],
                               [(100 - 331) / 610, (50 - 228) / 540, e.mu20 / 610**2,
                                e.mu11 / (610 * 540), e.mu02 / 540**2], rtol=1e-12)
    back = n.to_pixels(intr)
    assert back.units == "px"
    np.testing.assert_allclose([back.xc, back.yc, back.mu20, back.mu11, back.mu02],
                               [e.xc, e.yc, e.mu20, e.mu11, e.mu02], rtol=1e-12)
    with pytest.raises(InvalidArgumentError, match="^ellipse is already in px$"):
        e.to_pixels(intr)
    with pytest.raises(InvalidArgumentError, match="^ellipse is already in normalised$"):
        n.to_normalised(intr)


def _brute_gap(oa, ra, ob, rb):
    """Smallest angle [rad] between a silhouette ray of one sphere and one of the other."""
    A, B = (r / np.linalg.norm(r, axis=1, keepdims=True)
            for r in (sphere_silhouette_rays(oa, ra, 720), sphere_silhouette_rays(ob, rb, 720)))
    return float(np.arccos(np.clip(np.max(A @ B.T), -1.0, 1.0)))


def test_the_cone_gap_is_the_smallest_angle_between_the_silhouettes():
    rng = np.random.default_rng(2)
    n = 0
    centres_a, centres_b, gaps = [], [], []
    while n < 15:
        oa = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(0.5, 1.5)]
        ob = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(0.5, 1.5)]
        g = sphere_cone_gap(oa, 0.05, ob, 0.08)
        assert np.ndim(g) == 0
        if g > 0.01:
            np.testing.assert_allclose(g, _brute_gap(oa, 0.05, ob, 0.08), atol=2e-5)
            n += 1
        centres_a.append(oa)
        centres_b.append(ob)
        gaps.append(g)
    # (3, N) centres: the same gaps pose by pose
    np.testing.assert_allclose(sphere_cone_gap(np.array(centres_a).T, 0.05,
                                               np.array(centres_b).T, 0.08), gaps, rtol=1e-12)


def test_the_cone_gap_of_overlapping_or_nested_images_is_negative():
    o = np.array([0.02, -0.01, 0.8])
    # the same direction: minus the two half-angles
    np.testing.assert_allclose(sphere_cone_gap(o, 0.05, 2 * o, 0.08),
                               -np.arcsin(0.05 / np.linalg.norm(o))
                               - np.arcsin(0.08 / (2 * np.linalg.norm(o))), rtol=1e-12)
    # the camera inside a sphere: its half-angle is a right angle
    gap = sphere_cone_gap(np.array([0.0, 0.0, 0.03]), 0.05, o, 0.05)
    assert gap <= -np.pi / 2 + 1e-12


def test_the_cone_gap_stays_finite_where_rounding_leaves_the_valid_ranges():
    """Two centres on one ray (whose cosine may round above 1) and a camera inside either
    sphere (r / |o| > 1) give finite gaps, the latter at most -pi/2."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        o = rng.normal(size=3) + [0.0, 0.0, 3.0]
        k = rng.uniform(1.1, 3.0)
        gap = sphere_cone_gap(o, 0.01, k * o, 0.01)
        np.testing.assert_allclose(gap, -np.arcsin(0.01 / np.linalg.norm(o))
                                   - np.arcsin(0.01 / (k * np.linalg.norm(o))), atol=1e-7)
    inside = np.array([0.0, 0.0, 0.03])
    far = np.array([0.02, -0.01, 0.8])
    assert sphere_cone_gap(inside, 0.05, far, 0.05) <= -np.pi / 2 + 1e-12
    assert sphere_cone_gap(far, 0.05, inside, 0.05) <= -np.pi / 2 + 1e-12
