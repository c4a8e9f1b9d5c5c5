"""Analytic projections (vs_mujoco.geometry.projection) against brute-force projection of 3-D
samples."""

import numpy as np
import pytest
from brute_force import (
    circle_points,
    fit_conic,
    polygon_moments,
    polygon_signed_gap,
    project,
    random_circle,
    random_sphere,
    sphere_silhouette_rays,
)

from vs_mujoco.exceptions import InvalidArgumentError, ProjectionError
from vs_mujoco.geometry.projection import (
    Ellipse,
    ellipse_gap_px,
    ellipse_gaps_px,
    project_circle,
    project_sphere,
    smallest_gaps_px,
    sphere_ellipse_closed_form,
)

N = 200


def _compare(proj, XY):
    """Conic, centroid, moments, axes and extremes of ``proj`` vs the sampled outline XY."""
    k = proj.conic / np.linalg.norm(proj.conic)
    kf = fit_conic(XY)
    assert min(np.abs(k - kf).max(), np.abs(k + kf).max()) < 1e-8
    area, cx, cy, m20, m11, m02 = polygon_moments(XY)
    e = proj.ellipse
    scale = max(np.sqrt(m20), np.sqrt(m02))
    np.testing.assert_allclose([e.xc, e.yc], [cx, cy], atol=1e-7 * scale + 1e-12)
    np.testing.assert_allclose([e.mu20, e.mu11, e.mu02], [m20, m11, m02],
                               atol=1e-6 * scale**2)
    assert e.m00 == pytest.approx(area, rel=1e-6)
    # extremes: direct search over the dense outline
    xmax, ymax, xmin, ymin = e.extremes
    tol = 1e-5 * scale
    assert xmax == pytest.approx(XY[:, 0].max(), abs=tol)
    assert xmin == pytest.approx(XY[:, 0].min(), abs=tol)
    assert ymax == pytest.approx(XY[:, 1].max(), abs=tol)
    assert ymin == pytest.approx(XY[:, 1].min(), abs=tol)
    # semi-axes: the farthest and nearest outline points from the centroid
    d = np.linalg.norm(XY - [e.xc, e.yc], axis=1)
    A, B = e.semi_axes
    assert A >= B
    assert pytest.approx(d.max(), rel=1e-5) == A
    assert pytest.approx(d.min(), rel=1e-5) == B
    far = XY[np.argmax(d)] - [e.xc, e.yc]
    ang = np.arctan2(far[1], far[0])
    diff = (ang - e.angle + np.pi / 2) % np.pi - np.pi / 2
    if A / B > 1.001:
        assert abs(diff) < 1e-2


@pytest.mark.parametrize("oblique", [False, True])
def test_circle_projection_matches_sampled_outline(oblique):
    """Eq. (7) + (5) + (11): conic, centroid, moments, extremes equal the projected samples."""
    rng = np.random.default_rng(1 + oblique)
    for _ in range(N):
        c, n, r = random_circle(rng, oblique=oblique)
        proj = project_circle(c, n, r)
        _compare(proj, project(circle_points(c, n, r, 20000)))


@pytest.mark.parametrize("far", [False, True])
def test_sphere_projection_matches_sampled_silhouette(far):
    """Eq. (9): the sphere's outline from rays tangent to it, including far off-axis spheres."""
    rng = np.random.default_rng(3 + far)
    for _ in range(N):
        c, r = random_sphere(rng, far_off_axis=far)
        proj = project_sphere(c, r)
        _compare(proj, project(sphere_silhouette_rays(c, r, 20000)))


