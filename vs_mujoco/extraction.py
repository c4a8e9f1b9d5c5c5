"""Feature extraction from rendered images with OpenCV: each target found by its colour, its
image ellipse fitted to its own boundary, and a status.

Pixels: OpenCV's convention, origin at the centre of the top-left pixel, u right, v down.

The boundary points of a target are the midpoints of the *cracks* between one of its pixels and
a neighbouring background pixel (4-neighbours). Cracks towards another target's pixels (an
occlusion edge, which may belong to the occluder) and the image border (a cut) are left out of
the fit, so that two intersecting circles that hide part of each other still give their own
ellipses. The fit is ``cv2.fitEllipseDirect`` (Fitzgibbon's direct least squares; always an
ellipse). OpenCV returns *full* axis lengths and the angle, in degrees, of its first axis from
+u towards +v; :func:`_ellipse_from_cv` converts (tested in tests/test_extraction.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Intrinsics
from .exceptions import TargetNotVisibleError
from .features import FeatureLayout, feature_values
from .projection import Ellipse, Projection

STATUS_OK = "ok"
STATUS_NOT_VISIBLE = "not_visible"
STATUS_CUT = "cut_by_border"
STATUS_TOO_SMALL = "too_small"
STATUS_OCCLUDED = "occluded"
STATUSES = (STATUS_OK, STATUS_NOT_VISIBLE, STATUS_CUT, STATUS_TOO_SMALL, STATUS_OCCLUDED)

MIN_EDGE_POINTS = 24
#: Smallest share of the fitted outline that must be backed by image edges (else the ellipse is
#: extrapolated from too short an arc: "occluded beyond recovery").
MIN_COVERAGE = 0.5
MIN_AREA_PX = 40
#: Largest share of a target's outline that may be hidden by other targets (circles: the
#: intersecting discs of the paper's first scene hide each other; spheres: any overlap is an
#: occlusion, the event the planner must avoid).
MAX_OCCLUDED_FRACTION = {"circle": 0.6, "sphere": 0.0}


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


def colour_masks(image: np.ndarray, colors: list[tuple[float, float, float]]) -> np.ndarray:
    """Label image (H, W) int8: index of the target whose colour a pixel has, -1 elsewhere.

    Target colours have channels 0 or 1 (rendered flat by emission); a pixel matches when each
    channel is on the right side of mid-grey by a clear margin, which rejects the grey scene.
    """
    import cv2

    labels = np.full(image.shape[:2], -1, dtype=np.int8)
    for i, c in enumerate(colors):
        lo = np.array([160 if ch > 0.5 else 0 for ch in c], dtype=np.uint8)
        hi = np.array([255 if ch > 0.5 else 95 for ch in c], dtype=np.uint8)
        labels[cv2.inRange(image, lo, hi) > 0] = i
    return labels


def _ellipse_from_cv(box) -> Ellipse:
    """OpenCV RotatedRect ((cx, cy), (full_w, full_h), angle_deg) -> Ellipse in px."""
    (cx, cy), (w, h), ang = box
    return Ellipse.from_axes(float(cx), float(cy), 0.5 * float(w), 0.5 * float(h),
                             np.deg2rad(float(ang)), units="px")


def _cracks(a: np.ndarray, b: np.ndarray, *, directions: bool = False):
    """Midpoints (N, 2) [px] of the cracks between pixels of mask a and 4-neighbours in b.

    With ``directions``, also the unit steps (N, 2) from the a pixel to the b pixel.
    """
    pts, dirs = [], []
    for m1, m2, step in ((a[:, :-1], b[:, 1:], 1.0), (b[:, :-1], a[:, 1:], -1.0)):
        ys, xs = np.nonzero(m1 & m2)
        pts.append(np.stack([xs + 0.5, ys.astype(float)], -1))
        dirs.append(np.tile([step, 0.0], (len(xs), 1)))
    for m1, m2, step in ((a[:-1, :], b[1:, :], 1.0), (b[:-1, :], a[1:, :], -1.0)):
        ys, xs = np.nonzero(m1 & m2)
        pts.append(np.stack([xs.astype(float), ys + 0.5], -1))
        dirs.append(np.tile([0.0, step], (len(xs), 1)))
    if directions:
        return np.concatenate(pts), np.concatenate(dirs)
    return np.concatenate(pts)


def _on_outline(e: Ellipse, pts: np.ndarray, dirs: np.ndarray, tol_px: float) -> np.ndarray:
    """Cracks (points, target-to-other steps) that lie on ellipse e's outline with the target
    inside: within ``tol_px`` of it, and stepping outwards (so a ring's inner edge, whose step
    points to the hole, never counts)."""
    grad = (pts - e.centroid) @ np.linalg.inv(e.shape_matrix)
    return (_distance_px(e, pts) < tol_px) & (np.einsum("ni,ni->n", grad, dirs) > 0)


def _fit(pts: np.ndarray) -> Ellipse | None:
    import cv2

    if len(pts) < MIN_EDGE_POINTS:
        return None
    return _ellipse_from_cv(cv2.fitEllipseDirect(pts.astype(np.float32)))


def _distance_px(e: Ellipse, pts: np.ndarray) -> np.ndarray:
    """Approximate distance [px] of points to an ellipse's outline (radial, scaled)."""
    d = pts - e.centroid
    Minv = np.linalg.inv(e.shape_matrix)
    rho = np.sqrt(np.einsum("ni,ij,nj->n", d, Minv, d))
    return np.abs(rho - 1.0) * np.linalg.norm(d, axis=1) / np.maximum(rho, 1e-9)


