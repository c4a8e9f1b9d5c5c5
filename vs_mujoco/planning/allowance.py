"""What execution adds to a plan's image margins, and whether the plan keeps them.

A plan's field-of-view and occlusion margins are computed on the estimated geometry, for a
camera exactly on the path. The executed run differs by two things:

* the estimate's error: the path ends at the estimated desired view, the run at the true
  one. To first order the camera is off the path by ``w delta`` at abscissa w, delta the
  estimate's pose error (a twist in the desired camera frame, covariance ``Sigma`` from
  :func:`vs_mujoco.perception.estimation.pose_uncertainty`). In the camera frame at w that
  is ``A(w) w delta``, ``A`` the adjoint of ``T(w)^-1 T(1)``, and the features' pixel
  lengths move by ``J(w) A(w) w delta`` (``J = D L``, the pixel-length interaction matrix of
  the model's features there). :func:`image_effect_px` is ``sigmas`` standard deviations of
  the worst feature over the path;
* the tracking deviation: the feedback follows s*(t) with an error, a measured allowance
  (``planner.tracking_allowance`` of the image diagonal).

A margin [px] the plan keeps to losing a target is the configured margin plus the plan's
(``fov_margin_px + margin_min`` for a target's field of view, ``occlusion_margin_px +
margin_min`` for a sphere pair); it is predicted to hold when it exceeds the allowance
(:func:`predicted_margins`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import invert_transform, skew
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.projection import Projection, smallest_gaps_px
from vs_mujoco.geometry.targets import ellipse_margin_px, project_targets, stacked_features
from vs_mujoco.planning.plan import ConstraintResult, Plan
from vs_mujoco.scene.settings import PlannerConfig

__all__ = ["ExecutionAllowance", "PredictedMargin", "adjoint", "image_effect_px",
           "planned_margins_px", "predicted_margins", "thin_margin_note"]

#: samples of w the image effect is evaluated at
EFFECT_SAMPLES = 21


@dataclass(frozen=True)
class ExecutionAllowance:
    """The image margin [px] execution may use up.

    Attributes:
        estimate_px: ``sigmas`` standard deviations of the estimate's effect on the features
            [px] (:func:`image_effect_px`); None where the estimate's uncertainty is unknown.
        tracking_px: the tracking-deviation allowance [px].
        sigmas: the confidence, in standard deviations.
    """

    estimate_px: float | None
    tracking_px: float
    sigmas: float

    @property
    def total_px(self) -> float:
        """Both together [px] (the tracking part alone where the estimate's is unknown)."""
        return self.tracking_px + (self.estimate_px or 0.0)


@dataclass(frozen=True)
class PredictedMargin:
    """One image constraint of a plan: its name, the margin [px] the plan keeps to losing the
    target (configured margin plus the plan's), and that margin less the allowance."""

    name: str
    kept_px: float
    predicted_px: float


def adjoint(T: np.ndarray) -> np.ndarray:
    """(6, 6) the adjoint of the transform T (4, 4) on twists [v, omega]: a twist in the frame
    of T's child, expressed in its parent frame."""
    R, p = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = R
    A[:3, 3:] = skew(p) @ R
    return A


def image_effect_px(path: PolynomialPath, model: tuple[Target, ...], layout: FeatureLayout,
                    intr: Intrinsics, covariance: np.ndarray, sigmas: float,
                    n: int = EFFECT_SAMPLES) -> float:
    """``sigmas`` standard deviations [px] of the largest feature displacement the estimate's
    error (a twist of covariance ``covariance`` (6, 6) in the desired camera frame, [m, rad])
    makes along ``path`` (F0), to first order (see the module docstring); ``intr`` turns the
    features into px."""
    T_end = path.pose(1.0)
    worst = 0.0
    for w in np.linspace(0.0, 1.0, n)[1:]:
        T = path.pose(float(w))
        s, L = stacked_features(project_targets(model, T), layout)
        J = layout.pixel_length_jacobian(s, intr) @ L @ adjoint(invert_transform(T) @ T_end)
        var = np.einsum("fi,ij,fj->f", J, (w * w) * covariance, J)
        worst = max(worst, float(np.sqrt(np.max(np.maximum(var, 0.0)))))
    return sigmas * worst


def _kept_px(c: ConstraintResult, cfg: PlannerConfig) -> float | None:
    """The margin [px] constraint ``c`` keeps to losing a target, None for one that is not an
    image margin."""
    if c.unit != "px":
        return None
    if c.name.endswith(".fov"):
        return cfg.fov_margin_px + c.margin_min
    if c.name.endswith((".occlusion", ".separation")):
        return cfg.occlusion_margin_px + c.margin_min
    return None  # a polynomial's sampled values (certify.py), not a margin kept


def predicted_margins(plan: Plan, cfg: PlannerConfig, allowance: ExecutionAllowance
                      ) -> list[PredictedMargin]:
    """The plan's image margins (field of view, sphere occlusion, circle separation), the
    thinnest first, with what is left of each after ``allowance``."""
    out = []
    for c in plan.constraints:
        kept = _kept_px(c, cfg)
        if kept is not None:
            out.append(PredictedMargin(c.name, kept, kept - allowance.total_px))
    return sorted(out, key=lambda m: m.predicted_px)


def thin_margin_note(plan: Plan, cfg: PlannerConfig, allowance: ExecutionAllowance
                     ) -> str | None:
    """``thin_margin: ...`` naming the thinnest image margin of ``plan`` where it is below the
    allowance, or None where every image margin holds with it."""
    margins = predicted_margins(plan, cfg, allowance)
    if not margins or margins[0].predicted_px >= 0.0:
        return None
    m = margins[0]
    est = ("unknown" if allowance.estimate_px is None else
           f"{allowance.estimate_px:.1f} px at {allowance.sigmas:g} sigma")
    return (f"thin_margin: {m.name} keeps {m.kept_px:.1f} px, less than the execution "
            f"allowance of {allowance.total_px:.1f} px (the estimate's uncertainty in the "
            f"image: {est}; tracking deviation: {allowance.tracking_px:.1f} px); a target may "
            "be lost")


def planned_margins_px(projections: list[list[Projection]], kinds: list[str],
                       intr: Intrinsics, every: int = 4) -> np.ndarray:
    """Per row of a reference (its model projections, each target's ``kinds``), the planned
    image margin [px of ``intr``]: the smallest distance of an ellipse to the image border and
    of the gaps between sphere images, the same measures as the loop's measured margins
    (:func:`vs_mujoco.servo.evaluation.measured_margins`). Computed at every ``every``-th row
    and the last, linearly interpolated between; (rows,)."""
    n = len(projections)
    idx = np.unique(np.r_[np.arange(0, n, max(int(every), 1)), n - 1])
    fov, sph = [], []
    for i in idx:
        ells = [p.ellipse.to_pixels(intr) for p in projections[i]]
        fov.append(min(ellipse_margin_px(e, intr) for e in ells))
        sph.append([e.row for e, k in zip(ells, kinds, strict=True) if k == "sphere"])
    gap = smallest_gaps_px(np.reshape(sph, (len(idx), kinds.count("sphere"), 5)))
    return np.interp(np.arange(n), idx, np.minimum(np.array(fov, dtype=float), gap))
