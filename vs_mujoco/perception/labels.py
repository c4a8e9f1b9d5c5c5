"""The label crop of :func:`vs_mujoco.perception.extraction.detect_targets`: the bounding box
of every target's pixels, each pixel labelled with the index of its target.

Pixels: OpenCV's convention, origin at the centre of the top-left pixel, u right, v down.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vs_mujoco.perception.masks import half_contrast_masks
from vs_mujoco.perception.windows import Box, union_box
from vs_mujoco.scene.colours import pixel_box

__all__ = ["BACKGROUND", "ENCLOSED", "OFF_IMAGE", "LabelCrop", "label_crop",
           "mark_enclosed_background"]

#: Labels, in the padded label crop, of the background, of the pixels beyond the image border
#: and of the background enclosed by the targets (a ring's hole).
BACKGROUND = -1
OFF_IMAGE = -2
ENCLOSED = -3


@dataclass(frozen=True)
class LabelCrop:
    """The targets' pixels in the bounding box of all of them, padded by one pixel.

    Attributes:
        labels: (h, w) int8, the index of the target a pixel belongs to, ``BACKGROUND``
            elsewhere inside the image, ``OFF_IMAGE`` beyond it; None when no pixel has a
            target's colour.
        origin: the image position (x, y) [px] of ``labels[0, 0]``.
        boxes: per target, the box (x, y, w, h) in the crop of the pixels of its colour (None
            if none).
        reaches_edge: some target's pixels reach an edge of its window that is not the
            image's.
    """

    labels: np.ndarray | None
    origin: tuple[int, int]
    boxes: list[tuple[int, int, int, int] | None]
    reaches_edge: bool


def _window_masks(image: np.ndarray, colors: Sequence[Sequence[float]], wins: list[Box],
                  box_margin: int, blur_px: float
                  ) -> tuple[list[np.ndarray], list[tuple[int, int, int, int]], bool]:
    """Per target, the mask (uint8 0/255) of its pixels in its window, the box (x, y, w, h)
    [image px] of them ((0, 0, 0, 0) if none), and whether some target's pixels reach an edge
    of its window that is not the image's. Under blur the masks are the half-contrast masks
    of the union of the windows (``wins`` is then that union for every target)."""
    import cv2

    H, W = image.shape[:2]
    joint: list[np.ndarray] = []
    if blur_px > 0:
        u = wins[0]
        sub = image[u[1]:u[3], u[0]:u[2]]
        joint = half_contrast_masks(
            sub, [cv2.inRange(sub, *pixel_box(c, box_margin)) for c in colors], colors,
            blur_px)
    masks, boxes, reaches = [], [], False
    for k, (c, (wx0, wy0, wx1, wy1)) in enumerate(zip(colors, wins, strict=True)):
        m = joint[k] if joint else cv2.inRange(image[wy0:wy1, wx0:wx1],
                                               *pixel_box(c, box_margin))
        bx, by, bw, bh = cv2.boundingRect(m)
        masks.append(m)
        boxes.append((bx + wx0, by + wy0, bw, bh) if bw else (0, 0, 0, 0))  # image px
        reaches = reaches or bool(bw) and (
            (bx == 0 and wx0 > 0) or (by == 0 and wy0 > 0)
            or (bx + bw == wx1 - wx0 and wx1 < W) or (by + bh == wy1 - wy0 and wy1 < H))
    return masks, boxes, reaches


def label_crop(image: np.ndarray, colors: Sequence[Sequence[float]], windows: Sequence[Box],
               box_margin: int = 0, blur_px: float = 0.0) -> LabelCrop:
    """The labels (as :func:`vs_mujoco.perception.masks.colour_masks`) of the targets of
    ``colors`` in an RGB image (H, W, 3) uint8, in the bounding box of all their pixels
    (:class:`LabelCrop`). Each target is searched in its own window of ``windows`` (one per
    target, or one for all), its colour box widened by ``box_margin`` grey levels. Under blur
    (``blur_px`` > 0) every target is searched in the union of the windows: the half-contrast
    masks are made jointly (:func:`vs_mujoco.perception.masks.half_contrast_masks` unmixes
    targets whose reaches meet)."""
    H, W = image.shape[:2]
    wins = list(windows) * len(colors) if len(windows) == 1 else list(windows)
    if blur_px > 0:
        wins = [union_box(wins)] * len(colors)
    masks, boxes, reaches = _window_masks(image, colors, wins, box_margin, blur_px)
    found = [b for b in boxes if b[2] > 0]
    if not found:
        return LabelCrop(None, (0, 0), [None] * len(boxes), False)
    x0, y0 = min(b[0] for b in found), min(b[1] for b in found)  # image px
    x1, y1 = max(b[0] + b[2] for b in found), max(b[1] + b[3] for b in found)
    crop = np.full((y1 - y0 + 2, x1 - x0 + 2), BACKGROUND, dtype=np.int8)
    for i, (m, (bx, by, bw, bh), win) in enumerate(zip(masks, boxes, wins, strict=True)):
        if bw:  # later colours win, as in colour_masks
            mx, my = bx - win[0], by - win[1]
            crop[by - y0 + 1:by - y0 + 1 + bh, bx - x0 + 1:bx - x0 + 1 + bw][
                m[my:my + bh, mx:mx + bw] > 0] = i
    if y0 == 0:
        crop[0] = OFF_IMAGE
    if y1 == H:
        crop[-1] = OFF_IMAGE
    if x0 == 0:
        crop[:, 0] = OFF_IMAGE
    if x1 == W:
        crop[:, -1] = OFF_IMAGE
    crop_boxes: list[tuple[int, int, int, int] | None] = [
        (bx - x0 + 1, by - y0 + 1, bw, bh) if bw else None for bx, by, bw, bh in boxes]
    return LabelCrop(crop, (x0 - 1, y0 - 1), crop_boxes, reaches)


def mark_enclosed_background(labels: np.ndarray) -> None:
    """Relabel, in place, the background pixels of ``labels`` (h, w) int8 enclosed by the
    filled union of all targets (a ring's hole) as ``ENCLOSED``: the free outline is then
    the cracks towards background *outside* that union, so that a ring's inner edge (towards
    its hole) is never taken for its outline. Background inside an outer contour is a hole
    of the union (a 4-connected background region its 8-connected pixels enclose): where
    OpenCV's two-level contour search finds no hole, nothing is relabelled."""
    import cv2

    union = (labels >= 0).astype(np.uint8)
    contours, hierarchy = cv2.findContours(union, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None or not np.any(hierarchy[0, :, 3] >= 0):  # no contour has a parent
        return
    outer = [c for c, h in zip(contours, hierarchy[0], strict=True) if h[3] < 0]
    filled = np.zeros_like(union)
    cv2.drawContours(filled, outer, -1, 1, thickness=-1)
    labels[(labels == BACKGROUND) & (filled > 0)] = ENCLOSED
