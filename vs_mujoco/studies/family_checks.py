"""What a scene of a hard family must satisfy once it is drawn and validated
(:mod:`vs_mujoco.studies.families`), on the true ends, true targets and true K.

* Both arm configurations outside the controller's avoidance region
  (:data:`vs_mujoco.servo.control.AVOID_REGION`, where its null space climbs the
  manipulability and the arm converges imprecisely).
* A desired view that fixes its own pose: :func:`scene_sigma_t` at most ``MAX_SIGMA_T_M``, so
  that a run tests the plan and not the estimate.
* An arm that can carry the camera along the straight path between the two views
  (:func:`arm_follows_straight_path`).
* The family's own property on the unplanned straight path (b = d = 0,
  :func:`straight_path_margins`): ``fov``, a target at least ``FOV_OUT_PX`` out of the image
  somewhere on it and every target at least ``FOV_IN_PX`` inside at both ends; ``occlusion``,
  two sphere images overlapping by at least ``OVERLAP_PX`` somewhere on it and at least
  ``END_GAP_PX`` apart at both ends; ``rotation``, none beyond the checks above.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vs_mujoco.exceptions import EstimationError, ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Sphere, Target
from vs_mujoco.geometry.projection import smallest_gaps_px
from vs_mujoco.geometry.targets import fov_margin_px, project_targets, targets_in_frame
from vs_mujoco.perception.estimation import pose_uncertainty
from vs_mujoco.scene.robots import DEFAULT_ROBOT, RobotDescription
from vs_mujoco.scene.settings import Scene, default_layout, layout_for
from vs_mujoco.servo.control import AVOID_REGION, JointCommand
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import Views
from vs_mujoco.studies.random_scenes import FEATURE_NOISE_PX, default_kinematics

__all__ = ["ARM_SAMPLES", "END_GAP_PX", "FOV_IN_PX", "FOV_OUT_PX", "MAX_SIGMA_T_M",
           "OVERLAP_PX", "STRAIGHT_SAMPLES", "arm_follows_straight_path", "desired_sigma_t",
           "family_check", "scene_sigma_t", "straight_path_margins"]

#: the fov family's straight path takes a target at least this far [px] out of the image
FOV_OUT_PX = 30.0
#: ... while every target is at least this far [px] inside both end views
FOV_IN_PX = 20.0
#: the occlusion family's straight path overlaps two sphere images by at least this [px]
OVERLAP_PX = 20.0
#: the smallest gap [px] between sphere images at both ends of an occlusion scene
END_GAP_PX = 6.0
#: the desired view must fix its own pose (:func:`desired_sigma_t`, the scenes' feature noise,
#: the true targets and K): at most this [m] of 1-sigma uncertainty of the camera centre
MAX_SIGMA_T_M = 0.03
#: samples of the straight path for the family checks
STRAIGHT_SAMPLES = 81
#: camera poses of the straight path the arm must follow from its initial configuration
ARM_SAMPLES = 2 * STRAIGHT_SAMPLES - 1


def _sigma_t(model: tuple[Target, ...], T: np.ndarray, layout: FeatureLayout,
             intr: Intrinsics, noise_px: float, frames: int = 1) -> float:
    """:func:`vs_mujoco.perception.estimation.pose_uncertainty`'s ``sigma_t_m``; inf where the
    features do not fix the pose (or a target has no image)."""
    try:
        return pose_uncertainty(model, T, layout, intr, noise_px, frames).sigma_t_m
    except (EstimationError, ProjectionError):
        return np.inf


def desired_sigma_t(spheres: list[dict], T_cd: np.ndarray, intr: Intrinsics,
                    noise_px: float = FEATURE_NOISE_PX) -> float:
    """How well the desired view fixes its pose: the linearised 1-sigma uncertainty [m] of the
    camera centre along its worst direction
    (:func:`vs_mujoco.perception.estimation.pose_uncertainty`),
    the spheres (dicts, in F0) seen from ``T_cd`` (4, 4, in F0) through ``intr`` with the
    paper's features and ``noise_px`` of feature noise; inf where they do not fix it."""
    model = tuple(Sphere(f"s{i}", t["center"], t["radius"], (1, 0, 0))
                  for i, t in enumerate(spheres))
    return _sigma_t(model, T_cd, default_layout(model), intr, noise_px)


def scene_sigma_t(scene: Scene, views: Views) -> float:
    """:func:`desired_sigma_t` of a loaded scene: its true targets in the initial camera frame,
    its features, true K, feature noise and desired frames, at the true desired view [m]."""
    model = targets_in_frame(scene.targets, views.T_world_initial)
    return _sigma_t(model, views.T_initial_desired, layout_for(model, scene.features),
                    scene.camera.intrinsics, scene.camera.feature_noise_px,
                    scene.camera.desired_frames)


