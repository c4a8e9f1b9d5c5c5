"""Rigid-body helpers (vs_mujoco.geometry.frames) against independent references: the matrix
exponential (scipy.linalg.expm), numpy's inverse, scipy's Rotation, MuJoCo's own quaternion
and camera conventions."""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from vs_mujoco.geometry.frames import (
    R_MJCAM_CVCAM,
    invert_transform,
    make_transform,
    matrix_to_rotvec,
    pose_error,
    quat_wxyz_from_matrix,
    rotvec_to_matrix,
    se3_exp,
    skew,
    transform_from_rotvec,
)


def _hat(w):
    """[w]x written out (not frames.skew)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _twist_matrix(xi):
    """The 4x4 se(3) matrix [[w]x, v; 0, 0] of a twist [v, w]."""
    M = np.zeros((4, 4))
    M[:3, :3] = _hat(xi[3:])
    M[:3, 3] = xi[:3]
    return M


def _random_rigid(rng, max_angle=np.pi):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    T = np.eye(4)
    T[:3, :3] = expm(_hat(axis * rng.uniform(0, max_angle)))
    T[:3, 3] = rng.uniform(-1, 1, 3)
    return T


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)
        np.testing.assert_array_equal(skew(a), -skew(a).T)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-10, 1.01e-9, 1e-8, 1e-6, 1e-4, 0.999e-2, 1.001e-2,
                                   0.3, 1.0, 2.5, np.pi - 1e-6, 4.0, 7.0])
def test_se3_exp_matches_the_matrix_exponential(angle):
    """Closed form vs expm of the twist matrix to 1e-12 absolute (no relative slack), over
    rotation angles from 0 through the small angles where 1 - cos and t - sin t cancel, both
    sides of the series threshold, pi and beyond, translations up to 1 m."""
    rng = np.random.default_rng(int(angle * 1000) % 2**31)
    for _ in range(10):
        w = rng.normal(size=3)
        w *= angle / np.linalg.norm(w)
        xi = np.r_[rng.uniform(-1, 1, 3), w]
        T = se3_exp(xi)
        np.testing.assert_allclose(T, expm(_twist_matrix(xi)), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_se3_exp_is_the_constant_twist_motion():
    """exp(xi) composed with itself is exp(2 xi) (a one-parameter subgroup), and the body
    twist recovered by central differences of exp(h xi) at h = 0 is xi."""
    rng = np.random.default_rng(1)
    for _ in range(10):
        xi = np.r_[rng.uniform(-0.5, 0.5, 3), rng.uniform(-1, 1, 3)]
        np.testing.assert_allclose(se3_exp(xi) @ se3_exp(xi), se3_exp(2 * xi), atol=1e-12)
        h = 1e-6
        D = (se3_exp(h * xi) - se3_exp(-h * xi)) / (2 * h)
        np.testing.assert_allclose(D, _twist_matrix(xi), atol=1e-8)


def test_rotvec_matrix_round_trip():
    """rotvec_to_matrix is exp([r]x) (expm); matrix_to_rotvec inverts it for |r| < pi, and
    for |r| > pi returns the equivalent r (1 - 2 pi / |r|) of norm <= pi."""
    rng = np.random.default_rng(2)
    for angle in (0.0, 1e-8, 0.5, 2.0, np.pi - 1e-4, np.pi + 0.5, 5.0):
        for _ in range(5):
            r = rng.normal(size=3)
            r *= angle / max(np.linalg.norm(r), 1e-300)
            R = rotvec_to_matrix(r)
            np.testing.assert_allclose(R, expm(_hat(r)), rtol=0, atol=1e-12)
            back = matrix_to_rotvec(expm(_hat(r)))
            assert np.linalg.norm(back) <= np.pi + 1e-12
            expect = r if angle < np.pi else r * (1 - 2 * np.pi / angle)
            np.testing.assert_allclose(back, expect, atol=1e-8)
            # scipy's reading of the same matrix agrees
            np.testing.assert_allclose(Rotation.from_rotvec(back).as_matrix(), R, atol=1e-12)


def test_transform_builders():
    rng = np.random.default_rng(3)
    r, t = rng.normal(size=3), rng.normal(size=3)
    T = transform_from_rotvec(r, t)
    np.testing.assert_allclose(T[:3, :3], expm(_hat(r)), atol=1e-12)
    np.testing.assert_array_equal(T[:3, 3], t)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(make_transform(T[:3, :3], t), T)


def test_invert_transform_is_the_matrix_inverse():
    rng = np.random.default_rng(4)
    for _ in range(20):
        T = _random_rigid(rng)
        Ti = invert_transform(T)
        np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=1e-12)
        np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-12)
        p = rng.normal(size=3)
        np.testing.assert_allclose(Ti[:3, :3] @ (T[:3, :3] @ p + T[:3, 3]) + Ti[:3, 3], p,
                                   atol=1e-12)


def test_pose_error_of_known_offsets():
    """Poses offset by a known translation and a rotation of known angle about any axis, on
    either side: the errors are |dt| and the angle (below pi), symmetric in the arguments."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        T_a = _random_rigid(rng)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, np.pi - 1e-3)
        dt = rng.normal(size=3) * rng.uniform(0, 0.5)
        T_b = T_a.copy()
        T_b[:3, :3] = T_a[:3, :3] @ expm(_hat(angle * axis))
        T_b[:3, 3] += dt
        et, er = pose_error(T_a, T_b)
        assert et == pytest.approx(np.linalg.norm(dt), abs=1e-12)
        assert er == pytest.approx(angle, abs=1e-9)
        assert pose_error(T_b, T_a) == pytest.approx((et, er), abs=1e-9)
        # a rotation applied in the world frame instead has the same angle
        T_c = T_a.copy()
        T_c[:3, :3] = expm(_hat(angle * axis)) @ T_a[:3, :3]
        assert pose_error(T_a, T_c)[1] == pytest.approx(angle, abs=1e-9)
    assert pose_error(T_a, T_a) == (0.0, 0.0)


