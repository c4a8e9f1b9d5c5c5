"""Annotations drawn on camera images (OpenCV, anti-aliased, sub-pixel)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vs_mujoco.geometry.projection import Ellipse

__all__ = ["draw_ellipse", "draw_extremes", "put_text"]

_SHIFT = 4  # sub-pixel bits for cv2 drawing


def _pts(p: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(p) * (1 << _SHIFT)).astype(np.int32)


def draw_ellipse(img: np.ndarray, e: Ellipse, color: tuple[int, ...], thickness: int = 1,
                 point_map: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
    """Draw an ellipse given in pixels onto an RGB image, in place; ``point_map`` maps its
    outline points (N, 2) into the image first (a lens distortion:
    :func:`vs_mujoco.perception.sensor.image_point_map`)."""
    import cv2

    b = e.boundary(256)
    if point_map is not None:
        b = point_map(b)
    cv2.polylines(img, [_pts(b)], True, color, thickness, cv2.LINE_AA, _SHIFT)


def draw_extremes(img: np.ndarray, e: Ellipse, color: tuple[int, ...],
                  point_map: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
    """Mark the extreme points Xmax, Ymax, Xmin, Ymin of eq. (14) and the centre with small
    crosses (``point_map``: as :func:`draw_ellipse`)."""
    import cv2

    xmax, ymax, xmin, ymin = e.extremes
    pts = np.array([(xmax, e.yc), (xmin, e.yc), (e.xc, ymax), (e.xc, ymin), (e.xc, e.yc)])
    if point_map is not None:
        pts = point_map(pts)
    for u, v in pts:
        cv2.drawMarker(img, (int(round(u)), int(round(v))), color, cv2.MARKER_CROSS, 7, 1,
                       cv2.LINE_AA)


def put_text(img: np.ndarray, text: str, org: tuple[int, int],
             color: tuple[int, ...] = (255, 255, 255)) -> None:
    """Write a line of text with a dark outline.

    The outline is the text itself drawn in black at the 8 one-pixel offsets: OpenCV's glyph
    advance grows with the stroke thickness, so a thick black copy under the text would
    drift to the right of it along the line."""
    import cv2

    x, y = org
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx or dy:
                cv2.putText(img, text, (x + dx, y + dy), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                            (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
