"""Sensor models: what a real camera adds to MuJoCo's ideal pinhole render, and what the
pipeline does to undo it. Every model is off by default (``[camera]`` of the scene file), and
with all of them off nothing here touches an image.

The chain, applied by :meth:`vs_mujoco.simulation.Simulation.render_camera`::

    pinhole render (wider, when the lens distorts) -> lens distortion (cv2.remap)
      -> Gaussian blur (blur_px) -> Gaussian pixel noise (image_noise_sigma) -> 8-bit image

and on the pipeline's side (:func:`extraction_options`, used by
:func:`vs_mujoco.extraction.detect_targets`): the colour boxes widened by
``NOISE_BOX_SIGMAS`` sigma of the noise, and the edge points undistorted with the *estimated*
coefficients and intrinsics (``cv2.undistortPoints``) before the ellipse fit, so that a
correct and a wrong distortion estimate can both be studied.

Distortion: OpenCV's model (k1, k2, p1, p2, k3) on normalised coordinates (x right, y down),

    r^2 = x^2 + y^2,  x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2),
                      y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y,

and pixels ``u = fx x_d + cx`` (the scene's true K). The distorted image's pixel p shows what
the pinhole camera shows at ``undistort(p)``: the pinhole image is rendered large enough to
hold every such point, at twice the resolution (:func:`render_intrinsics`), and resampled
with nearest-neighbour interpolation (a blend of a target's colour with the floor's would
fall outside the colour boxes and erode the targets; the nearest pixel keeps the edge within
a quarter pixel, unbiased).

Latency, frame drops and the hand-eye error act in the loop and the kinematics
(:mod:`vs_mujoco.loop`, :attr:`vs_mujoco.config.CameraConfig.T_hand_camera_believed`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .camera import Intrinsics
from .config import CameraConfig
from .extraction import ExtractionOptions

__all__ = ["NOISE_BOX_SIGMAS", "RENDER_PAD_PX", "Sensor", "check_distortion",
           "distort_normalised", "distort_pixels", "extraction_options", "has_distortion",
           "image_point_map", "noise_box_margin", "render_intrinsics", "undistort_pixels"]

#: the colour boxes are widened by this many standard deviations of the image noise
NOISE_BOX_SIGMAS = 4.0
#: px added around the wider pinhole render beyond the farthest undistorted border point
RENDER_PAD_PX = 2
#: under distortion the pinhole image is rendered at this many times the resolution (the
#: default of ``camera.distortion_supersample``), so that its nearest-neighbour resampling
#: places edges to a quarter pixel (at 1x, the fits of small spheres near the border were off
#: by up to 0.28 px; at 2x by 0.17 px, against 0.13 px for the same spheres without
#: distortion: tests/test_sensor.py; 3x costs 2.2x the render of 2x and halves the worst
#: errors on the paper's spheres: README)
SUPERSAMPLE = 2
#: largest side [px] of the wider pinhole render
MAX_RENDER_SIZE = 4096
#: the largest round trip (undistort, then distort) error [px] accepted over the image
MAX_ROUND_TRIP_PX = 1e-3


def noise_box_margin(sigma: float) -> int:
    """Grey levels added on each side of every colour box for image noise of std ``sigma``."""
    return int(np.ceil(NOISE_BOX_SIGMAS * sigma)) if sigma > 0 else 0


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


def image_point_map(camera: CameraConfig, true: bool = False):
    """The map (N, 2) -> (N, 2) from the pipeline's undistorted pixels to the camera image,
    for drawing ellipses and tracks on the image where their edges were seen: through the
    estimated intrinsics and distortion (``true``: the true ones, for analytic ellipses from
    the true K); None without distortion."""
    K, d = ((camera.intrinsics, camera.distortion) if true
            else (camera.intrinsics_estimate, camera.distortion_estimate))
    if not has_distortion(d):
        return None
    return lambda uv: distort_pixels(uv, K, d)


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


def _to_render_pixels(uv: np.ndarray, intr: Intrinsics, ri: Intrinsics) -> np.ndarray:
    """Pinhole pixels (N, 2) of ``intr`` -> pixels of the wider, finer render ``ri``."""
    return np.stack([(uv[:, 0] - intr.cx) * (ri.fx / intr.fx) + ri.cx,
                     (uv[:, 1] - intr.cy) * (ri.fy / intr.fy) + ri.cy], -1)


def render_intrinsics(camera: CameraConfig) -> Intrinsics:
    """The pinhole intrinsics the hand camera is rendered with (the true K, widened when the
    lens distorts: :func:`render_intrinsics_of`)."""
    return render_intrinsics_of(camera.intrinsics, camera.distortion,
                                camera.distortion_supersample)


def extraction_options(camera: CameraConfig) -> ExtractionOptions:
    """What the extraction is told of the sensor: the colour boxes' widening for the image
    noise, and the undistortion of edge points with the estimated intrinsics and
    distortion."""
    d, K = camera.distortion_estimate, camera.intrinsics_estimate
    return ExtractionOptions(
        box_margin=noise_box_margin(camera.image_noise_sigma), blur_px=camera.blur_px,
        undistort=(lambda uv: undistort_pixels(uv, K, d)) if has_distortion(d) else None)


class Sensor:
    """The camera's imperfections applied to pinhole renders (one per simulation).

    Args:
        camera: the scene's camera.
        rng: the pixel noise's generator (drawn from only when the noise is on).
    """

    def __init__(self, camera: CameraConfig, rng: np.random.Generator):
        self.camera = camera
        self.rng = rng
        intr = camera.intrinsics
        #: the intrinsics of the pinhole render
        self.render_intrinsics = render_intrinsics(camera)
        self._maps: tuple[np.ndarray, np.ndarray] | None = None
        if has_distortion(camera.distortion):
            ri = self.render_intrinsics
            v, u = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
            und = undistort_pixels(np.stack([u.ravel(), v.ravel()], -1), intr,
                                   camera.distortion)
            m = _to_render_pixels(und, intr, ri).astype(np.float32)
            self._maps = (m[:, 0].reshape(intr.height, intr.width),
                          m[:, 1].reshape(intr.height, intr.width))

    @property
    def active(self) -> bool:
        """Whether any image model is on (else :meth:`capture` returns its input)."""
        c = self.camera
        return self._maps is not None or c.blur_px > 0 or c.image_noise_sigma > 0

    def capture(self, render: np.ndarray) -> np.ndarray:
        """The camera's image (H, W, 3) uint8 from the pinhole render (of
        ``render_intrinsics``'s size): distorted, blurred, noisy, as configured."""
        import cv2

        img = render
        if self._maps is not None:
            img = cv2.remap(img, *self._maps, interpolation=cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_REPLICATE)
        c = self.camera
        if c.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), sigmaX=c.blur_px, sigmaY=c.blur_px)
        if c.image_noise_sigma > 0:
            noisy = img.astype(np.float32) + self.rng.normal(
                0.0, c.image_noise_sigma, img.shape).astype(np.float32)
            img = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return img