def test_circle_plane_inverse_depth_is_plane_point_on_centroid_ray():
    """1/z = a Xbar + b Ybar + c is the inverse depth of the circle's plane on the centroid ray."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        c, n, r = random_circle(rng)
        p = project_circle(c, n, r)
        ray = np.array([p.ellipse.xc, p.ellipse.yc, 1.0])
        z = (n @ c) / (n @ ray)  # ray point z*ray lies on the plane n.(P - c) = 0
        assert p.inv_z == pytest.approx(1.0 / z, rel=1e-12)


def test_sphere_limb_plane_and_depth():
    """Sect. 3: a, b, c = o/(|o|^2 - r^2); z on the centroid ray is zo - r^2/zo."""
    rng = np.random.default_rng(6)
    for _ in range(50):
        c, r = random_sphere(rng)
        p = project_sphere(c, r)
        assert 1.0 / p.inv_z == pytest.approx(c[2] - r * r / c[2], rel=1e-12)
        # the tangent points (limb) satisfy o.P = |o|^2 - r^2 ; check with sampled limb points
        rays = sphere_silhouette_rays(c, r, 64)
        t = (rays @ c)  # tangent point along each unit ray at distance (o.d)
        P = rays * t[:, None]
        np.testing.assert_allclose(P @ p.plane, 1.0, atol=1e-12)


def test_sphere_closed_form_corrected_eq10():
    """Corrected eq. (10): A with the squared term, phi = arctan(yo/xo), vs the conic route."""
    rng = np.random.default_rng(7)
    printed_err = []
    for _ in range(100):
        c, r = random_sphere(rng, far_off_axis=True)
        xc, yc, A, B, phi = sphere_ellipse_closed_form(c, r)
        e = project_sphere(c, r).ellipse
        Ae, Be = e.semi_axes
        assert (xc, yc) == pytest.approx((e.xc, e.yc), abs=1e-12)
        assert pytest.approx(Ae, rel=1e-10) == A
        assert pytest.approx(Be, rel=1e-10) == B
        assert (phi - e.angle + np.pi / 2) % np.pi - np.pi / 2 == pytest.approx(0, abs=1e-7)
        # the paper's printed A = sqrt(r^2 (|o|^2 - r^2) / (zo^2 - r^2)) is wrong
        printed = np.sqrt(r * r * (c @ c - r * r) / (c[2] ** 2 - r * r))
        printed_err.append(abs(printed - Ae) / Ae)
    assert max(printed_err) > 0.5


def test_ellipse_pixel_round_trip_and_axes():
    """to_pixels/to_normalised invert each other; from_axes gives back axes and angle."""
    from vs_mujoco.geometry.camera import Intrinsics

    intr = Intrinsics(448.0, 453.0, 399.0, 302.0, 800, 600)
    e = Ellipse.from_axes(0.1, -0.05, 0.2, 0.08, 0.4, units="normalised")
    A, B = e.semi_axes
    assert (A, B, e.angle) == pytest.approx((0.2, 0.08, 0.4))
    back = e.to_pixels(intr).to_normalised(intr)
    assert np.allclose([back.xc, back.yc, back.mu20, back.mu11, back.mu02],
                       [e.xc, e.yc, e.mu20, e.mu11, e.mu02])


def test_primitives_behind_camera_raise():
    """A sphere through the camera plane or a circle reaching behind it has no ellipse."""
    with pytest.raises(ProjectionError):
        project_sphere(np.array([0.0, 0.0, 0.05]), 0.1)
    with pytest.raises(ProjectionError):
        project_circle(np.array([0.0, 0.0, 0.05]), np.array([1.0, 0.0, 0.0]), 0.1)


def _outline(xc, yc, a, b, phi, n=600):
    """(n, 2) points of the ellipse of centre, semi-axes a, b and major-axis angle phi."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    u, v = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
    return np.array([xc, yc]) + np.outer(a * np.cos(t), u) + np.outer(b * np.sin(t), v)


