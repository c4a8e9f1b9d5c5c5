"""Feature extraction from rendered images with OpenCV: each target found by its colour, its
image ellipse fitted to its own boundary, and a status.

Pixels: OpenCV's convention, origin at the centre of the top-left pixel, u right, v down.

The boundary points of a target are the midpoints of the *cracks* between one of its pixels and
a neighbouring background pixel (4-neighbours). Cracks towards another target's pixels (an
occlusion edge, which may belong to the occluder) and the image border (a cut) are left out of
the fit, so that two intersecting circles that hide part of each other still give their own
ellipses. A crack between two rings may also lie on the *inner* edge of the one in front (the
other seen through its hole): each ring's inner edge is fitted as well (from its cracks towards
its hole), and a crack on another target's inner edge is never taken for a target's outline,
even where that outline runs within a pixel of it, hidden under the front ring's band. The fit
is ``cv2.fitEllipseDirect`` (Fitzgibbon's direct least squares; always an ellipse). OpenCV
returns *full* axis lengths and the angle, in degrees, of its first axis from +u towards +v;
:func:`vs_mujoco.perception.cracks.ellipse_from_cv` converts (tested in tests/test_extraction.py).

Cost: the colour test is the only full-image pass (one ``cv2.inRange`` per target), or a pass
over each target's search window predicted from the previous frame (:func:`search_windows`);
the rest is done in the bounding box of the target pixels, and each target's cracks in its own
padded box.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, TargetNotVisibleError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout, feature_values
from vs_mujoco.geometry.projection import Ellipse, Projection
from vs_mujoco.perception.cracks import (
    CrackCandidates,
    CrackTable,
    fit_ellipse,
    outline_coverage,
    same_selection,
)
from vs_mujoco.scene.colours import LIGHT_FACTOR, RENDER_SCALE, pixel_box

__all__ = ["MAX_OCCLUDED_FRACTION", "MIN_AREA_PX", "MIN_COVERAGE", "STATUSES", "STATUS_CUT",
           "STATUS_NOT_VISIBLE", "STATUS_OCCLUDED", "STATUS_OK", "STATUS_TOO_SMALL", "Detection",
           "ExtractionOptions", "colour_masks", "detect_targets", "measured_features",
           "measured_projections", "search_window", "search_windows", "window_motion_px"]

STATUS_OK = "ok"
STATUS_NOT_VISIBLE = "not_visible"
STATUS_CUT = "cut_by_border"
STATUS_TOO_SMALL = "too_small"
STATUS_OCCLUDED = "occluded"
STATUSES = (STATUS_OK, STATUS_NOT_VISIBLE, STATUS_CUT, STATUS_TOO_SMALL, STATUS_OCCLUDED)

#: Smallest share of the fitted outline that must be backed by image edges (else the ellipse is
#: extrapolated from too short an arc: "occluded beyond recovery").
MIN_COVERAGE = 0.5
MIN_AREA_PX = 40
#: Largest share of a target's outline that may be hidden by other targets (circles: the
#: intersecting discs of the paper's first scene hide each other; spheres: any overlap is an
#: occlusion, the event the planner must avoid).
MAX_OCCLUDED_FRACTION = {"circle": 0.6, "sphere": 0.0}


@dataclass(frozen=True)
class ExtractionOptions:
    """What the extraction knows of the sensor
    (:func:`vs_mujoco.perception.sensor.extraction_options`).

    Attributes:
        box_margin: grey levels added on each side of every colour box (image noise).
        undistort: maps edge points (N, 2) [px, distorted image] to the ideal pinhole image
            of the estimated intrinsics (lens distortion); the ellipses are fitted there, so
            ``Detection.ellipse_px`` is in undistorted pixels. None: no distortion.
        blur_px: the image's blur (std, px): a target's pixels are then those whose colour is
            at least half the target's, not only those inside
            its box (a box takes only pixels within a few grey levels of the pure colour,
            which erodes a blurred target by about two sigma): :func:`_half_contrast_masks`.
    """

    box_margin: int = 0
    undistort: Callable[[np.ndarray], np.ndarray] | None = None
    blur_px: float = 0.0


@dataclass(frozen=True)
class Detection:
    """One target in one image.

    Attributes:
        name, kind: the target's.
        status: one of ``STATUSES``.
        ellipse_px: fitted ellipse in pixels (None when not visible or too few points).
        area_px: number of pixels of the target's colour.
        n_edge_points: boundary points used in the fit.
        occluded_fraction: share of the outline bordering other targets.
        touches_border: some pixel of the target lies on the image border.
    """

    name: str
    kind: str
    status: str
    ellipse_px: Ellipse | None
    area_px: int
    n_edge_points: int
    occluded_fraction: float
    touches_border: bool

    @property
    def ok(self) -> bool:
        """Usable for servoing."""
        return self.status == STATUS_OK

    def to_dict(self) -> dict:
        """JSON form."""
        return {"name": self.name, "kind": self.kind, "status": self.status,
                "ellipse_px": None if self.ellipse_px is None else self.ellipse_px.to_dict(),
                "area_px": self.area_px, "n_edge_points": self.n_edge_points,
                "occluded_fraction": self.occluded_fraction,
                "touches_border": self.touches_border}


def colour_masks(image: np.ndarray, colors: list[tuple[float, float, float]],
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


_OFF_IMAGE = -2
_ENCLOSED = -3


#: under blur, pixels up to this many blur sigmas (plus 2 px) outside a target's box pixels
#: may join it
BLUR_REACH_SIGMAS = 3.0


#: where no pixel of a target's colour box lies within reach (a ring band blurred below its
#: full colour), the target is seeded by the pixels of its hue with at least this share of
#: its darkest pure render's chroma
FAINT_CORE_SHARE = 0.6


def _chroma_axis(color) -> tuple[np.ndarray, float]:
    """The unit chroma direction (3,) of a colour and the chroma [grey levels] of its darkest
    lit render (the lowest lighting factor)."""
    c = np.asarray(color, dtype=np.float32)
    w = c - c.mean()
    n = float(np.linalg.norm(w))
    return w / n, 255.0 * RENDER_SCALE * LIGHT_FACTOR[0] * n


def _half_contrast_masks(sub: np.ndarray, cores: list[np.ndarray], colors, blur_px: float
                         ) -> list[np.ndarray]:
    """The targets' pixels in a blurred image: each target's box pixels (``cores``, uint8
    0/255), and the pixels near them whose colour is at least one half the target's.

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
    import cv2

    n_iter = int(np.ceil(BLUR_REACH_SIGMAS * blur_px)) + 2
    kernel = np.ones((3, 3), np.uint8)
    # each target's chroma along its own direction (a) and across it (perp2), once
    px = sub.astype(np.float32)
    chroma = px - px.mean(axis=2, keepdims=True)
    axes = [_chroma_axis(c) for c in colors]
    along_u = [chroma @ u for u, _ in axes]
    chroma2 = np.einsum("ijk,ijk->ij", chroma, chroma)
    hue = [chroma2 - a * a <= 0.25 * a * a for a in along_u]  # within 27 deg of its direction
    cores = [cv2.bitwise_or(c, cv2.bitwise_and(
        ((a >= FAINT_CORE_SHARE * f_min) & h).astype(np.uint8) * 255,
        cv2.bitwise_not(cv2.dilate(c, kernel, iterations=n_iter))))
        for c, a, h, (_, f_min) in zip(cores, along_u, hue, axes, strict=True)]
    rects = [cv2.boundingRect(c) for c in cores]
    rects = [r for r in rects if r[2] > 0]
    if not rects:
        return cores
    # only the box of every target's reach is looked at
    Hs, Ws = sub.shape[:2]
    bx0 = max(min(r[0] for r in rects) - n_iter, 0)
    by0 = max(min(r[1] for r in rects) - n_iter, 0)
    bx1 = min(max(r[0] + r[2] for r in rects) + n_iter, Ws)
    by1 = min(max(r[1] + r[3] for r in rects) + n_iter, Hs)
    crop = (slice(by0, by1), slice(bx0, bx1))
    whole, chroma = cores, chroma[crop]
    cores = [c[crop] for c in cores]
    H, W = chroma.shape[:2]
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
        a, same_hue = along_u[i][crop][box], hue[i][crop][box]
        full = np.where(core[box] > 0, np.maximum(a, 1e-3), 0.0).astype(np.float32)
        for _ in range(n_iter):
            full = np.where(full > 0, full, cv2.dilate(full, kernel))
        reach = full > 0
        share = np.where(reach & same_hue, a / np.maximum(full, 1e-3), 0.0)
        alpha[i][box] = np.where(reach, share, 0.0)
        along[i][box] = np.where(reach[..., None], full[..., None] * axes[i][0], 0.0)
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
    out = []
    for i, core in enumerate(whole):
        m = core.copy()
        m[crop][alpha[i] >= 0.5] = 255
        out.append(m)
    return out


