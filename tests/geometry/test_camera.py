"""The pinhole intrinsics (geometry/camera.py) against values written out by hand and
against OpenCV's own projection (cv2.projectPoints, pixel-centre origin)."""

import numpy as np
import pytest

from vs_mujoco.geometry.camera import Intrinsics

K = Intrinsics(fx=500.0, fy=480.0, cx=319.5, cy=239.5, width=640, height=480)


def test_matrix_and_from_matrix_are_inverse():
    """K's layout [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] entry by entry, read back into the
    same record (sizes as ints)."""
    M = K.matrix
    np.testing.assert_array_equal(M, [[500.0, 0, 319.5], [0, 480.0, 239.5], [0, 0, 1]])
    back = Intrinsics.from_matrix(M.tolist(), 640.0, 480.0)
    assert back == K and isinstance(back.width, int) and isinstance(back.height, int)
    assert K.to_dict() == {"K": M.tolist(), "width": 640, "height": 480}


def test_pixels_of_points_agree_with_opencv():
    """Camera-frame points (x right, y down, z forward) to pixels against
    cv2.projectPoints with zero pose and no distortion; normalised <-> pixels are inverse."""
    import cv2

    rng = np.random.default_rng(4)
    P = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.2, 2.0, 50)])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K.matrix, np.zeros(5))
    uv = K.project_points(P)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    # a point on the optical axis lands on the principal point; +x right, +y down
    np.testing.assert_allclose(K.project_points(np.array([[0.0, 0.0, 1.0]])), [[319.5, 239.5]])
    u, v = K.project_points(np.array([[0.1, 0.2, 1.0]]))[0]
    assert (u, v) == pytest.approx((319.5 + 50.0, 239.5 + 96.0))
    XY = P[:, :2] / P[:, 2:]
    np.testing.assert_allclose(K.pixels_to_normalised(K.normalised_to_pixels(XY)), XY,
                               atol=1e-15)
    # any leading shape
    grid = rng.uniform(-1, 1, (3, 4, 2))
    assert K.normalised_to_pixels(grid).shape == (3, 4, 2)
    np.testing.assert_allclose(K.normalised_to_pixels(grid)[2, 1],
                               K.normalised_to_pixels(grid[2, 1]))


def test_image_box_spans_the_pixel_areas():
    """The box's corners are the outer edges of the corner pixels (-0.5 and W - 0.5 with the
    origin at the first pixel's centre), mapped back to pixels; a margin moves each edge
    inwards by exactly that many pixels."""
    x0, x1, y0, y1 = K.image_box_normalised()
    uv = K.normalised_to_pixels(np.array([[x0, y0], [x1, y1]]))
    np.testing.assert_allclose(uv, [[-0.5, -0.5], [639.5, 479.5]], atol=1e-12)
    m = K.image_box_normalised(margin_px=10.0)
    uv = K.normalised_to_pixels(np.array([[m[0], m[2]], [m[1], m[3]]]))
    np.testing.assert_allclose(uv, [[9.5, 9.5], [629.5, 469.5]], atol=1e-12)
    # a non-square pixel: the box's Y extent is scaled by fy, not fx
    assert (y1 - y0) == pytest.approx(480 / 480.0) and (x1 - x0) == pytest.approx(640 / 500.0)
