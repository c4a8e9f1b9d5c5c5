"""A plan: the planned path, its evaluation, its segmentation (Sect. 4.3) and its plan.json
record.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import PlanInfeasibleError, ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.projection import Projection
from vs_mujoco.geometry.targets import project_targets, stacked_features
from vs_mujoco.planning.constraint import unit_scale
from vs_mujoco.planning.problem import Problem
from vs_mujoco.scene.settings import MAX_SEGMENTS, layout_for
from vs_mujoco.servo.records import PlanSummary

__all__ = ["ConstraintResult", "Plan", "finish", "require_feasible"]

PAPER_OCCLUSION_NOTE = "occlusion = paper: eq. (47), necessary but not sufficient, sampled only"


@dataclass(frozen=True)
class ConstraintResult:
    """One constraint of a plan.

    Attributes:
        name: ``"<target>.<what>"``, ``"obstacle<j>"`` or ``"<a>|<b>.occlusion"``.
        unit: of the margin, ``"px"`` or ``"m"``.
        margin_min: smallest geometric margin on the grid (in ``unit``), and ``w_margin`` where.
        poly_min: exact minimum on [0, 1] of its polynomial (None if sampled only), and
            ``w_poly`` where; its scale is arbitrary, only its sign matters.
    """

    name: str
    unit: str
    margin_min: float
    w_margin: float
    poly_min: float | None = None
    w_poly: float | None = None

    @property
    def ok(self) -> bool:
        return self.margin_min >= 0 and (self.poly_min is None or self.poly_min > 0)

    def to_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "margin_min": self.margin_min,
                "w_margin_min": self.w_margin, "poly_min": self.poly_min,
                "w_poly_min": self.w_poly, "ok": self.ok}


@dataclass(frozen=True)
class Plan:
    """A planned camera path and its evaluation (frozen: derive a changed one with
    ``dataclasses.replace``).

    Attributes:
        path: the polynomial path (b, d, ends).
        g_star: the objective (:mod:`vs_mujoco.planning.certify`); > 0 iff every margin holds.
        feasible: g* > g_star_margin and every polynomial certified positive.
        constraints: per constraint, its minima.
        length_m: arc length of t(w) [m].
        num_seg: round(length / segment_length) (Sect. 4.3), at least 1.
        w: (num_seg + 1,) segment ends i / num_seg.
        poses: (num_seg + 1, 4, 4) camera poses in F0 at the segment ends (q normalised).
        features: (num_seg + 1, F) planned features s_i* (normalised, estimated K).
        layout: their layout.
        projections: per segment end, the model's projections there (planes and depths for
            the controller's L), or None where a target has no image (infeasible paths only).
        planning_time_s: wall time of the planning [s].
        evaluations: objective evaluations.
        straight_line: d = 0 (tau = 1).
        notes: remarks on the plan, for the report.
        arm_end: (7,) the arm's configuration at the path's end that the time law's IK chain
            aims at [rad], where the arm executes the plan on it and not on the desired
            view's (:func:`vs_mujoco.planning.arm.arm_follows`); None: the desired view's.
        arm_continuation: the time law's IK chain is the arm's joint path by continuation
            from its start (:func:`vs_mujoco.planning.trajectory.time_law`), on which the arm
            executes the plan and not on the chain towards an end configuration.
    """

    path: PolynomialPath
    g_star: float
    feasible: bool
    constraints: list[ConstraintResult]
    length_m: float
    num_seg: int
    w: np.ndarray
    poses: np.ndarray
    features: np.ndarray
    layout: FeatureLayout
    planning_time_s: float
    evaluations: int
    straight_line: bool = False
    notes: tuple[str, ...] = ()
    projections: tuple[tuple[Projection, ...] | None, ...] = ()
    arm_end: np.ndarray | None = None
    arm_continuation: bool = False

    @property
    def binding(self) -> list[ConstraintResult]:
        """Violated constraints (or, if none, the tightest three)."""
        bad = [c for c in self.constraints if not c.ok]
        if bad:
            return bad
        return sorted(self.constraints, key=lambda c: c.margin_min / unit_scale(c.unit))[:3]

    def infeasibility(self) -> str:
        """Why the plan is not feasible: g*, the binding constraints, the notes."""
        worst = ", ".join(f"{c.name} ({c.margin_min:.3g} {c.unit} at w = {c.w_margin:.2f})"
                          for c in self.binding)
        notes = "".join(f"; {n}" for n in self.notes)
        if self.g_star > 0:  # feasible in the image: the arm check refused it
            return (f"the path keeps every image constraint (g* = {self.g_star:.3g}), but the "
                    f"arm cannot follow it{notes}")
        return f"no feasible path (g* = {self.g_star:.3g}); binding: {worst}{notes}"

    def summary(self) -> PlanSummary:
        """The plan's summary in result.json (``plan``)."""
        return PlanSummary(self.path.b, self.path.d, self.g_star, self.feasible, self.length_m,
                           self.num_seg, self.planning_time_s,
                           tuple(c.name for c in self.binding), tuple(self.notes),
                           None if self.arm_end is None else tuple(float(v)
                                                                   for v in self.arm_end),
                           self.arm_continuation)

    def to_dict(self, intr: Intrinsics) -> dict:
        """The plan.json record (planned features in px of ``intr``)."""
        return {
            "sigma": self.path.sigma, "tau": self.path.tau, "straight_line": self.straight_line,
            "b": self.path.b, "d": self.path.d, "g_star": self.g_star, "feasible": self.feasible,
            "constraints": [c.to_dict() for c in self.constraints],
            "binding": [c.name for c in self.binding],
            "path_length_m": self.length_m, "path_length_cm": 100 * self.length_m,
            "num_seg": self.num_seg, "planning_time_s": self.planning_time_s,
            "evaluations": self.evaluations, "feature_names": list(self.layout.names),
            "segments": [{"w": float(w), "T_initial_camera": T,
                          "features_px": self.layout.to_pixels(s, intr)}
                         for w, T, s in zip(self.w, self.poses, self.features, strict=True)],
            "notes": list(self.notes),
            "arm_end": None if self.arm_end is None else [float(v) for v in self.arm_end],
            "arm_continuation": self.arm_continuation,
        }