def _label_crop(image: np.ndarray, targets, windows: Sequence[tuple[int, int, int, int]],
                opts: ExtractionOptions | None = None):
    """Labels (as colour_masks) of the bounding box of all target pixels, padded by one pixel
    (background inside the image, ``_OFF_IMAGE`` beyond it), the image position (x, y) of its
    first pixel, per target the box (x, y, w, h) in the crop of the pixels of its colour (None
    if none), and whether some target's pixels reach an edge of its window that is not the
    image's; None labels when no pixel has a target's colour. Each target is searched in its
    own window of ``windows`` (x0, y0, x1, y1; image px, half-open; one per target, or one for
    all). Under blur every target is searched in the union of the windows: the half-contrast
    masks are made jointly (:func:`_half_contrast_masks` unmixes targets whose reaches meet)."""
    import cv2

    H, W = image.shape[:2]
    opts = opts or ExtractionOptions()
    wins = list(windows) * len(targets) if len(windows) == 1 else list(windows)
    joint: list[np.ndarray] = []
    if opts.blur_px > 0:
        u = _union(wins)
        wins = [u] * len(targets)
        sub = image[u[1]:u[3], u[0]:u[2]]
        joint = _half_contrast_masks(
            sub, [cv2.inRange(sub, *pixel_box(t.color, opts.box_margin)) for t in targets],
            [t.color for t in targets], opts.blur_px)
    masks, boxes, reaches = [], [], False
    for k, (t, (wx0, wy0, wx1, wy1)) in enumerate(zip(targets, wins, strict=True)):
        m = joint[k] if joint else cv2.inRange(image[wy0:wy1, wx0:wx1],
                                               *pixel_box(t.color, opts.box_margin))
        bx, by, bw, bh = cv2.boundingRect(m)
        masks.append(m)
        boxes.append((bx + wx0, by + wy0, bw, bh) if bw else (0, 0, 0, 0))  # image px
        reaches = reaches or bool(bw) and (
            (bx == 0 and wx0 > 0) or (by == 0 and wy0 > 0)
            or (bx + bw == wx1 - wx0 and wx1 < W) or (by + bh == wy1 - wy0 and wy1 < H))
    found = [b for b in boxes if b[2] > 0]
    if not found:
        return None, (0, 0), [None] * len(boxes), False
    x0, y0 = min(b[0] for b in found), min(b[1] for b in found)  # image px
    x1, y1 = max(b[0] + b[2] for b in found), max(b[1] + b[3] for b in found)
    crop = np.full((y1 - y0 + 2, x1 - x0 + 2), -1, dtype=np.int8)
    for i, (m, (bx, by, bw, bh), win) in enumerate(zip(masks, boxes, wins, strict=True)):
        if bw:  # later colours win, as in colour_masks
            mx, my = bx - win[0], by - win[1]
            crop[by - y0 + 1:by - y0 + 1 + bh, bx - x0 + 1:bx - x0 + 1 + bw][
                m[my:my + bh, mx:mx + bw] > 0] = i
    if y0 == 0:
        crop[0] = _OFF_IMAGE
    if y1 == H:
        crop[-1] = _OFF_IMAGE
    if x0 == 0:
        crop[:, 0] = _OFF_IMAGE
    if x1 == W:
        crop[:, -1] = _OFF_IMAGE
    crop_boxes = [(bx - x0 + 1, by - y0 + 1, bw, bh) if bw else None
                  for bx, by, bw, bh in boxes]
    return crop, (x0 - 1, y0 - 1), crop_boxes, reaches


