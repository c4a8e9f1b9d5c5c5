"""Search windows: the image boxes where targets are looked for, predicted from their ellipses
in the previous frame (:func:`vs_mujoco.perception.extraction.search_windows`).

A box is (x0, y0, x1, y1), image px, half-open.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from vs_mujoco.geometry.projection import Ellipse

__all__ = ["Box", "ellipse_box", "ellipse_windows", "union_box"]

#: an image box (x0, y0, x1, y1) [px], half-open
Box = tuple[int, int, int, int]


def union_box(boxes: Sequence[Box]) -> Box:
    """The smallest box holding every one of ``boxes`` (at least one)."""
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
            max(b[3] for b in boxes))


def ellipse_box(e: Ellipse, margin_px: float, shape: tuple[int, ...]) -> Box | None:
    """The bounding box of ellipse ``e`` [px] grown by ``margin_px`` and clipped to the image
    of ``shape`` (H, W, ...); None if empty or not finite."""
    H, W = shape[:2]
    hx, hy = math.sqrt(max(e.mu20, 0.0)), math.sqrt(max(e.mu02, 0.0))
    lo = (e.xc - hx - margin_px, e.yc - hy - margin_px)
    hi = (e.xc + hx + margin_px, e.yc + hy + margin_px)
    if not all(math.isfinite(v) for v in (*lo, *hi)):
        return None
    x0, y0 = (math.floor(v) for v in lo)
    x1, y1 = (math.ceil(v) + 1 for v in hi)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def ellipse_windows(ellipses: Sequence[Ellipse], shape: tuple[int, ...], margin_px: float,
                    colors: Sequence[Sequence[float]] | None = None) -> list[Box] | None:
    """Per ellipse [px], its box grown by ``margin_px`` (:func:`ellipse_box`); ellipses of the
    same colour (``colors``, one per ellipse) share the union of their boxes, and where the
    boxes together cover more pixels than their union, every ellipse gets the union. None
    when a box is empty or not finite."""
    found = [ellipse_box(e, margin_px, shape) for e in ellipses]
    boxes = [b for b in found if b is not None]
    if len(boxes) < len(found):
        return None
    if colors is not None:
        keys = [tuple(c) for c in colors]
        boxes = [union_box([b for b, k2 in zip(boxes, keys, strict=True) if k2 == k])
                 for k in keys]
    u = union_box(boxes)
    if sum((b[2] - b[0]) * (b[3] - b[1]) for b in boxes) >= (u[2] - u[0]) * (u[3] - u[1]):
        return [u] * len(boxes)
    return boxes