def finish(path: PolynomialPath, prob: Problem, g: float, results: list[ConstraintResult],
           t0: float, n_eval: int, straight: bool, seg_len: float) -> Plan:
    """The :class:`Plan` of an evaluated path: feasibility, segments and planned features.

    Args:
        g, results: :func:`~vs_mujoco.planning.certify.evaluate` of ``path``.
        t0: ``time.perf_counter()`` when the planning began.
        n_eval: objective evaluations spent.
        straight: the path is a straight line (d = 0).
        seg_len: path length per segment [m].

    Raises:
        PlanInfeasibleError: the path would be cut into more than MAX_SEGMENTS segments.
    """
    feasible = g > prob.config.g_star_margin and all(r.ok for r in results)
    length = path.length()
    if not length / seg_len <= MAX_SEGMENTS:
        raise PlanInfeasibleError(f"the {length:.4g} m path would be cut into "
                                  f"{length / seg_len:.3g} segments of {seg_len:g} m, more "
                                  f"than {MAX_SEGMENTS}; use a longer planner.segment_length")
    num_seg = max(1, int(round(length / seg_len)))
    ws = np.arange(num_seg + 1) / num_seg
    poses = path.poses(ws)
    layout = layout_for(prob.model, prob.features)
    feats = np.full((len(poses), layout.size), np.nan)
    projs: list[tuple[Projection, ...] | None] = []
    for i, T in enumerate(poses):
        # a target with no image there (only on an infeasible path) leaves NaN and None
        try:
            p = tuple(project_targets(prob.model, T))
        except ProjectionError:
            projs.append(None)
            continue
        projs.append(p)
        feats[i] = stacked_features(list(p), layout)[0]
    notes = (PAPER_OCCLUSION_NOTE,) if prob.config.occlusion == "paper" else ()
    return Plan(path, g, feasible, results, length, num_seg, ws, poses, feats, layout,
                time.perf_counter() - t0, n_eval, straight, notes, tuple(projs))


def require_feasible(plan: Plan) -> Plan:
    """The plan, or PlanInfeasibleError naming the binding constraints."""
    if not plan.feasible:
        raise PlanInfeasibleError(plan.infeasibility())
    return plan