def window_motion_px(previous: list[Detection], current: list[Detection]) -> float:
    """The largest motion [px] of a detected ellipse's bounding box edge between two frames
    (inf when a target lacks an ellipse in either)."""
    out = 0.0
    for a, b in zip(previous, current, strict=True):
        if a.ellipse_px is None or b.ellipse_px is None:
            return float("inf")
        ea, eb = a.ellipse_px, b.ellipse_px
        # (scalar arithmetic: a few microseconds, where numpy's small arrays cost 30)
        dx = abs(eb.xc - ea.xc) + abs(math.sqrt(max(eb.mu20, 0.0))
                                      - math.sqrt(max(ea.mu20, 0.0)))
        dy = abs(eb.yc - ea.yc) + abs(math.sqrt(max(eb.mu02, 0.0))
                                      - math.sqrt(max(ea.mu02, 0.0)))
        out = max(out, float(dx), float(dy))
    return out


def _ellipse_box(e: Ellipse, margin_px: float, shape: tuple[int, ...]
                 ) -> tuple[int, int, int, int] | None:
    """The bounding box (x0, y0, x1, y1), image px, half-open, of ellipse ``e`` [px] grown by
    ``margin_px`` and clipped to the image of ``shape``; None if empty or not finite."""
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


def _union(boxes) -> tuple[int, int, int, int]:
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
            max(b[3] for b in boxes))


