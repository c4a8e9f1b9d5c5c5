"""The polynomial camera path (vs_mujoco.geometry.path, eqs. 20-26) against the paper's formulas
written
out here, scipy's rotations and quadrature, and dense polylines."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from vs_mujoco.geometry.path import (
    E4,
    PolynomialPath,
    chebyshev_w,
    end_quaternion,
    path_pose,
    scaled_rotation_transpose_apply,
)

DEGREES = [(1, 1), (2, 1), (1, 2), (2, 2), (3, 2), (2, 4), (4, 3), (6, 6)]


def _random_end(rng, max_angle=2.5):
    rv = rng.normal(size=3)
    rv *= rng.uniform(0.1, max_angle) / np.linalg.norm(rv)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    T[:3, 3] = rng.uniform(-0.4, 0.4, 3)
    return T


def _random_path(rng, sigma, tau, scale=0.3):
    T = _random_end(rng)
    return PolynomialPath(T, sigma, tau, rng.normal(scale=scale, size=(sigma - 1, 4)),
                          rng.normal(scale=scale, size=(tau - 1, 3)))


def _t_ref(path, w):
    """t(w) = sum_k d_k (w^k - w^tau) + t* w^tau (eq. 20's form, written out)."""
    w = np.asarray(w, float)[..., None]
    out = path.T_end[:3, 3] * w**path.tau
    for k in range(1, path.tau):
        out = out + path.d[k - 1] * (w**k - w**path.tau)
    return out


def _dt_ref(path, w):
    """dt/dw of :func:`_t_ref`, differentiated by hand."""
    tau = path.tau
    out = tau * path.T_end[:3, 3] * w ** (tau - 1)
    for k in range(1, tau):
        out = out + path.d[k - 1] * (k * w ** (k - 1) - tau * w ** (tau - 1))
    return out


def _q_end_ref(T):
    """q* from scipy with the scalar made >= 0."""
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return q * np.sign(q[3]) if q[3] != 0 else q


def _q_ref(path, w):
    w = np.asarray(w, float)[..., None]
    qe = _q_end_ref(path.T_end)
    out = np.array([0.0, 0.0, 0.0, 1.0]) + (qe - [0, 0, 0, 1]) * w**path.sigma
    for k in range(1, path.sigma):
        out = out + path.b[k - 1] * (w**k - w**path.sigma)
    return out


@pytest.mark.parametrize(("sigma", "tau"), DEGREES)
def test_boundary_conditions_hold_for_any_free_coefficients(sigma, tau):
    """F(0) = {I, 0} and F(1) = F* (eq. 20) whatever b and d."""
    rng = np.random.default_rng(10 * sigma + tau)
    for _ in range(5):
        p = _random_path(rng, sigma, tau, scale=1.0)
        np.testing.assert_allclose(p.pose(0.0), np.eye(4), atol=1e-15)
        np.testing.assert_allclose(p.pose(1.0), p.T_end, atol=1e-12)
        np.testing.assert_allclose(np.stack(p.q(1.0)), _q_end_ref(p.T_end), atol=1e-15)
        np.testing.assert_allclose(np.stack(p.q(0.0)), [0, 0, 0, 1], atol=0)


@pytest.mark.parametrize(("sigma", "tau"), DEGREES)
def test_q_and_t_are_the_papers_polynomials(sigma, tau):
    """q(w) and t(w) at random w equal the formulas of eq. (20) evaluated here; the pose's
    rotation is that of q/|q| (scipy) and its translation t(w)."""
    rng = np.random.default_rng(100 + 10 * sigma + tau)
    p = _random_path(rng, sigma, tau)
    w = rng.uniform(0, 1, 50)
    q = np.stack(p.q(w), axis=-1)
    np.testing.assert_allclose(q, _q_ref(p, w), atol=1e-14)
    np.testing.assert_allclose(np.stack(p.t(w), axis=-1), _t_ref(p, w), atol=1e-14)
    T = p.poses(w)
    R_ref = Rotation.from_quat(q / np.linalg.norm(q, axis=1, keepdims=True)).as_matrix()
    np.testing.assert_allclose(T[:, :3, :3], R_ref, atol=1e-14)
    np.testing.assert_allclose(T[:, :3, 3], _t_ref(p, w), atol=1e-14)


def test_sigma_tau_2_is_eq_23():
    """For sigma = tau = 2: q(w) = (q* - b - e4) w^2 + b w + e4, t(w) = (t* - d) w^2 + d w
    (eq. 23, U = [q* - b - e4, b, e4], V = [t* - d, d, 0]); path_pose is that path."""
    rng = np.random.default_rng(7)
    T = _random_end(rng)
    b, d = rng.normal(size=4), rng.normal(size=3)
    p = PolynomialPath(T, 2, 2, b, d)
    qe = _q_end_ref(T)
    for w in rng.uniform(0, 1, 10):
        np.testing.assert_allclose(np.stack(p.q(w)), (qe - b - E4) * w**2 + b * w + E4,
                                   atol=1e-14)
        np.testing.assert_allclose(np.stack(p.t(w)), (T[:3, 3] - d) * w**2 + d * w,
                                   atol=1e-14)
        np.testing.assert_allclose(path_pose(T, w, b, d), p.pose(w), atol=1e-15)


@pytest.mark.parametrize(("sigma", "tau"), DEGREES)
def test_poses_are_proper_rigid_transforms(sigma, tau):
    rng = np.random.default_rng(200 + 10 * sigma + tau)
    p = _random_path(rng, sigma, tau, scale=1.0)
    T = p.poses(np.linspace(0, 1, 101))
    R = T[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3),
                                                                               R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(T[:, 3], np.broadcast_to([0, 0, 0, 1], (101, 4)))


@pytest.mark.parametrize(("sigma", "tau"), [(2, 2), (3, 3), (2, 5)])
def test_length_is_the_arc_length(sigma, tau):
    """length() vs the exact arc length (adaptive quadrature of |dt/dw|, derivative by hand)
    and vs a polyline through 200001 points of t(w) written out here."""
    rng = np.random.default_rng(300 + 10 * sigma + tau)
    p = _random_path(rng, sigma, tau, scale=0.5)
    exact = quad(lambda w: np.linalg.norm(_dt_ref(p, w)), 0, 1, epsabs=1e-13, epsrel=1e-12,
                 limit=200)[0]
    pts = _t_ref(p, np.linspace(0, 1, 200001))
    dense = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    assert dense == pytest.approx(exact, rel=1e-9)
    assert p.length() == pytest.approx(exact, rel=1e-5)
    assert p.length(20001) == pytest.approx(exact, rel=1e-7)
    assert p.length() <= exact  # a polyline is never longer than the curve


@pytest.mark.parametrize("tau", [1, 2, 4])
def test_straight_path(tau):
    """tau = 1, or d = 0 (straight_line), keeps the camera on the segment from 0 to t*,
    moving monotonically: its length is |t*|, whatever the rotation coefficients."""
    rng = np.random.default_rng(400 + tau)
    T = _random_end(rng)
    t_end = T[:3, 3]
    p = PolynomialPath(T, 3, tau, rng.normal(size=(2, 4)), rng.normal(size=(tau - 1, 3)))
    x = np.r_[rng.normal(size=8), rng.normal(size=3 * (tau - 1))]
    s = p.with_free(x, straight_line=True)
    np.testing.assert_array_equal(s.d, np.zeros((tau - 1, 3)))
    np.testing.assert_array_equal(s.b.ravel(), x[:8])
    np.testing.assert_array_equal(s.free(straight_line=True), x[:8])
    w = np.linspace(0, 1, 501)
    pos = s.poses(w)[:, :3, 3]
    u = t_end / np.linalg.norm(t_end)
    along = pos @ u
    np.testing.assert_allclose(pos, along[:, None] * u, atol=1e-14)  # on the line
    assert np.all(np.diff(along) >= 0) and along[0] == 0
    assert along[-1] == pytest.approx(np.linalg.norm(t_end), rel=1e-14)
    np.testing.assert_allclose(along, np.linalg.norm(t_end) * w**tau, atol=1e-14)
    assert s.length() == pytest.approx(np.linalg.norm(t_end), rel=1e-12)
    # the rotation still follows b: the same b gives the same orientations
    np.testing.assert_allclose(s.poses(w)[:, :3, :3],
                               PolynomialPath(T, 3, tau, x[:8]).poses(w)[:, :3, :3], atol=0)


def test_free_and_with_free_round_trip():
    rng = np.random.default_rng(8)
    p = _random_path(rng, 3, 4)
    x = p.free()
    assert x.shape == (4 * 2 + 3 * 3,)
    q = p.with_free(x)
    np.testing.assert_array_equal(q.b, p.b)
    np.testing.assert_array_equal(q.d, p.d)
    np.testing.assert_array_equal(q.q_end, p.q_end)
    np.testing.assert_array_equal(q.poses([0.3, 0.7]), p.poses([0.3, 0.7]))


def test_end_quaternion_takes_the_short_way():
    """q* is unit with scalar >= 0 and represents R (scipy), for angles up to pi."""
    rng = np.random.default_rng(9)
    for angle in (0.0, 0.5, 2.0, 3.0, np.pi - 1e-9):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.from_rotvec(angle * axis).as_matrix()
        q = end_quaternion(R)
        assert np.linalg.norm(q) == pytest.approx(1.0) and q[3] >= 0
        np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-12)
        assert q[3] == pytest.approx(np.cos(angle / 2), abs=1e-9)


