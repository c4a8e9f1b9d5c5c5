"""The feature layout's pixel conversions and pixel lengths against the ellipse itself.

Each feature kind's values of a projected ellipse, taken to px by :class:`FeatureLayout`,
are compared with the same ellipse taken to px by :meth:`Ellipse.to_pixels` (centre, second
moments, area): the pixel lengths with the ellipse's semi-extents, its equal-area radius
sqrt(A B) and the documented mu11 / (2 n); their Jacobian with central differences
(``tests/brute_force.py``). Intrinsics with fx != fy and an off-centre principal point, so
that a swapped focal length or offset shows.
"""

import numpy as np
import pytest
from brute_force import central_difference

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import (
    FEATURE_SETS,
    FeatureLayout,
    add_uniform_noise,
    feature_kind,
    feature_values,
    interaction_matrix,
)
from vs_mujoco.geometry.projection import project_circle, project_sphere

INTR = Intrinsics(fx=610.0, fy=540.0, cx=331.0, cy=228.0, width=640, height=480)
SQUARE = Intrinsics(fx=600.0, fy=600.0, cx=331.0, cy=228.0, width=640, height=480)


def _projections():
    circle = project_circle(np.array([0.05, -0.03, 0.6]),
                            np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0]),
                            0.04)
    sphere = project_sphere(np.array([-0.08, 0.06, 0.7]), 0.05)
    return circle, sphere


def test_build_names_and_types_each_targets_rows():
    lay = FeatureLayout.build(["ring", "ball"], ["moments", "sphere"])
    assert lay.kinds == ("moments", "sphere")
    assert lay.types == ("x", "y", "mu20", "mu11", "mu02", "x", "y", "inv_m00")
    assert lay.names == ("ring.Xbar", "ring.Ybar", "ring.mu20", "ring.mu11", "ring.mu02",
                         "ball.Xbar", "ball.Ybar", "ball.inv_m00")
    np.testing.assert_array_equal(lay.target_index, [0, 0, 0, 0, 0, 1, 1, 1])
    assert lay.size == 8


def test_features_in_px_are_the_ellipse_in_px():
    circle, sphere = _projections()
    lay = FeatureLayout.build(["c", "s", "c2"], ["moments", "sphere", "circle"])
    s = np.concatenate([feature_values(circle, "moments"), feature_values(sphere, "sphere"),
                        feature_values(circle, "circle")])
    s_px = lay.to_pixels(s, INTR)
    ec, es = circle.ellipse.to_pixels(INTR), sphere.ellipse.to_pixels(INTR)
    xmax, ymax, xmin, ymin = ec.extremes
    expected = [ec.xc, ec.yc, ec.mu20, ec.mu11, ec.mu02, es.xc, es.yc, 1.0 / es.m00,
                ec.xc, ec.yc, xmax, ymax, xmin, ymin]
    np.testing.assert_allclose(s_px, expected, rtol=1e-12)
    np.testing.assert_allclose(lay.to_normalised(s_px, INTR), s, rtol=1e-12, atol=1e-15)
    # the pixel lengths: positions, the moments' semi-extents and mu11 / (2 n), the area's
    # equal-area radius sqrt(A B)
    ell = lay.pixel_lengths(s_px)
    n = np.sqrt((ec.mu20 + ec.mu02) / 2)
    A, B = es.semi_axes
    np.testing.assert_allclose(ell[:8], [ec.xc, ec.yc, np.sqrt(ec.mu20), ec.mu11 / (2 * n),
                                         np.sqrt(ec.mu02), es.xc, es.yc, np.sqrt(A * B)],
                               rtol=1e-12)
    np.testing.assert_allclose(ell[8:], s_px[8:], rtol=1e-15)


def test_the_mean_moment_in_px_for_square_pixels():
    _, sphere = _projections()
    lay = FeatureLayout.build(["s"], ["sphere_moments"])
    s_px = lay.to_pixels(feature_values(sphere, "sphere_moments"), SQUARE)
    e = sphere.ellipse.to_pixels(SQUARE)
    np.testing.assert_allclose(s_px, [e.xc, e.yc, (e.mu20 + e.mu02) / 2], rtol=1e-12)
    np.testing.assert_allclose(lay.pixel_lengths(s_px)[2], np.sqrt((e.mu20 + e.mu02) / 2),
                               rtol=1e-12)


