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
:func:`vs_mujoco.perception.cracks.ellipse_from_cv` converts.

The phases: the targets' pixels labelled (:mod:`vs_mujoco.perception.masks`,
:mod:`vs_mujoco.perception.labels`), their outlines fitted and the cracks between targets
assigned (:mod:`vs_mujoco.perception.outlines`), each target's status decided (here).

Cost: the colour test is the only full-image pass (one ``cv2.inRange`` per target), or a pass
over each target's search window predicted from the previous frame (:func:`search_windows`);
the rest is done in the bounding box of the target pixels, and each target's cracks in its own
padded box.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, TargetNotVisibleError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout, feature_values
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.projection import Ellipse, Projection
from vs_mujoco.perception.cracks import outline_coverage
from vs_mujoco.perception.labels import LabelCrop, label_crop, mark_enclosed_background
from vs_mujoco.perception.outlines import OutlineFit, gather_cracks, refine_outlines, start_fits
from vs_mujoco.perception.windows import Box, ellipse_windows, union_box

__all__ = ["MAX_OCCLUDED_FRACTION", "MIN_AREA_PX", "MIN_COVERAGE", "STATUSES", "STATUS_CUT",
           "STATUS_NOT_VISIBLE", "STATUS_OCCLUDED", "STATUS_OK", "STATUS_TOO_SMALL", "Detection",
           "ExtractionOptions", "TargetStatus", "detect_targets", "measured_features",
           "measured_projections", "search_window", "search_windows", "window_motion_px"]


class TargetStatus(StrEnum):
    """What the extraction made of a target in one image (equal to its string value)."""

    OK = "ok"
    NOT_VISIBLE = "not_visible"
    CUT = "cut_by_border"
    TOO_SMALL = "too_small"
    OCCLUDED = "occluded"


STATUS_OK = TargetStatus.OK
STATUS_NOT_VISIBLE = TargetStatus.NOT_VISIBLE
STATUS_CUT = TargetStatus.CUT
STATUS_TOO_SMALL = TargetStatus.TOO_SMALL
STATUS_OCCLUDED = TargetStatus.OCCLUDED
#: the statuses in the order of their integer codes (a status's code is its index here)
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
            which erodes a blurred target by about two sigma):
            :func:`vs_mujoco.perception.masks.half_contrast_masks`.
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
    status: TargetStatus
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
        return {"name": self.name, "kind": self.kind, "status": str(self.status),
                "ellipse_px": None if self.ellipse_px is None else self.ellipse_px.to_dict(),
                "area_px": self.area_px, "n_edge_points": self.n_edge_points,
                "occluded_fraction": self.occluded_fraction,
                "touches_border": self.touches_border}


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


def search_windows(detections: list[Detection], shape: tuple[int, ...], margin_px: float,
                   colors: Sequence[Sequence[float]] | None = None) -> list[Box] | None:
    """Where to look for each target in the next frame: per detection, the bounding box
    (x0, y0, x1, y1), image px, half-open, clipped to the image of ``shape`` (H, W, ...), of
    its ellipse grown by ``margin_px``; targets of the same colour (``colors``, one per
    detection) share the union of their boxes. Where the boxes together cover more pixels
    than their union (large, close targets: the paper's two rings), every target gets the
    union, searched once per target at no more cost. None (search the whole image) when a
    target has no ellipse or is not ok."""
    ellipses = [d.ellipse_px for d in detections if d.ok and d.ellipse_px is not None]
    if not detections or len(ellipses) < len(detections):
        return None
    return ellipse_windows(ellipses, shape, margin_px, colors)


def search_window(detections: list[Detection], shape: tuple[int, ...], margin_px: float
                  ) -> Box | None:
    """One window for all targets: the union of :func:`search_windows`' boxes; None (search
    the whole image) when a target has no ellipse or is not ok."""
    boxes = search_windows(detections, shape, margin_px)
    return None if boxes is None else union_box(boxes)


def detect_targets(image: np.ndarray, targets: Sequence[Target], *, refine_iterations: int = 6,
                   window: Box | None = None, windows: Sequence[Box] | None = None,
                   options: ExtractionOptions | None = None,
                   full_image: Callable[[], np.ndarray] | None = None) -> list[Detection]:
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

    ``full_image``: for an ``image`` whose pixels are only valid inside the windows (a
    windowed render), the function that gives the whole image for the second, whole-image
    search; without it ``image`` is searched again.
    """
    opts = options or ExtractionOptions()
    crop = _label_targets(image, targets, window, windows, opts, full_image)
    fits: list[OutlineFit | None] = [None] * len(targets)
    if crop.labels is not None:
        mark_enclosed_background(crop.labels)
        cracks, pairs = gather_cracks(crop, image.shape, opts.undistort)
        fits = start_fits(cracks, pairs)
        refine_outlines(fits, refine_iterations)
    return [_detection(t, f) for t, f in zip(targets, fits, strict=True)]


def _label_targets(image: np.ndarray, targets: Sequence[Target], window: Box | None,
                   windows: Sequence[Box] | None, opts: ExtractionOptions,
                   full_image: Callable[[], np.ndarray] | None = None) -> LabelCrop:
    """The label crop of the targets searched in their windows (``windows``, one per target,
    or ``window`` for all; the whole image by default), or in the whole image when a target
    is not found in its window or reaches one of its edges (``full_image()`` then, if
    given)."""
    H, W = image.shape[:2]
    n = len(targets)
    full = (0, 0, W, H)
    if windows is not None and len(windows) != n:
        raise InvalidArgumentError(f"windows: one box per target ({n}), got {len(windows)}")
    wins = list(windows) if windows is not None else [window or full]
    colors = [t.color for t in targets]
    crop = label_crop(image, colors, wins, opts.box_margin, opts.blur_px)
    if any(w != full for w in wins) and (crop.reaches_edge or any(b is None for b in crop.boxes)):
        whole = image if full_image is None else full_image()
        crop = label_crop(whole, colors, [full], opts.box_margin, opts.blur_px)
    return crop


def _detection(target: Target, fit: OutlineFit | None) -> Detection:
    """The target's detection from its final fit (None: no pixel of its colour), with its
    status: too small (too few pixels or no ellipse), cut by the border, occluded (too much of
    its outline given to other targets, a sphere touching another target, or too little of
    the fitted outline backed by image edges), else ok."""
    if fit is None:
        return Detection(target.name, target.kind, STATUS_NOT_VISIBLE, None, 0, 0, 0.0, False)
    support = fit.support()
    n_pts = len(support)
    n_lost = fit.lost_points()
    occ = n_lost / max(n_lost + n_pts, 1)
    touching_other = bool(fit.candidates.segments)
    c, ellipse = fit.cracks, fit.outline
    if c.area_px < MIN_AREA_PX or ellipse is None:
        status = STATUS_TOO_SMALL
    elif c.touches_border:
        status = STATUS_CUT
    elif occ > MAX_OCCLUDED_FRACTION.get(target.kind, 0.0) or (
            target.kind == "sphere" and touching_other) or outline_coverage(
            ellipse, support) < MIN_COVERAGE:
        status = STATUS_OCCLUDED
    else:
        status = STATUS_OK
    return Detection(target.name, target.kind, status, ellipse, c.area_px, n_pts, occ,
                     c.touches_border)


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
