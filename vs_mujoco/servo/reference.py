"""What the servo loop tracks: the :class:`Reference` (planned features, their projections
and, for trajectory tracking, their times and rates), the :class:`Tracker` that picks the
current desired features from it, and the :class:`AlphaBetaFilter` of the measured features.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.projection import Ellipse, Projection
from vs_mujoco.geometry.targets import project_targets, stacked_features
from vs_mujoco.scene.settings import ControllerConfig

__all__ = ["MIN_MARGIN_RATE", "AlphaBetaFilter", "PlannedPath", "Reference", "Tracker",
           "make_reference"]

#: the slowest the reference goes for a margin short of the plan (a share of its time law)
MIN_MARGIN_RATE = 0.25


class PlannedPath(Protocol):
    """What :meth:`Reference.from_plan` reads of a plan
    (:class:`vs_mujoco.planning.plan.Plan`)."""

    @property
    def w(self) -> np.ndarray:
        """(S + 1,) path abscissae of the segment ends."""

    @property
    def features(self) -> np.ndarray:
        """(S + 1, F) planned features (normalised, estimated K)."""

    @property
    def layout(self) -> FeatureLayout: ...

    @property
    def projections(self) -> Sequence[Sequence[Projection] | None]:
        """Per segment end, the model's projections there (None: a target has no image)."""


@dataclass
class Reference:
    """What the tracker follows.

    Attributes:
        features: (S + 1, F) planned features (normalised, estimated K); row 0 is the start,
            row S the measured desired features.
        projections: per row, the model's projections at the planned pose (planes, depths).
        w: (S + 1,) path abscissae of the rows.
        layout: the layout of the features (None: the caller's).
        t: (S + 1,) times of the rows [s] for trajectory tracking
            (:func:`vs_mujoco.planning.trajectory.timed_reference`), or None (segments only).
        rates: (S + 1, F) ds*/dt at the rows [1/s] (with ``t``).
        postures: (S + 1, 7) joint angles [rad] of the arm's planned branch at the rows (the
            IK chain along the path, :attr:`vs_mujoco.planning.trajectory.TimeLaw.ik_q`), which the
            joint command's null space follows; None: the middle of the joint ranges.
        twists: (S + 1, 6) the planned camera twist at the rows [m/s, rad/s] (the
            feed-forward), or None.
        margins_px: (S + 1,) the planned image margin at the rows [px]: the smallest of the
            model's ellipses' distances to the image border and of the gaps between sphere
            images (estimated K), or None (no slowing on the margin).
        margin_allowance_px: how far [px] the measured margin may fall below the planned one
            before the trajectory tracker slows the reference (:meth:`Tracker.advance`).
    """

    features: np.ndarray
    projections: list[list[Projection]]
    w: np.ndarray
    layout: FeatureLayout | None = None
    t: np.ndarray | None = None
    rates: np.ndarray | None = None
    postures: np.ndarray | None = None
    twists: np.ndarray | None = None
    margins_px: np.ndarray | None = None
    margin_allowance_px: float = float("inf")

    @property
    def num_seg(self) -> int:
        return len(self.features) - 1

    def ellipses_px(self, intr: Intrinsics) -> list[list[Ellipse]]:
        """Per row, each target's planned image ellipse in pixels of ``intr`` (the
        estimated K: the pixels the tracker aims at)."""
        return [[p.ellipse.to_pixels(intr) for p in row] for row in self.projections]

    def centroid_tracks_px(self, intr: Intrinsics) -> list[np.ndarray]:
        """Per target, its planned centroid (S + 1, 2) in pixels of ``intr``."""
        rows = self.ellipses_px(intr)
        return [np.array([[row[i].xc, row[i].yc] for row in rows])
                for i in range(len(rows[0]) if rows else 0)]

    @classmethod
    def from_plan(cls, plan: PlannedPath, s_desired: np.ndarray) -> Reference:
        """Track a plan's own segment features and projections (nothing is re-projected);
        the last row's features are the measured desired ones (the desired view itself).

        Raises:
            InvalidArgumentError: the plan has a segment end without an image (an infeasible
                plan), or ``s_desired`` does not fit its layout.
        """
        if any(p is None for p in plan.projections) or len(plan.projections) != len(plan.w):
            raise InvalidArgumentError("the plan has segment ends where a target has no image "
                                       "(an infeasible plan cannot be tracked)")
        if np.shape(s_desired) != (plan.layout.size,):
            raise InvalidArgumentError(f"s_desired has shape {np.shape(s_desired)}, the plan's "
                                       f"layout {plan.layout.size} features")
        feats = np.array(plan.features, dtype=float)
        feats[-1] = s_desired
        projections = [list(p) for p in plan.projections if p is not None]  # all, checked
        return cls(feats, projections, np.asarray(plan.w, dtype=float), plan.layout)

    @classmethod
    def straight(cls, T_end: np.ndarray, model: tuple[Target, ...], layout: FeatureLayout,
                 s_desired: np.ndarray) -> Reference:
        """Classical IBVS: from the start straight to the measured desired features, with the
        model projected at the estimated end pose (for the planes and depths of L)."""
        return make_reference(np.array([np.eye(4), T_end]), np.array([0.0, 1.0]), model, layout,
                              s_desired)


