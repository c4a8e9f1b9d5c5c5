"""Target colours: how a colour is rendered, which pixels count as it, which sets can be told
apart.

A target's material has ``emission = 1`` and its colour ``c`` (channels in [0, 1]) scaled by
:data:`RENDER_SCALE`; MuJoCo adds the lights' ambient and diffuse terms (the scene's headlight
and sun, :data:`LIGHT_FACTOR`), so every pixel of the target has the colour ``k c`` with one
brightness factor ``k`` in ``RENDER_SCALE * LIGHT_FACTOR`` for its three channels, below 1 so
that no channel clips. A pixel belongs to a target when each channel lies in that range
(:func:`pixel_box`, one ``cv2.inRange`` per target). Two colours can be told apart when their
boxes do not intersect, and a colour from the grey scene (floor, arm, obstacles, the black
beyond the floor: every pixel with equal channels) when its box holds no grey
(:func:`palette_conflict`). The multisampled render (``camera.multisample``) blends edge
pixels with the background; they then fall out of the boxes or into them by their blend.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

__all__ = ["BOX_MARGIN", "LIGHT_FACTOR", "NOISE_MISCLASSIFICATION", "RENDER_SCALE",
           "box_probability", "material_rgba", "noise_conflict", "palette_conflict", "pixel_box"]

#: the range of the lighting factor on a target with emission 1 in the scene of
#: models/scene_base.xml: 1 (emission) + 0.35 (headlight ambient), plus up to 0.5 + 0.5
#: (headlight and sun diffuse)
LIGHT_FACTOR = (1.35, 2.35)
#: the material colour is the target's colour times this, so that the brightest pixel
#: (2.35 x 0.42 = 0.987) does not clip
RENDER_SCALE = 0.42
#: grey levels added on each side of a box (8-bit rounding)
BOX_MARGIN = 3


def material_rgba(color: Sequence[float]) -> list[float]:
    """The MuJoCo material rgba of a target of colour ``color`` (3 channels in [0, 1])."""
    return [*(RENDER_SCALE * np.asarray(color, dtype=float)), 1.0]


def pixel_box(color: Sequence[float], extra: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) uint8 (3,) bounds of the rendered pixels of a target of colour ``color``,
    widened by ``extra`` grey levels on each side (image noise: :mod:`vs_mujoco.perception.sensor`).
    The arrays are read-only (one pair per colour and width, computed once)."""
    return _pixel_box(tuple(float(x) for x in color), int(extra))


@functools.lru_cache(maxsize=1024)
def _pixel_box(color: tuple[float, ...], extra: int) -> tuple[np.ndarray, np.ndarray]:
    c = 255.0 * RENDER_SCALE * np.asarray(color, dtype=float)
    lo = np.clip(np.floor(c * LIGHT_FACTOR[0]) - BOX_MARGIN - extra, 0, 255).astype(np.uint8)
    hi = np.clip(np.ceil(c * LIGHT_FACTOR[1]) + BOX_MARGIN + extra, 0, 255).astype(np.uint8)
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def _boxes_meet(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
                ) -> bool:
    """Whether two colour boxes (lo, hi) intersect in every channel."""
    return bool(np.all(a[0].astype(int) <= b[1]) and np.all(b[0].astype(int) <= a[1]))


def palette_conflict(colors: Sequence[Sequence[float]], extra: int = 0
                     ) -> tuple[int, int | None] | None:
    """The first problem of a set of target colours, or None if the extraction can tell
    every one from the others and from the grey scene: ``(i, None)`` when colour i's pixels
    could be grey (too pale, too dark or too unsaturated), ``(i, j)`` with j < i when
    colours i and j could give the same pixel; with the boxes widened by ``extra``."""
    boxes = [pixel_box(c, extra) for c in colors]
    for i, (lo, hi) in enumerate(boxes):
        if int(lo.max()) <= int(hi.min()):  # some grey (x, x, x) lies in every channel's range
            return (i, None)
        for j in range(i):
            if _boxes_meet(boxes[i], boxes[j]):
                return (i, j)
    return None


#: under image noise, the largest probability accepted that a pixel of one colour (or of any
#: grey) lands in another colour's widened box (about 0.05 stray pixels in an 800 x 600 image)
NOISE_MISCLASSIFICATION = 1e-7


def box_probability(values: np.ndarray, box: tuple[np.ndarray, np.ndarray], sigma: float
                    ) -> np.ndarray:
    """Probability that clean pixel values (N, 3) plus Gaussian noise of std sigma (rounded
    to 8 bits) land in the box (lo, hi), channel by channel, multiplied."""
    from scipy.special import ndtr

    lo, hi = (np.asarray(b, dtype=float) for b in box)
    v = np.asarray(values, dtype=float)
    p = ndtr((hi + 0.5 - v) / sigma) - ndtr((lo - 0.5 - v) / sigma)
    return np.prod(np.clip(p, 0.0, 1.0), axis=-1)


def noise_conflict(colors: Sequence[Sequence[float]], sigma: float, extra: int
                   ) -> tuple[int, int | None] | None:
    """The first colour that image noise of std ``sigma`` (grey levels) makes ambiguous when
    each box is widened by ``extra``: ``(i, None)`` when some grey pixel (0..255) lands in
    colour i's box with probability over :data:`NOISE_MISCLASSIFICATION`, ``(i, j)`` when a
    pixel of colour j (at any lighting factor) does; None when every colour stays apart."""
    greys = np.repeat(np.arange(256.0)[:, None], 3, axis=1)
    k = np.linspace(*LIGHT_FACTOR, 11)
    lit = [255.0 * RENDER_SCALE * k[:, None] * np.asarray(c, dtype=float)[None] for c in colors]
    boxes = [pixel_box(c, extra) for c in colors]
    for i, box in enumerate(boxes):
        if box_probability(greys, box, sigma).max() > NOISE_MISCLASSIFICATION:
            return (i, None)
        for j in range(len(colors)):
            if j != i and box_probability(lit[j], box, sigma).max() > NOISE_MISCLASSIFICATION:
                return (i, j) if j < i else (j, i)
    return None


#: the colour boxes are widened by this many standard deviations of the image noise
NOISE_BOX_SIGMAS = 4.0


def noise_box_margin(sigma: float) -> int:
    """Grey levels added on each side of every colour box for image noise of std ``sigma``."""
    return int(np.ceil(NOISE_BOX_SIGMAS * sigma)) if sigma > 0 else 0
