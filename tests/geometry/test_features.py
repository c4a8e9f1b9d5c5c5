"""Interaction matrices (vs_mujoco.geometry.features) against central finite differences of the
projection under small camera twists, the pixel conversions and noise model, and the feature
sets of [features] end to end."""

from pathlib import Path

import numpy as np
import pytest
from brute_force import (
    numeric_interaction,
    polygon_moments,
    project,
    random_circle,
    random_sphere,
    sphere_silhouette_rays,
)
from conftest import SCENES

from vs_mujoco.exceptions import SceneError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import (
    FeatureLayout,
    add_uniform_noise,
    centroid_rows,
    feature_values,
    interaction_matrix,
)
from vs_mujoco.geometry.projection import project_circle, project_sphere
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.scene.loader import load_scene

N = 120


def _rel_row_errors(L, Ln):
    return np.abs(L - Ln).max(axis=1) / np.abs(Ln).max(axis=1)


def _circle_f(c, n, r, kind):
    def f(R, t):  # camera moved by (R, t): points P -> R^T (P - t), normals n -> R^T n
        return feature_values(project_circle(R.T @ (c - t), R.T @ n, r), kind)
    return f


def _sphere_f(c, r, kind):
    def f(R, t):
        return feature_values(project_sphere(R.T @ (c - t), r), kind)
    return f


@pytest.mark.parametrize("kind", ["circle", "moments"])
def test_circle_interaction_matrices_match_finite_differences(kind):
    """Eqs. (15)-(17) for circles (with the corrected L_Ybar), every row, rel. error <= 1e-5."""
    rng = np.random.default_rng(11)
    worst = 0.0
    for i in range(N):
        c, n, r = random_circle(rng, oblique=i % 4 == 0)
        L = interaction_matrix(project_circle(c, n, r), kind)
        Ln = numeric_interaction(_circle_f(c, n, r, kind))
        worst = max(worst, _rel_row_errors(L, Ln).max())
    assert worst <= 1e-5


@pytest.mark.parametrize("kind", ["sphere", "sphere_moments", "circle", "moments"])
def test_sphere_interaction_matrices_match_finite_differences(kind):
    """Eqs. (15), (16), (19) for spheres with the limb-plane a, b, c, rel. error <= 1e-5."""
    rng = np.random.default_rng(12)
    worst = 0.0
    for i in range(N):
        c, r = random_sphere(rng, far_off_axis=i % 3 == 0)
        L = interaction_matrix(project_sphere(c, r), kind)
        Ln = numeric_interaction(_sphere_f(c, r, kind))
        worst = max(worst, _rel_row_errors(L, Ln).max())
    assert worst <= 1e-5


def test_paper_printed_L_Ybar_is_wrong():
    """Eq. (15) as printed (omega_x entry 1 + Ybar^2 - mu02) disagrees with finite differences."""
    rng = np.random.default_rng(13)
    c, n, r = random_circle(rng)
    p = project_circle(c, n, r)
    printed = centroid_rows(p)[1].copy()
    printed[3] = 1 + p.ellipse.yc**2 - p.ellipse.mu02
    Ln = numeric_interaction(_circle_f(c, n, r, "circle"))[1]
    assert abs(printed[3] - Ln[3]) > 100 * abs(centroid_rows(p)[1][3] - Ln[3])
    assert abs(printed[3] - Ln[3]) == pytest.approx(2 * p.ellipse.mu02, rel=1e-4)


def test_pixel_conversion_round_trip_and_units():
    """Pixel features: positions through K, 1/m00 through 1/(fx fy); pixel_error in px."""
    intr = Intrinsics(448.0, 453.0, 399.0, 302.0, 800, 600)
    rng = np.random.default_rng(14)
    c, r = random_sphere(rng)
    p = project_sphere(c, r)
    layout = FeatureLayout.build(["s"], ["sphere"])
    s = feature_values(p, "sphere")
    s_px = layout.to_pixels(s, intr)
    e_px = p.ellipse.to_pixels(intr)
    assert s_px[:2] == pytest.approx([e_px.xc, e_px.yc])
    assert s_px[2] == pytest.approx(1.0 / e_px.m00)
    np.testing.assert_allclose(layout.to_normalised(s_px, intr), s)
    # shifting the image by 1 px in u changes the error of Xbar by exactly 1 px
    s2 = s.copy()
    s2[0] += 1.0 / intr.fx
    assert layout.pixel_error(s2, s, intr)[0] == pytest.approx(1.0)


