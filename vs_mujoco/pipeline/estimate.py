"""The stages of a scene's task, each one arrow of the data flow, callable alone: measure a
view, estimate the displacement (VVS), plan the path (with the arm's reachability).

:func:`vs_mujoco.pipeline.run.run_pipeline` chains them with the servo loop; the CLI's
``estimate`` and ``plan`` commands call them directly. Ground truth (the simulation's poses) is
used only for reporting, never as input to the estimate, the plan or the controller.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vs_mujoco.exceptions import (
    EstimationError,
    InvalidArgumentError,
    ProjectionError,
    UnreachablePoseError,
)
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout, add_uniform_noise
from vs_mujoco.geometry.frames import pose_error
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.targets import perturb_model, targets_in_frame
from vs_mujoco.perception.estimation import (
    Estimate,
    PoseUncertainty,
    estimate_displacement,
    pose_uncertainty,
)
from vs_mujoco.perception.extraction import Detection, detect_targets, measured_features
from vs_mujoco.scene.settings import Scene, layout_for
from vs_mujoco.servo.records import EstimateSummary
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import Views

__all__ = ["EstimateReport", "Measurement", "estimate_scene", "measure", "prefer_reachable"]


@dataclass
class Measurement:
    """Features measured in one rendered image.

    Attributes:
        image: (H, W, 3) uint8 render.
        detections: per target.
        features: (F,) normalised with the *estimated* intrinsics, noise included.
    """

    image: np.ndarray
    detections: list[Detection]
    features: np.ndarray


def measure(sim: Simulation, scene: Scene, layout: FeatureLayout, rng: np.random.Generator,
            noise_px: float | None = None, intr: Intrinsics | None = None) -> Measurement:
    """Render the hand camera at the simulation's current state and measure the features.

    Args:
        noise_px: half-width of the uniform feature noise [px] (default: the scene's).
        intr: intrinsics that normalise the features (default: the scene's estimate).

    Raises:
        TargetNotVisibleError: a target is not cleanly visible (the message says which/why).
    """
    img = sim.render_camera()
    dets = detect_targets(img, scene.targets, options=sim.extraction_options)
    intr = intr or scene.camera.intrinsics_estimate
    s = measured_features(dets, layout, intr)
    a = scene.camera.feature_noise_px if noise_px is None else noise_px
    return Measurement(img, dets, add_uniform_noise(s, layout, intr, a, rng))


@dataclass
class EstimateReport:
    """The estimate of a scene's displacement, with the truth for comparison.

    Attributes:
        estimate: the VVS result (virtual path, candidates).
        model: the target model used, in the initial camera frame.
        layout: its feature layout.
        s_desired: (F,) features measured in the desired image (normalised, estimated K; the
            mean over ``camera.desired_frames`` images).
        T_true: (4, 4) the true displacement (from the simulation; for reporting only).
        noise_px, seed: the feature noise and seed used.
        intrinsics: which K normalised the features (``"estimate"`` or ``"true"``).
        choice: why the returned candidate is not the VVS's best one
            (:func:`prefer_reachable`); empty when it is.
        uncertainty: the estimate's linearised uncertainty at the estimated pose under the
            feature noise (:func:`vs_mujoco.perception.estimation.pose_uncertainty`); None where the
            features do not fix the pose there.
    """

    estimate: Estimate
    model: tuple[Target, ...]
    layout: FeatureLayout
    s_desired: np.ndarray
    T_true: np.ndarray
    noise_px: float
    seed: int
    intrinsics: str = "estimate"
    choice: str = ""
    uncertainty: PoseUncertainty | None = None

    @property
    def error(self) -> tuple[float, float]:
        """(translation error [m], rotation error [rad]) of the estimate."""
        return pose_error(self.estimate.T, self.T_true)

    def summary(self) -> EstimateSummary:
        """The record of result.json's ``estimate``."""
        est, u = self.estimate, self.uncertainty
        b = est.best
        return EstimateSummary(est.T, self.T_true, b.iterations, b.converged, b.stop,
                               b.residual_px, self.noise_px, self.seed, self.intrinsics,
                               est.ambiguous, self.choice,
                               None if u is None else u.sigma_t_m,
                               None if u is None else u.sigma_r_rad,
                               tuple((c, r) for c, r in est.candidates))

    def to_dict(self) -> dict[str, Any]:
        """The estimate.json record: the summary and each VVS start."""
        return {**self.summary().to_dict(),
                "starts": [{"stop": r.stop, "iterations": r.iterations,
                            "residual_px": r.residual_px, "converged": r.converged}
                           for r in self.estimate.runs]}


def estimate_scene(scene: Scene, sim: Simulation, views: Views, *, noise_px: float | None = None,
                   seed: int | None = None, intrinsics: str = "estimate",
                   arm: tuple[Kinematics, Views] | None = None) -> EstimateReport:
    """Render the desired view, measure its features and estimate the displacement by VVS.

    The target model is the scene's targets in the true initial camera frame, perturbed by
    ``scene.estimation.prior_noise_m``; features use the estimated intrinsics (or, with
    ``intrinsics="true"``, the true ones: the accuracy of the method alone). With ``arm``
    (the kinematics the controller believes and the views through them, as
    :func:`vs_mujoco.pipeline.run.believed_kinematics` gives them), an ambiguous estimate goes to
    the best-fitting candidate the arm can take (:func:`prefer_reachable`).

    Raises:
        TargetNotVisibleError: a target is not cleanly visible in the desired image.
        EstimationError: VVS did not converge from any start.
    """
    seed = scene.camera.seed if seed is None else seed
    rng = np.random.default_rng(seed)
    noise = scene.camera.feature_noise_px if noise_px is None else noise_px
    model = perturb_model(targets_in_frame(scene.targets, views.T_world_initial),
                          scene.estimation.prior_noise_m, rng)
    layout = layout_for(model, scene.features)
    if intrinsics not in ("estimate", "true"):
        raise InvalidArgumentError(f"intrinsics must be 'estimate' or 'true', got "
                                   f"{intrinsics!r}")
    q_before = sim.q
    sim.set_q(views.q_desired)
    intr = scene.camera.intrinsics if intrinsics == "true" else scene.camera.intrinsics_estimate
    # camera.desired_frames images of the desired view (each with its own noise), averaged
    s_desired = np.mean([measure(sim, scene, layout, rng, noise, intr).features
                         for _ in range(scene.camera.desired_frames)], axis=0)
    sim.set_q(q_before)
    est = estimate_displacement(model, s_desired, layout, intr, scene.estimation, rng)
    rep = EstimateReport(est, model, layout, s_desired, views.T_initial_desired, noise, seed,
                         intrinsics)
    rep = rep if arm is None else prefer_reachable(rep, *arm)
    try:
        u = pose_uncertainty(model, rep.estimate.T, layout, intr, noise,
                             scene.camera.desired_frames)
    except (EstimationError, ProjectionError):
        u = None
    return replace(rep, uncertainty=u)


def prefer_reachable(report: EstimateReport, kin: Kinematics, views: Views,
                     limit_margin: float = 0.02) -> EstimateReport:
    """Among the candidates of an ambiguous estimate (poses that explain the desired image
    within the VVS threshold), the best-fitting one whose desired view the arm can take: IK
    ``limit_margin`` inside the joint limits (the controller's margin), away from singular
    configurations, seeded at the desired view's configuration (the arm took that view). The
    report unchanged when the estimate is not ambiguous, when its best is reachable, or when
    no candidate is.

    Noise can make a wrong pose fit better: on rotation_circles_08217 (two rings) the wrong
    candidate's residual is 0.31 px and the true one's 0.48 px; the wrong one lies 36 cm away,
    beyond joint 7's limit, and the run timed out against it."""
    from vs_mujoco.servo.control import SINGULAR_REGION

    est = report.estimate
    if not est.ambiguous:
        return report
    seeds = kin.branch_seeds(views.q_desired, 1.0, views.q_initial, views.q_desired)
    for k, (T, _) in enumerate(est.candidates):
        try:
            _, s, _ = kin.solve_ik_branch(views.T_world_initial @ T, seeds,
                                          limit_margin=limit_margin,
                                          smin_min=0.5 * SINGULAR_REGION)
        except UnreachablePoseError:
            continue
        if s < 0.5 * SINGULAR_REGION:
            continue
        if k == 0:
            return report
        r0, rk = est.candidates[0][1], est.candidates[k][1]
        return replace(
            report, estimate=est.choose(k),
            choice=(f"candidate {k} ({rk:.2f} px) chosen: the {k} before it (the VVS's best "
                    f"first, {r0:.2f} px) need the arm beyond its joint limits or near a "
                    "singular configuration"))
    return report
























