"""Which pixels are a target's: the colour masks (each channel within the target's colour box,
:func:`vs_mujoco.scene.colours.pixel_box`) and, in a blurred image, the half-contrast masks
(:func:`half_contrast_masks`).

Masks are uint8 0/255 images (H, W) of the (sub-)image they were made from; label images are
int8 (H, W), the index of the target a pixel belongs to, -1 elsewhere.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vs_mujoco.scene.colours import LIGHT_FACTOR, RENDER_SCALE, pixel_box

__all__ = ["BLUR_REACH_SIGMAS", "FAINT_CORE_SHARE", "colour_masks", "half_contrast_masks"]

#: under blur, pixels up to this many blur sigmas (plus 2 px) outside a target's box pixels
#: may join it
BLUR_REACH_SIGMAS = 3.0

#: where no pixel of a target's colour box lies within reach (a ring band blurred below its
#: full colour), the target is seeded by the pixels of its hue with at least this share of
#: its darkest pure render's chroma
FAINT_CORE_SHARE = 0.6


def colour_masks(image: np.ndarray, colors: Sequence[Sequence[float]],
                 box_margin: int = 0) -> np.ndarray:
    """Label image (H, W) int8: index of the target whose colour a pixel has, -1 elsewhere.

    A pixel matches a colour when each channel lies in the range its lit render can take
    (:mod:`vs_mujoco.scene.colours`); the loader accepts only colours whose ranges hold no grey of
    the scene and do not meet each other's.
    """
    import cv2

    labels = np.full(image.shape[:2], -1, dtype=np.int8)
    for i, (lo, hi) in enumerate(pixel_box(c, box_margin) for c in colors):
        labels[cv2.inRange(image, lo, hi) > 0] = i
    return labels


def _chroma_axis(color: Sequence[float]) -> tuple[np.ndarray, float]:
    """The unit chroma direction (3,) of a colour and the chroma [grey levels] of its darkest
    lit render (the lowest lighting factor)."""
    c = np.asarray(color, dtype=np.float32)
    w = c - c.mean()
    n = float(np.linalg.norm(w))
    return w / n, 255.0 * RENDER_SCALE * LIGHT_FACTOR[0] * n


@dataclass(frozen=True)
class _TargetChroma:
    """One target's chroma over a sub-image (H, W).

    Attributes:
        axis: (3,) the unit chroma direction of its colour.
        darkest: the chroma [grey levels] of its darkest lit render.
        along: (H, W) float32, every pixel's chroma along ``axis`` [grey levels].
        same_hue: (H, W) bool, the pixel's chroma lies within 27 deg of ``axis``.
    """

    axis: np.ndarray
    darkest: float
    along: np.ndarray
    same_hue: np.ndarray


def _target_chromas(chroma: np.ndarray, colors: Sequence[Sequence[float]]
                    ) -> list[_TargetChroma]:
    """Each target's chroma (:class:`_TargetChroma`) from the pixels' chroma (H, W, 3)."""
    chroma2 = np.einsum("ijk,ijk->ij", chroma, chroma)
    out = []
    for c in colors:
        axis, darkest = _chroma_axis(c)
        a = chroma @ axis
        out.append(_TargetChroma(axis, darkest, a, chroma2 - a * a <= 0.25 * a * a))
    return out


def _seed_faint_cores(cores: list[np.ndarray], chromas: list[_TargetChroma], n_iter: int,
                      kernel: np.ndarray) -> list[np.ndarray]:
    """Each target's box pixels, plus, beyond the reach of them, the pixels of its hue with
    :data:`FAINT_CORE_SHARE` of its darkest chroma (uint8 0/255, (H, W))."""
    import cv2

    return [cv2.bitwise_or(c, cv2.bitwise_and(
        ((t.along >= FAINT_CORE_SHARE * t.darkest) & t.same_hue).astype(np.uint8) * 255,
        cv2.bitwise_not(cv2.dilate(c, kernel, iterations=n_iter))))
        for c, t in zip(cores, chromas, strict=True)]


def _reach_crop(cores: list[np.ndarray], shape: tuple[int, ...], n_iter: int
                ) -> tuple[slice, slice] | None:
    """The box (rows, columns) of every target's reach: its core pixels' bounding box grown by
    ``n_iter`` px, clipped to the sub-image of ``shape``; None when no target has a core."""
    import cv2

    rects = [cv2.boundingRect(c) for c in cores]
    rects = [r for r in rects if r[2] > 0]
    if not rects:
        return None
    Hs, Ws = shape[:2]
    bx0 = max(min(r[0] for r in rects) - n_iter, 0)
    by0 = max(min(r[1] for r in rects) - n_iter, 0)
    bx1 = min(max(r[0] + r[2] for r in rects) + n_iter, Ws)
    by1 = min(max(r[1] + r[3] for r in rects) + n_iter, Hs)
    return (slice(by0, by1), slice(bx0, bx1))


def _carried_shares(cores: list[np.ndarray], chromas: list[_TargetChroma],
                    crop: tuple[slice, slice], n_iter: int, kernel: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Each target's share alpha (n, H, W) of every pixel within its reach (0 beyond it, and
    where the pixel's hue is not the target's), and its full chroma vector (n, H, W, 3) there,
    carried out from its core pixels by repeated 3 x 3 dilation. ``cores``: the cores in the
    reach crop ``crop`` of the sub-image of ``chromas``."""
    import cv2

    H, W = cores[0].shape[:2]
    n = len(cores)
    alpha = np.zeros((n, H, W), np.float32)  # each target's share (0 beyond its reach)
    along = np.zeros((n, H, W, 3), np.float32)  # its full chroma vector, carried out
    for i, core in enumerate(cores):
        x, y, w, h = cv2.boundingRect(core)
        if w == 0:
            continue
        x0, y0 = max(x - n_iter, 0), max(y - n_iter, 0)
        x1, y1 = min(x + w + n_iter, W), min(y + h + n_iter, H)
        box = (slice(y0, y1), slice(x0, x1))
        a, same_hue = chromas[i].along[crop][box], chromas[i].same_hue[crop][box]
        full = np.where(core[box] > 0, np.maximum(a, 1e-3), 0.0).astype(np.float32)
        for _ in range(n_iter):
            full = np.where(full > 0, full, cv2.dilate(full, kernel))
        reach = full > 0
        share = np.where(reach & same_hue, a / np.maximum(full, 1e-3), 0.0)
        alpha[i][box] = np.where(reach, share, 0.0)
        along[i][box] = np.where(reach[..., None], full[..., None] * chromas[i].axis, 0.0)
    return alpha, along