def search_windows(detections: list[Detection], shape: tuple[int, ...], margin_px: float,
                   colors=None) -> list[tuple[int, int, int, int]] | None:
    """Where to look for each target in the next frame: per detection, the bounding box
    (x0, y0, x1, y1), image px, half-open, clipped to the image of ``shape`` (H, W, ...), of
    its ellipse grown by ``margin_px``; targets of the same colour (``colors``, one per
    detection) share the union of their boxes. Where the boxes together cover more pixels
    than their union (large, close targets: the paper's two rings), every target gets the
    union, searched once per target at no more cost. None (search the whole image) when a
    target has no ellipse or is not ok."""
    if not detections or any(not d.ok or d.ellipse_px is None for d in detections):
        return None
    found = [_ellipse_box(d.ellipse_px, margin_px, shape)  # type: ignore[arg-type]
             for d in detections]
    boxes = [b for b in found if b is not None]
    if len(boxes) < len(found):
        return None
    if colors is not None:
        keys = [tuple(c) for c in colors]
        boxes = [_union([b for b, k2 in zip(boxes, keys, strict=True) if k2 == k])
                 for k in keys]
    u = _union(boxes)
    if sum((b[2] - b[0]) * (b[3] - b[1]) for b in boxes) >= (u[2] - u[0]) * (u[3] - u[1]):
        return [u] * len(boxes)
    return boxes


def search_window(detections: list[Detection], shape: tuple[int, ...], margin_px: float
                  ) -> tuple[int, int, int, int] | None:
    """One window for all targets: the union of :func:`search_windows`' boxes; None (search
    the whole image) when a target has no ellipse or is not ok."""
    boxes = search_windows(detections, shape, margin_px)
    return None if boxes is None else _union(boxes)