def make_reference(poses: np.ndarray, w: np.ndarray, model: tuple[Target, ...],
                   layout: FeatureLayout, s_desired: np.ndarray) -> Reference:
    """The reference for planned poses (S + 1, 4, 4) in F0 at abscissae w; the last row's
    features are replaced by the measured desired ones (the desired view itself).

    For classical IBVS (no plan) pass the two ends only: ``poses = [I, T_estimate]``.
    """
    projs = [project_targets(model, T) for T in poses]
    feats = np.array([stacked_features(p, layout)[0] for p in projs])
    feats[-1] = s_desired
    return Reference(feats, projs, np.asarray(w, dtype=float), layout)


class AlphaBetaFilter:
    """A constant-velocity alpha-beta filter of the measured features (normalised units):
    predict ``s + v dt``, then correct by ``alpha`` of the residual and the velocity by
    ``beta / dt`` of it. The first measurement initialises it (velocity 0)."""

    def __init__(self, alpha: float, beta: float):
        self.alpha, self.beta = alpha, beta
        self.s: np.ndarray | None = None
        self.v: np.ndarray | None = None

    def __call__(self, s: np.ndarray, dt: float) -> np.ndarray:
        if self.s is None or self.v is None or not np.all(np.isfinite(self.s)):
            self.s, self.v = np.array(s, dtype=float), np.zeros_like(s, dtype=float)
            return self.s.copy()
        pred = self.s + self.v * dt
        r = s - pred
        self.s = pred + self.alpha * r
        self.v = self.v + self.beta * r / dt
        return self.s.copy()


