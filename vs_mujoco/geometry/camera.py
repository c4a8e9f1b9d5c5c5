"""Pinhole intrinsics and the conversion between pixels and normalised image coordinates.

Normalised coordinates (the paper's X, Y with K = I): ``X = x/z, Y = y/z`` in the camera frame
(x right, y down, z forward). Pixels: ``u = fx X + cx``, ``v = fy Y + cy`` with the origin at
the *centre* of the top-left pixel, u to the right, v down (OpenCV's convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Intrinsics"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera intrinsics: focal lengths and principal point in pixels, image size.

    Attributes:
        fx, fy: focal lengths [px].
        cx, cy: principal point [px], pixel-centre origin (OpenCV).
        width, height: image size [px].
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> Intrinsics:
        """Build from a 3x3 matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        K = np.asarray(K, dtype=float)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                   int(width), int(height))

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def normalised_to_pixels(self, XY: np.ndarray) -> np.ndarray:
        """Normalised coordinates (..., 2) -> pixels (..., 2)."""
        XY = np.asarray(XY, dtype=float)
        return np.stack([self.fx * XY[..., 0] + self.cx, self.fy * XY[..., 1] + self.cy], -1)

    def pixels_to_normalised(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> normalised coordinates (..., 2)."""
        uv = np.asarray(uv, dtype=float)
        return np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], -1)

    def project_points(self, p_camera: np.ndarray) -> np.ndarray:
        """Project camera-frame points (N, 3) [m] to pixels (N, 2)."""
        p = np.asarray(p_camera, dtype=float)
        return self.normalised_to_pixels(p[..., :2] / p[..., 2:3])

    def image_box_normalised(self, margin_px: float = 0.0) -> tuple[float, float, float, float]:
        """The image rectangle in normalised coordinates, shrunk by ``margin_px``.

        The visible pixel area spans u in [-0.5, width - 0.5] (pixel-centre origin).
        Returns (X_min, X_max, Y_min, Y_max).
        """
        u0, u1 = -0.5 + margin_px, self.width - 0.5 - margin_px
        v0, v1 = -0.5 + margin_px, self.height - 0.5 - margin_px
        return ((u0 - self.cx) / self.fx, (u1 - self.cx) / self.fx,
                (v0 - self.cy) / self.fy, (v1 - self.cy) / self.fy)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {"K": self.matrix.tolist(), "width": self.width, "height": self.height}