def _unmix_where_reaches_meet(alpha: np.ndarray, along: np.ndarray, chroma: np.ndarray
                              ) -> None:
    """Where two targets' reaches meet, the pixel's chroma (H, W, 3) unmixed into the two
    (least squares on their full chroma vectors ``along`` (n, H, W, 3)): the pixel goes to the
    larger share when the two sum to at least 1/2 (``alpha`` (n, H, W) set to 1 or 0 there,
    in place)."""
    n = len(alpha)
    reached = np.count_nonzero(along.any(axis=-1), axis=0)
    for i in range(n):
        for j in range(i):
            both = (reached >= 2) & along[i].any(-1) & along[j].any(-1)
            if not np.any(both):
                continue
            A = np.stack([along[i][both], along[j][both]], -1)  # (P, 3, 2)
            ata = np.einsum("pki,pkj->pij", A, A)
            atb = np.einsum("pki,pk->pi", A, chroma[both])
            det = ata[:, 0, 0] * ata[:, 1, 1] - ata[:, 0, 1] ** 2
            ok = np.abs(det) > 1e-6 * (ata[:, 0, 0] * ata[:, 1, 1] + 1e-12)
            si = np.where(ok, (ata[:, 1, 1] * atb[:, 0] - ata[:, 0, 1] * atb[:, 1]) /
                          np.where(ok, det, 1.0), 0.0)
            sj = np.where(ok, (ata[:, 0, 0] * atb[:, 1] - ata[:, 0, 1] * atb[:, 0]) /
                          np.where(ok, det, 1.0), 0.0)
            total = (si + sj) >= 0.5
            ai, aj = alpha[i][both], alpha[j][both]
            alpha[i][both] = np.where(ok, np.where(total & (si >= sj), 1.0, 0.0), ai)
            alpha[j][both] = np.where(ok, np.where(total & (sj > si), 1.0, 0.0), aj)


def half_contrast_masks(sub: np.ndarray, cores: list[np.ndarray],
                        colors: Sequence[Sequence[float]], blur_px: float) -> list[np.ndarray]:
    """The targets' pixels in a blurred image ``sub`` (H, W, 3) uint8: each target's box
    pixels (``cores``, uint8 0/255 (H, W), one per colour of ``colors``), and the pixels near
    them whose colour is at least one half the target's; uint8 0/255 (H, W) each.

    The chroma of a pixel (its colour minus its grey level) is, for a blend of a target's
    colour k c with any grey, alpha times the target's chroma k (c - mean(c)): the grey has
    none. The target's own chroma at its edge is carried out from the nearest box pixels
    (repeated 3 x 3 dilation; shading makes it vary over a sphere), and a pixel with alpha >=
    1/2 and no chroma across the target's is the target's: the half-contrast contour of a
    symmetric blur, unbiased on a straight edge whatever the grey behind it. Where no box
    pixel lies within reach (a thin ring band blurred below its full colour), the pixels of
    the target's hue with :data:`FAINT_CORE_SHARE` of its darkest chroma seed it. Where two
    targets' reaches meet (the paper's intersecting circles), the pixel's chroma is unmixed
    into the two (least squares) and it goes to the larger share when the two shares sum to
    at least 1/2."""
    n_iter = int(np.ceil(BLUR_REACH_SIGMAS * blur_px)) + 2
    kernel = np.ones((3, 3), np.uint8)
    px = sub.astype(np.float32)
    chroma = px - px.mean(axis=2, keepdims=True)
    chromas = _target_chromas(chroma, colors)
    cores = _seed_faint_cores(cores, chromas, n_iter, kernel)
    crop = _reach_crop(cores, sub.shape, n_iter)
    if crop is None:
        return cores
    # only the box of every target's reach is looked at
    alpha, along = _carried_shares([c[crop] for c in cores], chromas, crop, n_iter, kernel)
    _unmix_where_reaches_meet(alpha, along, chroma[crop])
    out = []
    for i, core in enumerate(cores):
        m = core.copy()
        m[crop][alpha[i] >= 0.5] = 255
        out.append(m)
    return out