class Tracker:
    """Which reference row the loop tracks now.

    ``segments`` (the paper's Sect. 4.3): s_i* in turn, the next once the largest error is
    below ``segment_threshold_px``. ``trajectory``: s*(tau) and ds*/dt interpolated in the
    reference's time ``tau``, which advances with the simulated time at the rate
    ``r = clip(2 - e / hold_error_px, 0, 1)`` (e the largest error to s*(tau)): the time law
    slows above ``hold_error_px`` and holds at twice it (path following), and the
    feed-forward is scaled by r. Where the measured image margin falls below the planned one
    (``Reference.margins_px`` at tau) by more than ``Reference.margin_allowance_px`` = a,
    the rate is scaled down too, linearly from 1 at a shortfall of a to MIN_MARGIN_RATE at
    2 a and beyond: the feedback gets time to bring the image back to the plan before a
    target is lost, and the path still ends.
    """

    def __init__(self, ref: Reference, cfg: ControllerConfig):
        self.ref, self.cfg = ref, cfg
        self.timed = ref.t is not None and ref.rates is not None and \
            cfg.tracking == "trajectory"
        self.seg = 1 if ref.num_seg >= 1 else 0
        self.tau = 0.0
        self.rate = 1.0

    @property
    def final(self) -> bool:
        """Tracking the last row (the desired view)."""
        if self.timed and self.ref.t is not None:
            return self.tau >= self.ref.t[-1]
        return self.seg == self.ref.num_seg

    def desired(self) -> tuple[np.ndarray, np.ndarray | None, int]:
        """(s* (F,), ds*/dt (F,) or None, index of the nearest row)."""
        ref = self.ref
        if not self.timed or ref.t is None or ref.rates is None:
            return ref.features[self.seg], None, self.seg
        if self.tau >= ref.t[-1]:
            return ref.features[-1], np.zeros(ref.features.shape[1]), ref.num_seg
        i, a = self._bracket(ref.t)
        s = (1 - a) * ref.features[i] + a * ref.features[i + 1]
        r = (1 - a) * ref.rates[i] + a * ref.rates[i + 1]
        return s, r, i if a < 0.5 else i + 1

    def posture(self) -> np.ndarray | None:
        """The planned branch's joint angles (7,) [rad] at the current time (the reference's
        postures interpolated in tau; the last one once the path is done), or None."""
        ref = self.ref
        if ref.postures is None or not self.timed or ref.t is None:
            return None
        if self.tau >= ref.t[-1]:
            return ref.postures[-1]
        i, a = self._bracket(ref.t)
        return (1 - a) * ref.postures[i] + a * ref.postures[i + 1]

    def planned_twist(self) -> np.ndarray | None:
        """The planned camera twist (6,) [m/s, rad/s] at the current time, in the camera frame
        (OpenCV axes), times the rate at which tau advances (zero once the path is done), or
        None without one."""
        ref = self.ref
        if ref.twists is None or not self.timed or ref.t is None:
            return None
        if self.tau >= ref.t[-1]:
            return np.zeros(6)
        i, a = self._bracket(ref.t)
        return self.rate * ((1 - a) * ref.twists[i] + a * ref.twists[i + 1])

    def posture_rate(self) -> np.ndarray | None:
        """d(posture)/dt (7,) [rad/s] at the current time: the planned branch's joint rate
        between the two rows around tau, times the rate at which tau advances (zero once the
        path is done), or None."""
        ref = self.ref
        if ref.postures is None or not self.timed or ref.t is None:
            return None
        if self.tau >= ref.t[-1]:
            return np.zeros(ref.postures.shape[1])
        i, _ = self._bracket(ref.t)
        return self.rate * (ref.postures[i + 1] - ref.postures[i]) / (ref.t[i + 1] - ref.t[i])

    def _bracket(self, t: np.ndarray) -> tuple[int, float]:
        """The reference rows (i, i + 1) around tau in the row times t, and tau's fraction a
        of the way from row i to row i + 1."""
        i = int(np.clip(np.searchsorted(t, self.tau, side="right") - 1, 0, len(t) - 2))
        return i, float((self.tau - t[i]) / (t[i + 1] - t[i]))

    def pass_segments(self, s: np.ndarray, err: np.ndarray, layout: FeatureLayout,
                      intr: Intrinsics, window: deque[np.ndarray]) -> np.ndarray:
        """Segments mode: pass every s_i* already within the threshold (the convergence
        ``window`` cleared at each); the error (F,) [px] of the measured features ``s`` (F,)
        to the current one (``err``: to the one before)."""
        while not self.timed and self.seg < self.ref.num_seg and \
                np.max(np.abs(err)) < self.cfg.segment_threshold_px:
            self.seg += 1
            window.clear()
            err = layout.pixel_error(s, self.ref.features[self.seg], intr)
        return err

    def advance(self, dt: float, emax: float, margin_px: float = float("nan")) -> None:
        """Trajectory mode: move tau on by dt at the rate set by the error ``emax`` [px] and
        the measured image margin ``margin_px`` [px] (NaN: not measured; see the class)."""
        if self.timed:
            h = self.cfg.hold_error_px
            self.rate = float(np.clip(2.0 - emax / h, 0.0, 1.0)) if np.isfinite(emax) else 0.0
            self.rate *= self.margin_factor(margin_px)
            self.tau += self.rate * dt

    def margin_factor(self, margin_px: float) -> float:
        """The factor (MIN_MARGIN_RATE .. 1) the measured margin ``margin_px`` [px] sets on
        the rate at the current tau (1: not measured, no planned margins, or the path done)."""
        ref, a = self.ref, self.ref.margin_allowance_px
        if ref.margins_px is None or ref.t is None or not np.isfinite(margin_px) or \
                not np.isfinite(a) or a <= 0.0 or self.tau >= ref.t[-1]:
            return 1.0
        i, f = self._bracket(ref.t)
        planned = (1 - f) * ref.margins_px[i] + f * ref.margins_px[i + 1]
        short = planned - margin_px
        return float(np.clip(1.0 - (1.0 - MIN_MARGIN_RATE) * (short - a) / a,
                             MIN_MARGIN_RATE, 1.0))
