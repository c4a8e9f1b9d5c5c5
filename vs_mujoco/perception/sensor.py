"""Sensor models: what a real camera adds to MuJoCo's ideal pinhole render, and what the
pipeline does to undo it. Every model is off by default (``[camera]`` of the scene file), and
with all of them off nothing here touches an image.

The chain, applied by :meth:`vs_mujoco.sim.simulation.Simulation.render_camera`::

    pinhole render (wider, when the lens distorts) -> lens distortion (cv2.remap)
      -> Gaussian blur (blur_px) -> Gaussian pixel noise (image_noise_sigma) -> 8-bit image

and on the pipeline's side (:func:`extraction_options`, used by
:func:`vs_mujoco.perception.extraction.detect_targets`): the colour boxes widened by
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
(:mod:`vs_mujoco.servo.loop`, :attr:`vs_mujoco.scene.settings.CameraConfig.T_hand_camera_believed`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.distortion import (
    distort_pixels,
    has_distortion,
    render_intrinsics_of,
    undistort_pixels,
)
from vs_mujoco.perception.extraction import ExtractionOptions
from vs_mujoco.scene.colours import noise_box_margin
from vs_mujoco.scene.settings import CameraConfig

__all__ = ["Sensor", "extraction_options", "image_point_map", "render_intrinsics"]


def image_point_map(camera: CameraConfig, true: bool = False
                    ) -> Callable[[np.ndarray], np.ndarray] | None:
    """The map (N, 2) -> (N, 2) from the pipeline's undistorted pixels to the camera image,
    for drawing ellipses and tracks on the image where their edges were seen: through the
    estimated intrinsics and distortion (``true``: the true ones, for analytic ellipses from
    the true K); None without distortion."""
    K, d = ((camera.intrinsics, camera.distortion) if true
            else (camera.intrinsics_estimate, camera.distortion_estimate))
    if not has_distortion(d):
        return None
    return lambda uv: distort_pixels(uv, K, d)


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
