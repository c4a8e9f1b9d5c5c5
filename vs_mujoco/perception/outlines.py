"""Each target's outline fitted to its own cracks in the label crop, with the cracks between
two targets given to the one in front (:func:`vs_mujoco.perception.extraction.detect_targets`).

A crack between two targets lies on the outline of the one in front: it is given to the target
whose current ellipse passes nearer, and the fits are repeated (:func:`refine_outlines`). A
crack on another target's fitted inner edge (a ring's hole, with this target seen through it)
is not given to this target. Points are in the pixels the fits are made in (image px, or
undistorted px under lens distortion).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.perception.cracks import CrackCandidates, CrackTable, fit_ellipse, same_selection
from vs_mujoco.perception.labels import BACKGROUND, ENCLOSED, LabelCrop

__all__ = ["OutlineFit", "TargetCracks", "gather_cracks", "refine_outlines", "start_fits"]

#: the cracks between two targets: (i, j), i > j -> (midpoints (N, 2) [px], unit steps (N, 2)
#: from the i pixel to the j pixel)
PairCracks = dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class TargetCracks:
    """A target's pixels in the label crop and its cracks towards the background.

    Attributes:
        area_px: number of its pixels.
        touches_border: some pixel of it lies on the image border.
        free: (N, 2) [px] midpoints of its cracks towards the background outside the filled
            union of the targets: its free outline.
        enclosed: midpoints (M, 2) [px] and unit steps (M, 2) from its pixel of its cracks
            towards enclosed background: a ring's inner edge, or its outline seen through
            another ring's hole; taken only where they lie on the target's fitted ellipse.
    """

    area_px: int
    touches_border: bool
    free: np.ndarray
    enclosed: tuple[np.ndarray, np.ndarray]


@dataclass
class OutlineFit:
    """A target's fits while the cracks between targets are assigned (updated in place by
    :func:`refine_outlines`).

    Attributes:
        cracks: its pixels and cracks towards the background.
        candidates: its cracks that may lie on its outline or on its inner edge.
        outline: its ellipse [px], fitted to its free outline and the candidates selected for
            it (None: too few points).
        inner: its inner edge [px] (a ring's hole), fitted to the candidates selected for it.
        selected: (candidates.n,) bool, the candidates of the last outline fit (None before
            any).
        inner_selected: (candidates.n,) bool, the candidates of the last inner edge fit.
    """

    cracks: TargetCracks
    candidates: CrackCandidates
    outline: Ellipse | None
    inner: Ellipse | None = None
    selected: np.ndarray | None = None
    inner_selected: np.ndarray | None = None

    def support(self) -> np.ndarray:
        """(N, 2) [px] the points of the last outline fit."""
        if self.selected is None:
            return self.cracks.free
        return np.concatenate([self.cracks.free, self.candidates.pts[self.selected]])

    def lost_points(self) -> int:
        """How many of its cracks towards other targets were given to them."""
        s, cd = self.selected, self.candidates
        return 0 if s is None else cd.n_pair - int(np.count_nonzero(s[cd.n_enclosed:]))


def gather_cracks(crop: LabelCrop, shape: tuple[int, ...],
                  point_map: Callable[[np.ndarray], np.ndarray] | None
                  ) -> tuple[list[TargetCracks | None], PairCracks]:
    """Each target's cracks in the label crop (with its background enclosed by the targets
    marked, :func:`vs_mujoco.perception.labels.mark_enclosed_background`) of an image of
    ``shape`` (H, W, ...), None for a target without pixels; and the cracks between each
    pair of targets. ``point_map`` (e.g. an undistortion) maps crack midpoints (N, 2) [px]
    to where they are fitted."""
    import cv2

    labels = crop.labels
    assert labels is not None  # a crop without targets has no cracks
    H, W = shape[:2]
    ox, oy = crop.origin
    table = CrackTable(labels, crop.origin, point_map)
    out: list[TargetCracks | None] = [None] * len(crop.boxes)
    pairs: PairCracks = {}
    for i, box in enumerate(crop.boxes):
        if box is None:
            continue
        cx, cy, cw, ch = box
        bx, by, bw, bh = cv2.boundingRect(
            (labels[cy:cy + ch, cx:cx + cw] == i).view(np.uint8))
        if bw == 0:  # all its pixels taken by a later target of the same colour
            continue
        bx, by = bx + cx, by + cy
        x0, y0 = bx + ox, by + oy
        touches = bool(y0 == 0 or x0 == 0 or y0 + bh == H or x0 + bw == W)
        roi = labels[by - 1:by + bh + 1, bx - 1:bx + bw + 1]
        others = [j for j in range(i) if out[j] is not None]
        cr = table.of(i, [BACKGROUND, ENCLOSED, *others])
        out[i] = TargetCracks(int(np.count_nonzero(roi == i)), touches, cr[BACKGROUND][0],
                              cr[ENCLOSED])
        for j in others:
            if len(cr[j][0]):
                pairs[(i, j)] = cr[j]
    return out, pairs


def start_fits(cracks: list[TargetCracks | None], pairs: PairCracks
               ) -> list[OutlineFit | None]:
    """Each target's first fit, to its free outline alone, with its candidate cracks: those
    towards enclosed background, then those towards each other target (in the order of
    ``pairs``), with the steps from the target to the other side."""
    fits: list[OutlineFit | None] = [
        None if c is None else OutlineFit(c, CrackCandidates(c.enclosed), fit_ellipse(c.free))
        for c in cracks]
    cands = {i: f.candidates for i, f in enumerate(fits) if f is not None}
    for (i, j), (c, dirs) in pairs.items():
        cands[i].add_pair(j, c, dirs)
        cands[j].add_pair(i, c, -dirs)
    for cd in cands.values():
        cd.freeze()
    for i, cd in cands.items():
        cd.pairs = [(j, a, b, *cands[j].segments[i]) for j, (a, b) in cd.segments.items()]
    return fits


def _select_cracks(active: dict[int, OutlineFit], tol: float
                   ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per target, its candidates (bool (n,)) on its outline and on its inner edge within
    ``tol`` px of its current fits, less those on another target's outline or inner edge."""
    on: dict[int, np.ndarray] = {}
    hole: dict[int, np.ndarray] = {}
    for i, f in active.items():
        on[i], hole[i] = f.candidates.classify(f.outline, f.inner, tol)
    out = {}
    for i, f in active.items():
        s, h = on[i].copy(), hole[i].copy()
        for j, a, b, ja, jb in f.candidates.pairs:
            # a crack on j's outline or on j's inner edge is not on i's outline
            s[a:b] &= ~(on[j][ja:jb] | hole[j][ja:jb])
            h[a:b] &= ~on[j][ja:jb]
        out[i] = (s, h)
    return out


