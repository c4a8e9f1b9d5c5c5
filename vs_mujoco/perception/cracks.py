"""Boundary cracks of a target's pixels and the ellipse fits on them (the geometry under
:func:`vs_mujoco.perception.extraction.detect_targets`).

A *crack* is the edge between a target pixel and a 4-neighbour that is not the target; its
midpoint is a boundary point. Pixels: OpenCV's convention, origin at the centre of the
top-left pixel, u right, v down. ``cv2.fitEllipseDirect`` returns *full* axis lengths and the
angle, in degrees, of its first axis from +u towards +v; :func:`ellipse_from_cv` converts.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np

from vs_mujoco.geometry.projection import Ellipse

__all__ = ["ENCLOSED_MAX_PX", "MIN_EDGE_POINTS", "CrackCandidates", "CrackTable",
           "ellipse_from_cv", "fit_ellipse", "outline_coverage", "outline_points",
           "same_selection"]

#: Fewest boundary points an ellipse is fitted to.
MIN_EDGE_POINTS = 24
#: Farthest [px] from a ring's fitted outline that a crack towards background enclosed by the
#: targets (seen through a ring's hole) is taken for a point of that outline.
ENCLOSED_MAX_PX = 3.0


def ellipse_from_cv(box: tuple[Sequence[float], Sequence[float], float]) -> Ellipse:
    """OpenCV RotatedRect ((cx, cy), (full_w, full_h), angle_deg) -> Ellipse in px."""
    (cx, cy), (w, h), ang = box
    return Ellipse.from_axes(float(cx), float(cy), 0.5 * float(w), 0.5 * float(h),
                             np.deg2rad(float(ang)), units="px")


def _nonzero(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(xs, ys) of the True pixels of a 2-D boolean mask, in row-major order (as
    ``np.nonzero``, from ``cv2.findNonZero``: several times faster)."""
    import cv2

    p = cv2.findNonZero(mask.view(np.uint8))
    if p is None:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    p = p.reshape(-1, 2)
    return p[:, 0].astype(np.intp), p[:, 1].astype(np.intp)


class CrackTable:
    """Every crack between two different labels of a label image, found in one pass over it
    (for all targets at once); :meth:`of` gives one label's cracks, in each direction in
    row-major order (as a scan of that label's own pixels would).

    ``origin`` (x, y) is the image position of ``labels[0, 0]``. ``point_map`` (e.g. an
    undistortion) maps the crack midpoints (N, 2) [px] to where they are fitted.
    """

    def __init__(self, labels: np.ndarray, origin: tuple[int, int],
                 point_map: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        x0, y0 = origin
        a, b = labels[:, :-1], labels[:, 1:]
        xs, ys = _nonzero(a != b)
        hx, hy = (xs + x0) + 0.5, (ys + y0).astype(float)
        ha, hb = a[ys, xs], b[ys, xs]
        a, b = labels[:-1, :], labels[1:, :]
        xs, ys = _nonzero(a != b)
        vx, vy = (xs + x0).astype(float), (ys + y0) + 0.5
        va, vb = a[ys, xs], b[ys, xs]
        if point_map is not None:
            p = point_map(np.stack([np.concatenate([hx, vx]), np.concatenate([hy, vy])], -1))
            hx, vx = p[:len(hx), 0].copy(), p[len(hx):, 0].copy()
            hy, vy = p[:len(hy), 1].copy(), p[len(hy):, 1].copy()
        # Each crack twice, once per side, in the order right, left, down, up (the step from
        # the owner's pixel: +x, -x, +y, -y), each in row-major order; sorted stably by
        # (owner, other), so that one label's cracks towards another are one slice, in that
        # order.
        nh, nv = len(hx), len(vx)
        owner = np.concatenate([ha, hb, va, vb]).astype(np.int16)
        other = np.concatenate([hb, ha, vb, va]).astype(np.int16)
        # int8 labels: the key lies in [-128 * 256, 127 * 256 + 255], an int16, whose stable
        # sort is a radix sort (the same order as any stable sort, several times faster)
        key = owner * 256 + (other + 128)
        order = np.argsort(key, kind="stable")
        self._key = key[order]
        pts = np.empty((2 * (nh + nv), 2))
        pts[:, 0] = np.concatenate([hx, hx, vx, vx])
        pts[:, 1] = np.concatenate([hy, hy, vy, vy])
        steps = np.zeros((2 * (nh + nv), 2))
        steps[:nh, 0], steps[nh:2 * nh, 0] = 1.0, -1.0
        steps[2 * nh:2 * nh + nv, 1], steps[2 * nh + nv:, 1] = 1.0, -1.0
        self._pts, self._steps = pts[order], steps[order]

    def of(self, i: int, sides: Iterable[int]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Label i's cracks towards each label in ``sides``: {label: (midpoints (N, 2) [px],
        unit steps (N, 2) from the i pixel)}, in the order right, left, down, up, each
        row-major."""
        out = {}
        for v in sides:
            k = i * 256 + (v + 128)
            lo, hi = np.searchsorted(self._key, [k, k + 1])
            out[v] = (self._pts[lo:hi], self._steps[lo:hi])
        return out


def _radial(e: Ellipse, x: np.ndarray, y: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gradient (gx, gy) = M^-1 (p - c) of ellipse e's quadratic form at points (x, y),
    and their approximate distance [px] to its outline (radial, scaled); NaN distances for a
    degenerate ellipse."""
    det = e.mu20 * e.mu02 - e.mu11 * e.mu11
    if not det > 0:
        nan = np.full(len(x), np.nan)
        return nan, nan.copy(), nan.copy()  # three arrays: the caller updates them in place
    i00, i01, i11 = e.mu02 / det, -e.mu11 / det, e.mu20 / det
    dx = x - e.xc
    dy = y - e.yc
    gx = dx * i00
    gx += dy * i01
    gy = dx * i01
    gy += dy * i11
    rho = dx * gx
    rho += dy * gy
    np.sqrt(rho, out=rho)
    # |rho - 1| * |p - c| / max(rho, 1e-9), in that order
    dist = rho - 1.0
    np.abs(dist, out=dist)
    dist *= np.hypot(dx, dy)
    dist /= np.maximum(rho, 1e-9)
    return gx, gy, dist