def straight_path_margins(scene: Scene, views: Views, n: int = STRAIGHT_SAMPLES) -> dict:
    """On the straight path (b = d = 0) between the true ends, true targets and true K:
    ``fov_px`` (n,), the smallest FOV margin per sample, and ``gap_px`` (n,), the smallest
    gap between two sphere images (inf without two spheres)."""
    intr = scene.camera.intrinsics
    model = targets_in_frame(scene.targets, views.T_world_initial)
    poses = PolynomialPath(views.T_initial_desired, 2, 2).poses(np.linspace(0, 1, n))
    spheres = [t for t in model if t.kind == "sphere"]
    fov, rows = np.full(n, -1e3), np.full((n, len(spheres), 5), np.nan)
    for k, T in enumerate(poses):
        try:
            projs = project_targets(model, T)
        except ProjectionError:
            continue  # its gap stays inf
        fov[k] = min(fov_margin_px(p, intr) for p in projs)
        rows[k] = np.reshape([p.ellipse.to_pixels(intr).row
                              for p, t in zip(projs, model, strict=True)
                              if t.kind == "sphere"], (len(spheres), 5))
    return {"fov_px": fov, "gap_px": smallest_gaps_px(rows)}


def arm_follows_straight_path(kin: Kinematics, views: Views, n: int = ARM_SAMPLES) -> list[str]:
    """Whether the arm can carry the camera along the straight path (b = d = 0) between the
    true ends: IK by continuation from the initial configuration at ``n`` poses
    (:meth:`Kinematics.follow_poses`), inside the controller's joint-limit margin
    (:class:`vs_mujoco.servo.control.JointCommand`), no joint jumping to another branch. Empty if it
    can, else why not.

    A family's promise is about the images (the straight path loses a target, images
    overlap, IBVS retreats), so its poses must be ones the arm can move between: a large turn
    of the camera can take a joint (the Panda's 7) to its limit, and the configuration that
    reaches the desired view on another branch is then too far from the initial one for a
    self-motion."""
    poses = PolynomialPath(views.T_initial_desired, 2, 2).poses(np.linspace(0, 1, n))
    _, stop, why = kin.follow_poses(views.T_world_initial @ poses[1:], views.q_initial,
                                    limit_margin=JointCommand.limit_margin)
    return [] if stop is None else [
        f"the arm cannot follow the straight camera path from its initial configuration: at "
        f"w = {(stop + 1) / (n - 1):.3f}, {why}"]


def _property_failures(family: str, scene: Scene, views: Views) -> list[str]:
    """The ``fov`` or ``occlusion`` family's own property on the straight path: what fails."""
    m = straight_path_margins(scene, views)
    ends = [m["fov_px"][0], m["fov_px"][-1]]
    if family == "fov":
        bad = [] if np.min(m["fov_px"]) <= -FOV_OUT_PX else [
            f"the straight path keeps every target within {-np.min(m['fov_px']):.1f} px "
            "of the image"]
        return bad + ([] if min(ends) >= FOV_IN_PX else ["a target near a border at an "
                                                          "end"])
    bad = [] if np.min(m["gap_px"]) <= -OVERLAP_PX else [
        f"sphere images overlap by only {-np.min(m['gap_px']):.1f} px on the straight path"]
    return bad + ([] if min(m["gap_px"][0], m["gap_px"][-1]) >= END_GAP_PX else [
        "sphere images too close at an end"])


def family_check(family: str, robot: RobotDescription = DEFAULT_ROBOT
                 ) -> Callable[[Scene, Views], list[str]]:
    """The checks of a ``fov``, ``occlusion`` or ``rotation`` scene of ``robot`` (see the
    module docstring), on the validated scene: what fails (empty: it holds)."""
    kin = default_kinematics(robot)  # once per scene, not per draw

    def check(scene: Scene, views: Views) -> list[str]:
        bad = [f"the {which} arm configuration is in the controller's avoidance region "
               f"(smallest singular value of the camera Jacobian {s:.3f} < {AVOID_REGION})"
               for which, q in (("initial", views.q_initial), ("desired", views.q_desired))
               if (s := kin.jacobian_smin(q)) < AVOID_REGION]
        if bad:
            return bad
        sigma = scene_sigma_t(scene, views)
        if sigma > MAX_SIGMA_T_M:
            return [f"the desired view does not fix its pose: under the scene's feature noise "
                    f"the camera centre's 1-sigma uncertainty is {100 * sigma:.1f} cm "
                    f"(> {100 * MAX_SIGMA_T_M:.0f} cm)"]
        bad = arm_follows_straight_path(kin, views)
        if bad or family == "rotation":
            return bad
        return _property_failures(family, scene, views)
    return check