def detect_targets(image: np.ndarray, targets, *, refine_iterations: int = 6,
                   window: tuple[int, int, int, int] | None = None,
                   windows: Sequence[tuple[int, int, int, int]] | None = None,
                   options: ExtractionOptions | None = None) -> list[Detection]:
    """Find every target of the scene in an RGB image (H, W, 3) uint8 and fit its ellipse.

    ``window`` (x0, y0, x1, y1; image px, half-open; e.g. from :func:`search_window`) limits
    the search to where the targets are expected; ``windows`` (one such box per target, e.g.
    from :func:`search_windows`; targets of one colour must share theirs) limits each
    target's search to its own. The result is the whole image's whenever every target's
    pixels lie inside its window without reaching one of its edges (other than the image's):
    otherwise (a target not found, or reaching an edge) the whole image is searched again.
    Only a second, separate blob of a target's colour outside its window could be missed.

    Each ellipse is first fitted to the cracks between the target and the background. A crack
    between two targets lies on the outline of the one in front: it is given to the target
    whose current ellipse passes nearer (within 1.5 px), and the fits are repeated
    ``refine_iterations`` times (fewer when the assignment stops changing: the result is the
    same). A crack on another target's fitted inner edge (a ring's hole, with this target seen
    through it) is not given to this target. The share of a target's outline given to others is
    its ``occluded_fraction``.

    ``options`` (:class:`ExtractionOptions`): the colour boxes' widening for image noise, and
    the undistortion of every crack point before the fits (lens distortion).
    """
    import cv2

    H, W = image.shape[:2]
    n = len(targets)
    full = (0, 0, W, H)
    opts = options or ExtractionOptions()
    if windows is not None and len(windows) != n:
        raise InvalidArgumentError(f"windows: one box per target ({n}), got {len(windows)}")
    wins = list(windows) if windows is not None else [window or full]
    labels, (ox, oy), boxes, reaches = _label_crop(image, targets, wins, opts)
    if any(w != full for w in wins) and (reaches or any(b is None for b in boxes)):
        labels, (ox, oy), boxes, _ = _label_crop(image, targets, [full], opts)
    info: list[Any] = [None] * n
    pair = {}
    if labels is not None:
        # Free outline: cracks towards background *outside* the filled union of all targets,
        # so that a ring's inner edge (towards its hole) is never taken for its outline.
        union = (labels >= 0).astype(np.uint8)
        contours, _ = cv2.findContours(union, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        filled = np.zeros_like(union)
        cv2.drawContours(filled, contours, -1, 1, thickness=-1)
        labels[(labels == -1) & (filled > 0)] = _ENCLOSED
        table = CrackTable(labels, (ox, oy), opts.undistort)
        for i in range(n):
            if boxes[i] is None:
                continue
            cx, cy, cw, ch = boxes[i]
            bx, by, bw, bh = cv2.boundingRect(
                (labels[cy:cy + ch, cx:cx + cw] == i).view(np.uint8))
            if bw == 0:  # all its pixels taken by a later target of the same colour
                continue
            bx, by = bx + cx, by + cy
            x0, y0 = bx + ox, by + oy
            touches = bool(y0 == 0 or x0 == 0 or y0 + bh == H or x0 + bw == W)
            roi = labels[by - 1:by + bh + 1, bx - 1:bx + bw + 1]
            others = [j for j in range(i) if info[j] is not None]
            cr = table.of(i, [-1, _ENCLOSED, *others])
            info[i] = {"area": int(np.count_nonzero(roi == i)), "touches": touches,
                       "own": cr[-1][0],
                       # towards enclosed background: a ring's inner edge, or its outline seen
                       # through another ring's hole; taken only where it lies on the target's
                       # fitted ellipse
                       "enclosed": cr[_ENCLOSED]}
            # cracks between pairs of targets
            for j in others:
                if len(cr[j][0]):
                    pair[(i, j)] = cr[j]
    ells: list[Any] = [None if inf is None else fit_ellipse(inf["own"]) for inf in info]
    # Each target's candidate cracks (towards enclosed background, then towards each other
    # target in the order of ``pair``), with the steps from the target to the other side.
    cand: list[Any] = [CrackCandidates(inf["enclosed"]) if inf is not None else None
                       for inf in info]
    for (i, j), (c, dirs) in pair.items():
        cand[i].add_pair(j, c, dirs)
        cand[j].add_pair(i, c, -dirs)
    for cd in cand:
        if cd is not None:
            cd.freeze()
    for i, cd in enumerate(cand):
        if cd is not None:
            cd.pairs = [(j, a, b, *cand[j].segments[i]) for j, (a, b) in cd.segments.items()]
    n_it = refine_iterations if any(cd is not None and cd.n for cd in cand) else 0
    # inner edges (a ring's hole): fitted so that a crack on another ring's inner edge (this
    # target seen through that ring's hole) is not taken for this target's outline
    inner: list[Any] = [None] * n
    out_sel: list[Any] = [None] * n
    prev: tuple[list[Any], list[Any]] = ([None] * n, [None] * n)
    prev_tol: float | None = None
    it = 0
    while it < n_it:
        tol = 1.5 if it < n_it - 2 else 0.8
        on: list[Any] = [None] * n
        hole: list[Any] = [None] * n
        for i, cd in enumerate(cand):
            if cd is not None and cd.n:
                on[i], hole[i] = cd.classify(ells[i], inner[i], tol)
        sel: list[Any] = [None] * n
        hsel: list[Any] = [None] * n
        for i, cd in enumerate(cand):
            if cd is None or not cd.n:
                continue
            s, h = on[i].copy(), hole[i].copy()
            for j, a, b, ja, jb in cd.pairs:
                # a crack on j's outline or on j's inner edge is not on i's outline
                s[a:b] &= ~(on[j][ja:jb] | hole[j][ja:jb])
                h[a:b] &= ~on[j][ja:jb]
            sel[i], hsel[i] = s, h
        # An ellipse whose selected points are those of its last fit is kept (the fit is
        # deterministic); when nothing changes, the iterations at this tolerance are at a
        # fixed point and are skipped.
        same = [(True, True) if sel[i] is None else
                (tol == prev_tol and same_selection(sel[i], prev[0][i]),
                 tol == prev_tol and same_selection(hsel[i], prev[1][i])) for i in range(n)]
        if all(a and b for a, b in same):
            if it < n_it - 2:
                it = n_it - 2
                continue
            break
        for i, cd in enumerate(cand):
            if cd is None or not cd.n:
                continue
            if not same[i][0]:
                ells[i] = fit_ellipse(np.concatenate([info[i]["own"], cd.pts[sel[i]]]))
            if not same[i][1]:
                inner[i] = fit_ellipse(cd.pts[hsel[i]])
        out_sel = sel
        prev, prev_tol = (sel, hsel), tol
        it += 1
    out = []
    for i, t in enumerate(targets):
        inf = info[i]
        if inf is None:
            out.append(Detection(t.name, t.kind, STATUS_NOT_VISIBLE, None, 0, 0, 0.0, False))
            continue
        s, cd = out_sel[i], cand[i]
        support = inf["own"] if s is None else np.concatenate([inf["own"], cd.pts[s]])
        n_pts = len(support)
        n_lost = 0 if s is None else cd.n_pair - int(np.count_nonzero(s[cd.n_enclosed:]))
        occ = n_lost / max(n_lost + n_pts, 1)
        touching_other = any(k[0] == i or k[1] == i for k in pair)
        if inf["area"] < MIN_AREA_PX or ells[i] is None:
            status = STATUS_TOO_SMALL
        elif inf["touches"]:
            status = STATUS_CUT
        elif occ > MAX_OCCLUDED_FRACTION.get(t.kind, 0.0) or (
                t.kind == "sphere" and touching_other) or outline_coverage(
                ells[i], support) < MIN_COVERAGE:
            status = STATUS_OCCLUDED
        else:
            status = STATUS_OK
        out.append(Detection(t.name, t.kind, status, ells[i], inf["area"], n_pts, occ,
                             inf["touches"]))
    return out


def measured_projections(detections: list[Detection], intr: Intrinsics) -> list[Projection]:
    """Image-only projections (normalised through ``intr``; no plane parameters).

    Raises:
        TargetNotVisibleError: a target's status is not ok (the message names it).
    """
    out = []
    for d in detections:
        if not d.ok:
            raise TargetNotVisibleError(f"target {d.name!r} is {d.status}")
        assert d.ellipse_px is not None  # an ok detection has its ellipse
        out.append(Projection(np.full(6, np.nan), d.ellipse_px.to_normalised(intr),
                              np.full(3, np.nan), float("nan")))
    return out


def measured_features(detections: list[Detection], layout: FeatureLayout,
                      intr: Intrinsics) -> np.ndarray:
    """Stacked features (F,), normalised through the (estimated) intrinsics ``intr``.

    Raises:
        TargetNotVisibleError: a target's status is not ok.
    """
    projs = measured_projections(detections, intr)
    return np.concatenate([feature_values(p, k) for p, k in zip(projs, layout.kinds,
                                                                strict=True)])
