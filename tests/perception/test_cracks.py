"""Boundary cracks and the fits on them (perception/cracks.py), on label images drawn here
from pixel centres: a ring's cracks split into its outline and its inner edge by their
distance from the ring's centre, and ellipses fitted back to the outline they were drawn
from. (The crack table against a full scan, the fast outline and the coverage:
tests/perception/test_extraction.py.)"""

import numpy as np
import pytest

from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.perception.cracks import (
    MIN_EDGE_POINTS,
    CrackCandidates,
    CrackTable,
    fit_ellipse,
    same_selection,
)

C = (40.3, 35.6)  # the ring's centre [px]
R_OUT, R_IN = 20.0, 11.0


def _ring(shape=(72, 84)):
    """Label 1 where the pixel centre lies between the two circles, 0 elsewhere."""
    y, x = np.mgrid[:shape[0], :shape[1]]
    r = np.hypot(x - C[0], y - C[1])
    return ((r <= R_OUT) & (r > R_IN)).astype(np.int16)


def _candidates():
    cracks = CrackTable(_ring(), (0, 0)).of(1, [0])[0]
    cand = CrackCandidates(cracks)
    cand.freeze()
    return cand, np.hypot(cand.x - C[0], cand.y - C[1])


def test_a_rings_cracks_split_into_its_outline_and_its_hole():
    """Each crack midpoint lies half a pixel off a pixel centre, between the two circles'
    radii +- 1 px. With the outline known, the cracks stepping outwards and within 1 px of
    it are its points (those nearer the outer circle), and while no inner edge is fitted
    every crack stepping inwards is a hole candidate (those nearer the inner one); with both
    edges known, each side's within tolerance of its own edge."""
    cand, r = _candidates()
    mid = 0.5 * (R_OUT + R_IN)
    outer_true, inner_true = r > mid, r < mid
    assert outer_true.sum() > 100 and inner_true.sum() > 50
    assert np.all(np.abs(r[outer_true] - R_OUT) < 1.0)
    assert np.all(np.abs(r[inner_true] - R_IN) < 1.0)
    outer = Ellipse(C[0], C[1], R_OUT**2, 0.0, R_OUT**2, "px")
    inner = Ellipse(C[0], C[1], R_IN**2, 0.0, R_IN**2, "px")
    on, hole = cand.classify(outer, None, tol=2.0)
    np.testing.assert_array_equal(on, outer_true)
    np.testing.assert_array_equal(hole, inner_true)
    on2, hole2 = cand.classify(outer, inner, tol=2.0)
    np.testing.assert_array_equal(on2, outer_true)
    np.testing.assert_array_equal(hole2, inner_true)
    # an outline fitted 3 px too large holds none of the cracks within 1 px
    big = Ellipse(C[0], C[1], (R_OUT + 3) ** 2, 0.0, (R_OUT + 3) ** 2, "px")
    assert not cand.classify(big, None, tol=2.0)[0].any()
    # nothing fitted yet: nothing classified
    on0, hole0 = cand.classify(None, None, tol=2.0)
    assert not on0.any() and not hole0.any()


def test_cracks_towards_another_target_count_within_the_tolerance():
    """A second target (label 2) filling the hole: its cracks with the ring are pair
    cracks, taken for the inner edge where they lie within the tolerance of it (for a
    circle the crack's distance to the outline is |r - R|: checked at 0.3 px, which splits
    them, and at 1.5 px, which holds them all)."""
    lab = _ring()
    y, x = np.mgrid[:lab.shape[0], :lab.shape[1]]
    lab[np.hypot(x - C[0], y - C[1]) <= R_IN] = 2
    tab = CrackTable(lab, (0, 0))
    bg = tab.of(1, [0])[0]
    cand = CrackCandidates(bg)
    pts, dirs = tab.of(1, [2])[2]
    cand.add_pair(2, pts, dirs)
    cand.freeze()
    assert cand.n_enclosed == len(bg[0]) and cand.segments == {2: (len(bg[0]), cand.n)}
    inner = Ellipse(C[0], C[1], R_IN**2, 0.0, R_IN**2, "px")
    outer = Ellipse(C[0], C[1], R_OUT**2, 0.0, R_OUT**2, "px")
    pair = slice(cand.n_enclosed, cand.n)
    assert cand.classify(outer, inner, tol=1.5)[1][pair].all()
    r = np.hypot(pts[:, 0] - C[0], pts[:, 1] - C[1])
    near = np.abs(r - R_IN) < 0.3
    assert 0 < near.sum() < len(r)
    np.testing.assert_array_equal(cand.classify(outer, inner, tol=0.3)[1][pair], near)
    assert not cand.classify(outer, inner, tol=0.3)[0][pair].any()  # none on the outline


@pytest.mark.parametrize("a,b,deg", [(30.0, 12.0, 25.0), (18.0, 17.0, -70.0)])
def test_an_ellipse_fitted_to_its_outline(a, b, deg):
    """fit_ellipse on 200 points of a known ellipse gives it back (centre, semi-axes,
    angle) to 1e-3 px; fewer than MIN_EDGE_POINTS points: None."""
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    th = np.radians(deg)
    pts = np.column_stack([50 + a * np.cos(t) * np.cos(th) - b * np.sin(t) * np.sin(th),
                           40 + a * np.cos(t) * np.sin(th) + b * np.sin(t) * np.cos(th)])
    e = fit_ellipse(pts)
    assert e is not None and e.units == "px"
    np.testing.assert_allclose([e.xc, e.yc], [50, 40], atol=1e-3)
    np.testing.assert_allclose(e.semi_axes, [a, b], atol=1e-3)
    d = (e.angle - th + np.pi / 2) % np.pi - np.pi / 2
    assert abs(d) < 1e-3
    assert fit_ellipse(pts[:MIN_EDGE_POINTS]) is not None
    assert fit_ellipse(pts[:MIN_EDGE_POINTS - 1]) is None


def test_same_selection():
    a = np.array([True, False, True])
    assert same_selection(a, a.copy())
    assert not same_selection(a, ~a) and not same_selection(a, None)
    assert not same_selection(None, None)


def test_a_thin_rings_inner_edge_is_never_its_outline():
    """A ring 1.5 px wide (radii 20 and 18.5) around a target in its hole (label 2) and
    inside another target (label 3): with a 2 px tolerance the inner edge's cracks lie
    within it of the outline too, but they step inwards and are never taken for it; the
    cracks towards the outer target step outwards and are."""
    y, x = np.mgrid[:72, :84]
    r = np.hypot(x - C[0], y - C[1])
    lab = np.full(r.shape, 3, np.int16)
    lab[r <= R_OUT] = 1
    lab[r <= R_OUT - 1.5] = 2
    tab = CrackTable(lab, (0, 0))
    cand = CrackCandidates(tab.of(1, [0])[0])
    for j in (2, 3):
        cand.add_pair(j, *tab.of(1, [j])[j])
    cand.freeze()
    outer = Ellipse(C[0], C[1], R_OUT**2, 0.0, R_OUT**2, "px")
    inner_cracks, outer_cracks = (slice(*cand.segments[j]) for j in (2, 3))
    d_in = np.abs(np.hypot(cand.x - C[0], cand.y - C[1]) - R_OUT)[inner_cracks]
    assert np.all(d_in < 2.0)  # all within the tolerance of the outline
    on, _ = cand.classify(outer, None, tol=2.0)
    assert not on[inner_cracks].any() and on[outer_cracks].all()