def refine_outlines(fits: list[OutlineFit | None], iterations: int) -> None:
    """Refit, in place, every target's outline and inner edge to the candidates selected for
    them (:func:`_select_cracks`), ``iterations`` times: within 1.5 px, the last two within
    0.8 px; fewer when the selection stops changing (the result is the same)."""
    active = {i: f for i, f in enumerate(fits) if f is not None and f.candidates.n}
    n_it = iterations if active else 0
    prev_tol: float | None = None
    it = 0
    while it < n_it:
        tol = 1.5 if it < n_it - 2 else 0.8
        chosen = _select_cracks(active, tol)
        # An ellipse whose selected points are those of its last fit is kept (the fit is
        # deterministic); when nothing changes, the iterations at this tolerance are at a
        # fixed point and are skipped.
        same = {i: (tol == prev_tol and same_selection(s, active[i].selected),
                    tol == prev_tol and same_selection(h, active[i].inner_selected))
                for i, (s, h) in chosen.items()}
        if all(a and b for a, b in same.values()):
            if it < n_it - 2:
                it = n_it - 2
                continue
            break
        for i, f in active.items():
            s, h = chosen[i]
            if not same[i][0]:
                f.outline = fit_ellipse(np.concatenate([f.cracks.free, f.candidates.pts[s]]))
            if not same[i][1]:
                f.inner = fit_ellipse(f.candidates.pts[h])
            f.selected, f.inner_selected = s, h
        prev_tol = tol
        it += 1