def test_pixel_lengths_invert():
    lay = FeatureLayout.build(["a", "b", "c"], ["moments", "sphere", "sphere_moments"])
    rng = np.random.default_rng(0)
    s_px = np.column_stack([rng.uniform(0, 640, 20), rng.uniform(0, 480, 20),
                            rng.uniform(400, 900, 20), rng.uniform(-300, 300, 20),
                            rng.uniform(400, 900, 20), rng.uniform(0, 640, 20),
                            rng.uniform(0, 480, 20), rng.uniform(1e-4, 1e-3, 20),
                            rng.uniform(0, 640, 20), rng.uniform(0, 480, 20),
                            rng.uniform(100, 900, 20)])
    np.testing.assert_allclose(lay.from_pixel_lengths(lay.pixel_lengths(s_px)), s_px,
                               rtol=1e-12)


@pytest.mark.parametrize("kinds", [("moments", "sphere"), ("sphere_moments", "circle")])
def test_pixel_length_jacobian_matches_central_differences(kinds):
    circle, sphere = _projections()
    lay = FeatureLayout.build(["a", "b"], list(kinds))
    projs = {"moments": circle, "circle": circle, "sphere": sphere, "sphere_moments": sphere}
    s = np.concatenate([feature_values(projs[k], k) for k in kinds])

    def ell(x):
        return lay.pixel_lengths(lay.to_pixels(x, INTR))

    J = lay.pixel_length_jacobian(s, INTR)
    np.testing.assert_allclose(J, central_difference(ell, s, h=1e-8 * np.abs(s).max()),
                               rtol=1e-5, atol=1e-6 * np.abs(J).max())


def test_uniform_noise_moves_each_pixel_length_by_at_most_a():
    circle, sphere = _projections()
    lay = FeatureLayout.build(["c", "s"], ["moments", "sphere"])
    s = np.concatenate([feature_values(circle, "moments"), feature_values(sphere, "sphere")])
    rng = np.random.default_rng(1)
    ell0 = lay.pixel_lengths(lay.to_pixels(s, INTR))
    d = np.array([lay.pixel_lengths(lay.to_pixels(add_uniform_noise(s, lay, INTR, 0.7, rng),
                                                  INTR)) - ell0 for _ in range(400)])
    assert np.all(np.abs(d) <= 0.7 + 1e-9)
    assert np.all(np.max(d, axis=0) > 0.65) and np.all(np.min(d, axis=0) < -0.65)
    # independent per feature: over 400 draws a correlation's standard deviation is 0.05
    r = np.corrcoef(d.T)
    assert np.max(np.abs(r - np.eye(len(s)))) < 0.25
    same = add_uniform_noise(s, lay, INTR, 0.0, rng)
    np.testing.assert_array_equal(same, s)
    assert same is not s


def test_feature_kind_maps_each_choice_and_names_the_known_ones():
    for target, choices in FEATURE_SETS.items():
        for choice, kind in choices.items():
            assert feature_kind(target, choice) == kind
    assert feature_kind("circle", "extremes") == "circle"
    assert feature_kind("sphere", "moments") == "sphere_moments"
    with pytest.raises(InvalidArgumentError, match="no feature set 'corners' for a circle; "
                                                   "known: extremes, moments"):
        feature_kind("circle", "corners")
    with pytest.raises(InvalidArgumentError, match=r"for a cone; known: none \(target kinds"):
        feature_kind("cone", "moments")


@pytest.mark.parametrize("f", [feature_values, interaction_matrix])
def test_an_unknown_feature_kind_names_the_known_ones(f):
    circle, _ = _projections()
    with pytest.raises(InvalidArgumentError, match="unknown feature kind 'corners'; known: "
                                                   "circle, sphere, moments, sphere_moments"):
        f(circle, "corners")
