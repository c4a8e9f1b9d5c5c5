"""Lens distortion, OpenCV's model (k1, k2, p1, p2, k3) on normalised coordinates (x right, y
down), its inverse on pixels, and the wider pinhole render a distorted image is resampled
from. :mod:`vs_mujoco.perception.sensor` applies it to rendered images.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics

#: px added around the wider pinhole render beyond the farthest undistorted border point
RENDER_PAD_PX = 2


#: under distortion the pinhole image is rendered at this many times the resolution (the
#: default of ``camera.distortion_supersample``), so that its nearest-neighbour resampling
#: places edges to a quarter pixel (a higher factor places them closer, at a higher render
#: cost)
SUPERSAMPLE = 2


#: largest side [px] of the wider pinhole render
MAX_RENDER_SIZE = 4096


#: the largest round trip (undistort, then distort) error [px] accepted over the image
MAX_ROUND_TRIP_PX = 1e-3


def has_distortion(d: Sequence[float] | np.ndarray) -> bool:
    """Whether a distortion vector (k1, k2, p1, p2, k3) is not all zero."""
    return bool(np.any(np.asarray(d, dtype=float) != 0.0))


def distort_normalised(xy: np.ndarray, d: Sequence[float] | np.ndarray) -> np.ndarray:
    """OpenCV's distortion of normalised coordinates (..., 2) by (k1, k2, p1, p2, k3)."""
    k1, k2, p1, p2, k3 = (float(v) for v in d)
    xy = np.asarray(xy, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                     y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], -1)


def undistort_pixels(uv: np.ndarray, intr: Intrinsics,
                     d: Sequence[float] | np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) of a camera with intrinsics ``intr`` and distortion ``d`` ->
    the pixels (N, 2) of the same point in the ideal pinhole image of ``intr``
    (``cv2.undistortPoints``, iterated to convergence)."""
    import cv2

    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    if not len(uv):
        return np.zeros((0, 2))
    K = intr.matrix
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    out = cv2.undistortPoints(uv, K, np.asarray(d, dtype=np.float64), None, None, K, crit)
    return out.reshape(-1, 2)


def distort_pixels(uv: np.ndarray, intr: Intrinsics, d: Sequence[float] | np.ndarray
                   ) -> np.ndarray:
    """Pixels (..., 2) of the ideal pinhole image of ``intr`` -> where the lens ``d`` puts
    them in the distorted image (the inverse of :func:`undistort_pixels`)."""
    return intr.normalised_to_pixels(distort_normalised(intr.pixels_to_normalised(uv), d))


def _border_pixels(intr: Intrinsics, n: int = 200) -> np.ndarray:
    """Points (4n, 2) [px] along the outer edge of the image (pixel edges, -0.5 .. size-0.5),
    and its two diagonals (2n): where the distortion is largest and must stay invertible."""
    u = np.linspace(-0.5, intr.width - 0.5, n)
    v = np.linspace(-0.5, intr.height - 0.5, n)
    t = np.linspace(0.0, 1.0, n)
    lo, hi = np.array([-0.5, -0.5]), np.array([intr.width - 0.5, intr.height - 0.5])
    return np.concatenate([
        np.stack([u, np.full(n, -0.5)], -1), np.stack([u, np.full(n, hi[1])], -1),
        np.stack([np.full(n, -0.5), v], -1), np.stack([np.full(n, hi[0]), v], -1),
        lo + t[:, None] * (hi - lo), np.stack([lo[0] + t * (hi[0] - lo[0]),
                                               hi[1] - t * (hi[1] - lo[1])], -1)])


def check_distortion(d: Sequence[float] | np.ndarray, intr: Intrinsics,
                     supersample: int = SUPERSAMPLE) -> str:
    """Why a distortion cannot be simulated for this camera ("" when it can): it must be
    invertible over the image (the undistorted points, distorted again, land back within
    ``MAX_ROUND_TRIP_PX``; along each ray from the principal point the distorted radius grows
    with the undistorted one), and the wider pinhole render must stay within
    ``MAX_RENDER_SIZE``."""
    if not has_distortion(d):
        return ""
    pts = _border_pixels(intr)
    und = undistort_pixels(pts, intr, d)
    if not np.all(np.isfinite(und)):
        return "the distortion cannot be inverted over the image (non-finite undistortion)"
    err = float(np.max(np.hypot(*(distort_pixels(und, intr, d) - pts).T)))
    if err > MAX_ROUND_TRIP_PX:
        return (f"the distortion folds over within the image (undistorting and distorting "
                f"again misses by up to {err:.3g} px at the border): it is too strong for this "
                "field of view; use smaller coefficients (|k1| of a few tenths at most for a "
                "90 deg lens)")
    # monotonic along the rays through the corners: the distorted radius grows with r
    xy_c = intr.pixels_to_normalised(np.array([[-0.5, -0.5], [intr.width - 0.5, -0.5],
                                               [-0.5, intr.height - 0.5],
                                               [intr.width - 0.5, intr.height - 0.5]]))
    for c in intr.pixels_to_normalised(undistort_pixels(intr.normalised_to_pixels(xy_c),
                                                        intr, d)):
        ray = np.linspace(0.0, 1.0, 400)[:, None] * c[None]
        r_d = np.linalg.norm(distort_normalised(ray, d), axis=-1)
        if np.any(np.diff(r_d) <= 0):
            return ("the distortion folds over within the image (the distorted radius stops "
                    "growing towards a corner); use smaller coefficients")
    ri = render_intrinsics_of(intr, d, supersample)
    if max(ri.width, ri.height) > MAX_RENDER_SIZE:
        return (f"the undistorted image, rendered at {supersample}x, would span {ri.width} x "
                f"{ri.height} px, more than the {MAX_RENDER_SIZE} px the renderer allows; use "
                "smaller coefficients or a smaller camera.distortion_supersample")
    return ""


def render_intrinsics_of(intr: Intrinsics, d: Sequence[float] | np.ndarray,
                         supersample: int = SUPERSAMPLE) -> Intrinsics:
    """The pinhole camera to render so that the distorted image of ``intr`` can be resampled
    from it: an image grown to hold every undistorted point of the distorted image (plus
    ``RENDER_PAD_PX``), at ``supersample`` times the resolution (focal lengths and principal
    point scaled with it)."""
    if not has_distortion(d):
        return intr
    und = undistort_pixels(_border_pixels(intr), intr, d)
    lo = np.minimum(np.floor(und.min(axis=0) + 0.5), 0.0) - RENDER_PAD_PX  # pixel-edge origin
    hi = np.maximum(np.ceil(und.max(axis=0) + 0.5), [intr.width, intr.height]) + RENDER_PAD_PX
    k = int(supersample)
    w, h = (int(v) * k for v in hi - lo)
    # pixel-centre coordinates: u' = k (u - lo + 0.5) - 0.5 with lo the pixel-edge origin
    return Intrinsics(k * intr.fx, k * intr.fy, k * (intr.cx - lo[0] + 0.5) - 0.5,
                      k * (intr.cy - lo[1] + 0.5) - 0.5, w, h)