def test_ellipse_gap_matches_minkowski_difference_of_sampled_outlines():
    """Random pairs apart, crossing and nested: the signed gap equals the origin's signed
    distance to the hull of the sampled outlines' Minkowski difference (the distance apart,
    minus the smallest separating translation when overlapping)."""
    rng = np.random.default_rng(11)
    kinds = {"apart": 0, "overlap": 0, "nested": 0}
    rows, refs = [], []
    for _ in range(150):
        p1 = (*rng.uniform(0, 120, 2), *sorted(rng.uniform(2, 45, 2))[::-1], rng.uniform(-3, 3))
        p2 = (*rng.uniform(0, 120, 2), *sorted(rng.uniform(2, 45, 2))[::-1], rng.uniform(-3, 3))
        if rng.uniform() < 0.2:  # the second one small, inside the first
            off = 0.2 * p1[3] * rng.uniform(-1, 1, 2)
            p2 = (p1[0] + off[0], p1[1] + off[1], 0.4 * p1[3], 0.3 * p1[3], rng.uniform(-3, 3))
        o1, o2 = _outline(*p1), _outline(*p2)
        refs.append(polygon_signed_gap(o1, o2))
        e1, e2 = Ellipse.from_axes(*p1), Ellipse.from_axes(*p2)
        rows.append([[e.xc, e.yc, e.mu20, e.mu11, e.mu02] for e in (e1, e2)])
        d = o2 - e1.centroid
        nested = np.all(np.einsum("ni,ij,nj->n", d, np.linalg.inv(e1.shape_matrix), d) < 1)
        kinds["nested" if nested else "overlap" if refs[-1] < 0 else "apart"] += 1
        assert ellipse_gap_px(e1, e2) == pytest.approx(refs[-1], abs=0.01)
    R = np.array(rows)
    np.testing.assert_allclose(ellipse_gaps_px(R[:, 0], R[:, 1]), refs, atol=0.01)
    assert min(kinds.values()) >= 15, kinds


def test_smallest_gaps_take_every_pair_of_a_row_and_skip_missing_ellipses():
    """Rows of four ellipses, some missing (NaN): each row's smallest gap is the least, over
    the pairs both present, of the sampled outlines' Minkowski-difference gap (300 points an
    outline: within 0.003 px of the true outline for these sizes); inf with fewer than two
    present."""
    rng = np.random.default_rng(5)
    E = np.full((12, 4, 5), np.nan)
    refs = np.full(12, np.inf)
    for n in range(12):
        params = [(*rng.uniform(0, 150, 2), *sorted(rng.uniform(3, 40, 2))[::-1],
                   rng.uniform(-3, 3)) for _ in range(4)]
        present = rng.uniform(size=4) < (0.3 if n < 3 else 0.8)
        for s, p in enumerate(params):
            if present[s]:
                E[n, s] = Ellipse.from_axes(*p).row
        for a in range(4):
            for b in range(a):
                if present[a] and present[b]:
                    refs[n] = min(refs[n], polygon_signed_gap(_outline(*params[a], n=300),
                                                              _outline(*params[b], n=300)))
    assert np.isinf(refs).sum() >= 1 and np.isfinite(refs).sum() >= 8
    np.testing.assert_allclose(smallest_gaps_px(E), refs, atol=0.01)
    assert smallest_gaps_px(E[:, :1]).tolist() == [np.inf] * 12
    with pytest.raises(InvalidArgumentError, match=r"\(N, S, 5\)"):
        smallest_gaps_px(E[0])


def test_circle_gap_is_centre_distance_minus_radii():
    """For circles the signed gap is |c1 - c2| - r1 - r2 in every case, concentric included
    (a small image inside a large one is overlapped by the sum of the radii)."""
    rng = np.random.default_rng(12)
    for d in [0.0, 1.0, 10.0, 35.0, 60.0, 200.0]:
        r1, r2 = rng.uniform(5, 30, 2)
        th = rng.uniform(-np.pi, np.pi)
        e1 = Ellipse.from_axes(10.0, 20.0, r1, r1, 0.0)
        e2 = Ellipse.from_axes(10.0 + d * np.cos(th), 20.0 + d * np.sin(th), r2, r2, 0.0)
        assert ellipse_gap_px(e1, e2) == pytest.approx(d - r1 - r2, abs=1e-6)


def test_ellipse_gap_refuses_mixed_units():
    e = Ellipse(0.0, 0.0, 1.0, 0.0, 1.0, "px")
    with pytest.raises(InvalidArgumentError, match="px and normalised"):
        ellipse_gap_px(e, Ellipse(0.0, 0.0, 1.0, 0.0, 1.0))