def test_quat_wxyz_matches_mujoco():
    """MuJoCo's own quaternion -> matrix conversion gives back the matrix."""
    import mujoco

    rng = np.random.default_rng(6)
    for _ in range(20):
        R = _random_rigid(rng)[:3, :3]
        q = quat_wxyz_from_matrix(R)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
        M = np.zeros(9)
        mujoco.mju_quat2Mat(M, q)
        np.testing.assert_allclose(M.reshape(3, 3), R, atol=1e-12)


def test_R_mjcam_cvcam_is_a_proper_rotation_between_the_camera_conventions():
    """Columns are the OpenCV axes in MuJoCo camera coordinates: x right = x, y down = -y
    (MuJoCo's y is up), z forward = -z (MuJoCo cameras look along -z)."""
    R = R_MJCAM_CVCAM
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    right, up, back = np.eye(3)  # MuJoCo camera axes in its own frame
    np.testing.assert_array_equal(R @ [1, 0, 0], right)
    np.testing.assert_array_equal(R @ [0, 1, 0], -up)
    np.testing.assert_array_equal(R @ [0, 0, 1], -back)
    np.testing.assert_array_equal(R @ R, np.eye(3))  # its own inverse, as documented


MJCF_TWO_MARKERS = """
<mujoco>
  <visual><global offwidth="64" offheight="48"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <camera name="cam" pos="0.3 -0.2 0.5" xyaxes="0.8 0.6 0 -0.36 0.48 0.8" fovy="60"/>
    <geom name="a" type="sphere" size="0.02" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    <geom name="b" type="sphere" size="0.02" rgba="0 1 0 1" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
"""


def test_R_mjcam_cvcam_agrees_with_a_mujoco_render():
    """Markers placed with the OpenCV convention (through R_MJCAM_CVCAM) land in MuJoCo's
    image where OpenCV says: a marker right of and above the optical axis (x > 0, y < 0 in
    OpenCV) is in the top-right quadrant, one left and below in the bottom-left; one behind
    the camera (z < 0 in OpenCV) is not seen."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(MJCF_TWO_MARKERS)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    R_w_mj = d.cam_xmat[0].reshape(3, 3)
    p_cam = d.cam_xpos[0]
    R_w_cv = R_w_mj @ R_MJCAM_CVCAM

    def place(gid, p_cv):
        # static world geoms: MuJoCo sets their world position at compile time only
        m.geom_pos[gid] = d.geom_xpos[gid] = p_cam + R_w_cv @ p_cv

    def pixels(img, channel):
        other = [c for c in range(3) if c != channel]
        mask = (img[..., channel] > 100) & np.all(img[..., other] < 60, axis=-1)
        ys, xs = np.nonzero(mask)
        return xs, ys

    W, H = 64, 48
    with mujoco.Renderer(m, height=H, width=W) as r:
        place(0, [0.1, -0.08, 0.5])  # OpenCV: right, up, in front
        place(1, [-0.1, 0.08, 0.5])  # left, down, in front
        r.update_scene(d, camera="cam")
        img = r.render()
        xs, ys = pixels(img, 0)
        assert len(xs) > 3 and xs.min() > W / 2 and ys.max() < H / 2
        xs, ys = pixels(img, 1)
        assert len(xs) > 3 and xs.max() < W / 2 and ys.min() > H / 2
        place(0, [0.0, 0.0, -0.5])  # behind the camera
        r.update_scene(d, camera="cam")
        assert len(pixels(r.render(), 0)[0]) == 0