def test_uniform_noise_is_bounded_seeded_and_uniform():
    """Noise lies in [-a, a] px on every feature's pixel length, is seeded, and is not zero."""
    intr = Intrinsics(448.0, 453.0, 399.0, 302.0, 800, 600)
    rng = np.random.default_rng(15)
    c, n, r = random_circle(rng)
    layout = FeatureLayout.build(["c"], ["circle"])
    s = feature_values(project_circle(c, n, r), "circle")
    errs = np.array([layout.pixel_error(add_uniform_noise(s, layout, intr, 1.0,
                                                          np.random.default_rng(k)), s, intr)
                     for k in range(2000)])
    assert np.abs(errs).max() <= 1.0 + 1e-9
    assert np.abs(errs).max() > 0.99
    assert abs(errs.mean()) < 0.05
    assert np.var(errs) == pytest.approx(1 / 3, rel=0.1)  # variance of U(-1, 1)
    a = add_uniform_noise(s, layout, intr, 1.0, np.random.default_rng(3))
    b = add_uniform_noise(s, layout, intr, 1.0, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------- the feature sets, end to end
def _quick(tmp_path: Path, extra: str) -> Path:
    """The quick scene with tables appended."""
    p = tmp_path / "q.toml"
    p.write_text((SCENES / "quick.toml").read_text() + extra)
    return p


def test_moment_features_run_end_to_end_on_the_quick_scene(tmp_path):
    """Table 1's sphere moments servo the quick scene, and the reference starts at the moments
    of the spheres' silhouettes seen from F0: centroid and (mu20 + mu02) / 2 by Green's theorem
    on 4000 projected tangent rays (the inscribed polygon's moments are within 1e-6 relative)."""
    scene = load_scene(_quick(tmp_path, '\n[features]\nsphere = "moments"\n'))
    res = run_pipeline(scene, strategy="planned")
    assert res.record.status == "converged"
    lay = res.estimate.layout
    assert set(lay.kinds) == {"sphere_moments"}
    assert all(n.endswith(("Xbar", "Ybar", "mu_mean")) for n in lay.names)
    for i, g in enumerate(res.estimate.model):
        _, cx, cy, m20, _, m02 = polygon_moments(project(sphere_silhouette_rays(g.center,
                                                                                g.radius)))
        got = res.reference.features[0][lay.target_index == i]
        np.testing.assert_allclose(got[:2], [cx, cy], atol=1e-7)
        assert got[2] == pytest.approx(0.5 * (m20 + m02), rel=1e-5)


def test_circle_moments_run_end_to_end_on_a_circle_scene(tmp_path):
    """Table 1's circle moments (with mu11) servo a rotation-family circle scene; the loop's
    features are the moment vectors of the measured ellipses."""
    from vs_mujoco.studies.families import family_scene

    base = family_scene("rotation", "circles", 9001, tmp_path).read_text()
    p = tmp_path / "m.toml"
    p.write_text(base + '\n[features]\ncircle = "moments"\n')
    res = run_pipeline(load_scene(p), strategy="planned")
    assert res.record.status == "converged"
    lay = res.estimate.layout
    assert set(lay.kinds) == {"moments"}
    assert [n.split(".")[1] for n in lay.names[:5]] == ["Xbar", "Ybar", "mu20", "mu11", "mu02"]
    r = res.loop.record
    k = len(r["t"]) // 2
    e = r["ellipses_px"][k].reshape(-1, 5)[0]  # the first ring's fitted ellipse, px
    f = r["features_measured_px"][k][:5]  # its features, px (with 0.5 px of feature noise)
    np.testing.assert_allclose(f[:2], e[:2], atol=0.5 + 1e-9)
    np.testing.assert_allclose(np.sqrt(f[[2, 4]]), np.sqrt(e[[2, 4]]), atol=0.5 + 1e-9)
    n = np.sqrt(0.5 * (e[2] + e[4]))  # mu11's pixel length is mu11 / (2 n)
    assert abs(f[3] - e[3]) / (2 * n) <= 0.5 + 1e-6


def test_an_unknown_feature_set_names_the_choices(tmp_path):
    with pytest.raises(SceneError, match="features.circle") as e:
        load_scene(_quick(tmp_path, '\n[features]\ncircle = "corners"\n'))
    assert '"extremes"' in str(e.value) and '"moments"' in str(e.value)