class CrackCandidates:
    """A target's cracks that may lie on its outline or on its inner edge (a ring's hole):
    those towards enclosed background, then those towards each other target (one segment per
    other target), with the unit steps from the target's pixel to the other side."""

    def __init__(self, enclosed: tuple[np.ndarray, np.ndarray]) -> None:
        self._pts, self._dirs = [enclosed[0]], [enclosed[1]]
        self.n_enclosed = len(enclosed[0])
        self.segments: dict[int, tuple[int, int]] = {}  # other target -> slice bounds
        self.n = self.n_enclosed
        #: (other target j, bounds here, bounds of the same cracks in j's candidates)
        self.pairs: list[tuple[int, int, int, int, int]] = []
        #: the last ellipses' steps and distances (:meth:`_dot_dist`), by identity
        self._memo: list[tuple[Ellipse, np.ndarray, np.ndarray]] = []

    def add_pair(self, j: int, pts: np.ndarray, dirs: np.ndarray) -> None:
        self._pts.append(pts)
        self._dirs.append(dirs)
        self.segments[j] = (self.n, self.n + len(pts))
        self.n += len(pts)

    def freeze(self) -> None:
        self.pts = np.concatenate(self._pts)
        dirs = np.concatenate(self._dirs)
        self.x, self.y = self.pts[:, 0].copy(), self.pts[:, 1].copy()
        self.sx, self.sy = dirs[:, 0].copy(), dirs[:, 1].copy()
        self.n_pair = self.n - self.n_enclosed

    def _dot_dist(self, e: Ellipse) -> tuple[np.ndarray, np.ndarray]:
        """Steps along the gradient of e's form (sign), and distances [px] to e's outline;
        those of the last two ellipses asked for are kept (a fit kept from one refinement to
        the next is the same object). Read-only arrays."""
        for m, dot, dist in self._memo:
            if m is e:
                return dot, dist
        gx, gy, dist = _radial(e, self.x, self.y)
        gx *= self.sx
        gy *= self.sy
        gx += gy
        gx.flags.writeable = dist.flags.writeable = False
        self._memo = [*self._memo[-1:], (e, gx, dist)]
        return gx, dist

    def classify(self, outer: Ellipse | None, inner: Ellipse | None, tol: float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Cracks on the outline ``outer`` with the target inside (stepping outwards, so that
        a ring's inner edge never counts), and cracks on the inner edge ``inner`` with the
        target outside it (stepping into the hole; while no inner edge is fitted yet, the
        cracks towards enclosed background that step inwards).

        Cracks towards other targets count within ``tol`` of an edge. A crack towards
        background is always on one of the target's own edges: once the inner edge is fitted,
        it is taken for the outline where it steps outwards and lies nearer to the outline than
        to the inner edge (and within ``ENCLOSED_MAX_PX``), so that an outline first fitted
        short of its true extent (say at the tip of a ring seen nearly edge-on through another
        ring's hole) still gains its points; before that, within ``min(tol, 1)`` of it.
        """
        ne, t_bg = self.n_enclosed, min(tol, 1.0)
        on = np.zeros(self.n, dtype=bool)
        hole = np.zeros(self.n, dtype=bool)
        if outer is not None:
            dot_o, dist_o = self._dot_dist(outer)
            on[:ne] = (dot_o[:ne] > 0) & (dist_o[:ne] < t_bg)
            on[ne:] = (dot_o[ne:] > 0) & (dist_o[ne:] < tol)
            if inner is None:
                hole[:ne] = dot_o[:ne] < 0
        if inner is not None:
            dot_i, dist_i = self._dot_dist(inner)
            hole[:ne] = (dot_i[:ne] < 0) & (dist_i[:ne] < t_bg)
            hole[ne:] = (dot_i[ne:] < 0) & (dist_i[ne:] < tol)
            if outer is not None:
                on[:ne] = (dot_o[:ne] > 0) & (dist_o[:ne] < np.minimum(dist_i[:ne],
                                                                       ENCLOSED_MAX_PX))
        return on, hole


def same_selection(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Whether two crack selections (bool (n,)) are both made and equal."""
    return a is not None and b is not None and np.array_equal(a, b)


def fit_ellipse(pts: np.ndarray) -> Ellipse | None:
    """The ellipse [px] fitted to boundary points (N, 2) [px] (``cv2.fitEllipseDirect``); None
    with fewer than :data:`MIN_EDGE_POINTS`."""
    import cv2

    if len(pts) < MIN_EDGE_POINTS:
        return None
    return ellipse_from_cv(cv2.fitEllipseDirect(pts.astype(np.float32)))


#: the unit circle's points (n, 2) per sample count n, computed once
_UNIT: dict[int, np.ndarray] = {}


def outline_points(e: Ellipse, n: int) -> np.ndarray:
    """(n, 2) the points of Ellipse.boundary(n) (the 2 x 2 Cholesky factor in closed form and
    a cached unit circle: the same points, at a fraction of the cost)."""
    u = _UNIT.get(n)
    if u is None:
        t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        u = _UNIT[n] = np.stack([np.cos(t), np.sin(t)], -1)
    l00 = np.sqrt(e.mu20)
    l10 = e.mu11 / l00
    l11 = np.sqrt(e.mu02 - l10 * l10)
    out = np.empty((n, 2))
    out[:, 0] = e.xc + l00 * u[:, 0]
    out[:, 1] = e.yc + l10 * u[:, 0] + l11 * u[:, 1]
    return out


def outline_coverage(e: Ellipse, support: np.ndarray, n: int = 256, radius: float = 1.5
                     ) -> float:
    """Share of the fitted outline (``n`` samples) within ``radius`` px of a point used in the
    fit. Exact: the points sorted by x, each sample's candidates are those within ``radius``
    in x (a search-sorted range), their distances computed at once."""
    b = outline_points(e, n)
    pts = np.asarray(support, dtype=float)
    if not len(pts):
        return 0.0
    order = np.argsort(pts[:, 0], kind="stable")
    xs, ys = pts[order, 0], pts[order, 1]
    lo = np.searchsorted(xs, b[:, 0] - radius, side="left")
    cnt = np.searchsorted(xs, b[:, 0] + radius, side="right") - lo
    total = int(cnt.sum())
    if total == 0:
        return 0.0
    owner = np.repeat(np.arange(n), cnt)
    idx = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt - lo, cnt)
    near = (xs[idx] - b[owner, 0]) ** 2 + (ys[idx] - b[owner, 1]) ** 2 <= radius * radius
    covered = np.zeros(n, dtype=bool)
    covered[owner[near]] = True
    return float(np.mean(covered))