def _coverage(e: Ellipse, support: np.ndarray) -> float:
    """Share of the fitted outline (256 samples) within 1.5 px of a point used in the fit."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(support).query(e.boundary(256), k=1)
    return float(np.mean(d <= 1.5))


def detect_targets(image: np.ndarray, targets, *, refine_iterations: int = 6) -> list[Detection]:
    """Find every target of the scene in an RGB image (H, W, 3) uint8 and fit its ellipse.

    Each ellipse is first fitted to the cracks between the target and the background. A crack
    between two targets lies on the outline of the one in front: it is given to the target
    whose current ellipse passes nearer (within 1.5 px), and the fits are repeated
    ``refine_iterations`` times. The share of a target's outline given to others is its
    ``occluded_fraction``.
    """
    labels = colour_masks(image, [t.color for t in targets])
    H, W = labels.shape
    n = len(targets)
    bg = labels == -1
    info = []
    for i in range(n):
        m = labels == i
        area = int(np.count_nonzero(m))
        if area == 0:
            info.append(None)
            continue
        ys, xs = np.nonzero(m)
        y0, y1, x0, x1 = ys.min(), ys.max(), xs.min(), xs.max()
        touches = bool(y0 == 0 or x0 == 0 or y1 == H - 1 or x1 == W - 1)
        info.append({"area": area, "touches": touches, "mask": m})
    # Free outline: cracks towards background *outside* the filled union of all targets, so
    # that a ring's inner edge (towards its hole) is never taken for its outline.
    import cv2

    union = (labels >= 0).astype(np.uint8)
    contours, _ = cv2.findContours(union, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros_like(union)
    cv2.drawContours(filled, contours, -1, 1, thickness=-1)
    outside = bg & (filled == 0)
    enclosed = bg & (filled > 0)
    for inf in info:
        if inf is not None:
            inf["own"] = _cracks(inf["mask"], outside)
            # towards enclosed background: a ring's inner edge, or its outline seen through
            # another ring's hole; taken only where it lies on the target's fitted ellipse
            inf["enclosed"] = _cracks(inf["mask"], enclosed, directions=True)
    # cracks between pairs of targets
    pair = {}
    for i in range(n):
        for j in range(i):
            if info[i] is not None and info[j] is not None:
                c, dirs = _cracks(info[i]["mask"], info[j]["mask"], directions=True)
                if len(c):
                    pair[(i, j)] = (c, dirs)
    ells = [None if inf is None else _fit(inf["own"]) for inf in info]
    gained = [[] for _ in range(n)]
    lost = [0] * n
    needs_refit = bool(pair) or any(inf is not None and len(inf["enclosed"][0])
                                    for inf in info)
    for it in range(refine_iterations if needs_refit else 0):
        tol = 1.5 if it < refine_iterations - 2 else 0.8
        gained = [[] for _ in range(n)]
        lost = [0] * n
        for i, inf in enumerate(info):
            if inf is not None and ells[i] is not None and len(inf["enclosed"][0]):
                c, dirs = inf["enclosed"]
                gained[i].append(c[_on_outline(ells[i], c, dirs, min(tol, 1.0))])
        for (i, j), (c, dirs) in pair.items():
            far = np.full(len(c), False)
            on_i = _on_outline(ells[i], c, dirs, tol) if ells[i] is not None else far
            on_j = _on_outline(ells[j], c, -dirs, tol) if ells[j] is not None else far
            to_i = on_i & ~on_j
            to_j = on_j & ~on_i
            gained[i].append(c[to_i])
            gained[j].append(c[to_j])
            lost[i] += int(np.count_nonzero(~to_i))
            lost[j] += int(np.count_nonzero(~to_j))
        ells = [None if inf is None else
                _fit(np.concatenate([inf["own"], *gained[i]]) if gained[i] else inf["own"])
                for i, inf in enumerate(info)]
    out = []
    for i, t in enumerate(targets):
        inf = info[i]
        if inf is None:
            out.append(Detection(t.name, t.kind, STATUS_NOT_VISIBLE, None, 0, 0, 0.0, False))
            continue
        support = np.concatenate([inf["own"], *gained[i]]) if gained[i] else inf["own"]
        n_pts = len(support)
        n_lost = lost[i] if pair else 0
        occ = n_lost / max(n_lost + n_pts, 1)
        touching_other = any(k[0] == i or k[1] == i for k in pair)
        if inf["area"] < MIN_AREA_PX or ells[i] is None:
            status = STATUS_TOO_SMALL
        elif inf["touches"]:
            status = STATUS_CUT
        elif occ > MAX_OCCLUDED_FRACTION.get(t.kind, 0.0) or (
                t.kind == "sphere" and touching_other) or _coverage(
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