def test_scaled_rotation_transpose_apply():
    """Rt^T p with Rt = |q|^2 Rot(q/|q|) (eq. 25) for non-unit q, vs scipy."""
    rng = np.random.default_rng(10)
    for _ in range(20):
        q = rng.normal(size=4) * rng.uniform(0.2, 3)
        p = rng.normal(size=3)
        ref = (q @ q) * Rotation.from_quat(q / np.linalg.norm(q)).as_matrix().T @ p
        np.testing.assert_allclose(scaled_rotation_transpose_apply(q, p), ref, atol=1e-12)


def test_chebyshev_polynomials_agree_with_sampled_evaluation():
    """The same q(w), t(w) code builds exact polynomials of w on [0, 1] (Chebyshev basis) that
    agree with the pointwise values, and products (eq. 25) have the expected degree."""
    rng = np.random.default_rng(11)
    p = _random_path(rng, 3, 4)
    w_poly = chebyshev_w()
    w = rng.uniform(0, 1, 30)
    for poly, vals in zip(p.q(w_poly) + p.t(w_poly), p.q(w) + p.t(w), strict=True):
        np.testing.assert_allclose(poly(w), vals, atol=1e-12)
    qp, tp = p.q(w_poly), p.t(w_poly)
    rt = scaled_rotation_transpose_apply(qp, tp)
    assert max(r.degree() for r in rt) <= 2 * 3 + 4
    qv, tv = np.stack(p.q(w), -1), np.stack(p.t(w), -1)
    for i, wi in enumerate(w):
        ref = (qv[i] @ qv[i]) * Rotation.from_quat(qv[i] / np.linalg.norm(qv[i])).as_matrix().T \
            @ tv[i]
        np.testing.assert_allclose([r(wi) for r in rt], ref, atol=1e-11)
