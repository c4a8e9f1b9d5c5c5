"""The stages of a scene's task, each one arrow of the data flow, callable alone: measure a
view, estimate the displacement (VVS), plan the path (with the arm's reachability).

:func:`vs_mujoco.pipeline.run_pipeline` chains them with the servo loop; the CLI's
``estimate`` and ``plan`` commands call them directly. Ground truth (the simulation's poses) is
used only for reporting, never as input to the estimate, the plan or the controller.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .camera import Intrinsics
from .config import ControllerConfig, Scene
from .dry_run import dry_run
from .estimation import Estimate, PoseUncertainty, estimate_displacement, pose_uncertainty
from .exceptions import (
    EstimationError,
    InvalidArgumentError,
    ProjectionError,
    UnreachablePoseError,
)
from .extraction import Detection, detect_targets, measured_features
from .features import FeatureLayout, add_uniform_noise
from .frames import invert_transform, matrix_to_rotvec, pose_error
from .path import PolynomialPath
from .planner import Plan, Problem, evaluate_path, plan_path
from .planning import Reach
from .primitives import Obstacle, Target
from .robot import Kinematics
from .simulation import Simulation
from .targets import layout_for, perturb_model, targets_in_frame
from .trajectory import time_law
from .views import Views

__all__ = ["ArmChain", "EstimateReport", "Measurement", "arm_follows", "check_reachable",
           "estimate_scene", "measure", "plan_scene", "planning_problem", "prefer_reachable"]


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
            feature noise (:func:`vs_mujoco.estimation.pose_uncertainty`); None where the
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

    def to_dict(self) -> dict:
        """The estimate.json record."""
        est, T, Tt = self.estimate, self.estimate.T, self.T_true
        dt, dr = self.error
        b = est.best
        return {
            "estimated": {"rotation_vector": matrix_to_rotvec(T[:3, :3]),
                          "translation_m": T[:3, 3], "translation_cm": 100 * T[:3, 3]},
            "true": {"rotation_vector": matrix_to_rotvec(Tt[:3, :3]),
                     "translation_m": Tt[:3, 3], "translation_cm": 100 * Tt[:3, 3]},
            "difference": {
                "rotation_vector": matrix_to_rotvec(T[:3, :3]) - matrix_to_rotvec(Tt[:3, :3]),
                "translation_m": T[:3, 3] - Tt[:3, 3],
                "translation_error_m": dt, "rotation_error_rad": dr,
                "rotation_error_deg": float(np.rad2deg(dr))},
            "iterations": b.iterations, "converged": b.converged, "stop": b.stop,
            "final_residual_px": b.residual_px, "noise_px": self.noise_px, "seed": self.seed,
            "intrinsics": self.intrinsics,
            "ambiguous": est.ambiguous, "choice": self.choice,
            "uncertainty": None if (u := self.uncertainty) is None else {
                "sigma_t_m": u.sigma_t_m, "sigma_t_cm": 100 * u.sigma_t_m,
                "sigma_r_rad": u.sigma_r_rad, "sigma_r_deg": float(np.rad2deg(u.sigma_r_rad))},
            "candidates": [{"rotation_vector": matrix_to_rotvec(c[:3, :3]),
                            "translation_m": c[:3, 3], "residual_px": r,
                            "error_to_true": dict(zip(("translation_m", "rotation_rad"),
                                                      pose_error(c, Tt), strict=True))}
                           for c, r in est.candidates],
            "starts": [{"stop": r.stop, "iterations": r.iterations,
                        "residual_px": r.residual_px, "converged": r.converged}
                       for r in est.runs],
        }


def estimate_scene(scene: Scene, sim: Simulation, views: Views, *, noise_px: float | None = None,
                   seed: int | None = None, intrinsics: str = "estimate",
                   arm: tuple[Kinematics, Views] | None = None) -> EstimateReport:
    """Render the desired view, measure its features and estimate the displacement by VVS.

    The target model is the scene's targets in the true initial camera frame, perturbed by
    ``scene.estimation.prior_noise_m``; features use the estimated intrinsics (or, with
    ``intrinsics="true"``, the true ones: the accuracy of the method alone). With ``arm``
    (the kinematics the controller believes and the views through them, as
    :func:`vs_mujoco.pipeline.believed_kinematics` gives them), an ambiguous estimate goes to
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
    from .control import SINGULAR_REGION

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


def planning_problem(scene: Scene, model: tuple[Target, ...], views: Views,
                     reach: Reach | None = None) -> Problem:
    """The planner's input: the model in F0, the scene's obstacles moved into F0 (from the
    initial camera pose, as the model is), the estimated intrinsics, the planner settings,
    and the arm's reach (:func:`arm_reach`) if given."""
    T = invert_transform(views.T_world_initial)
    obstacles = tuple(Obstacle(T[:3, :3] @ o.center + T[:3, 3], o.safe_distance, o.radius)
                      for o in scene.obstacles)
    return Problem(tuple(model), obstacles, scene.camera.intrinsics_estimate, scene.planner,
                   scene.features, reach)


#: the planner keeps the wrist point this far [m] inside the arm's reach (the numerical
#: maximum, Kinematics.wrist_reach_m), or as far as the path's ends are where they are closer
REACH_MARGIN_M = 0.02


def arm_reach(kin: Kinematics, views: Views, T_estimate: np.ndarray) -> Reach:
    """The arm's reach in F0 for the planner: the shoulder and the wrist point
    (:meth:`Kinematics.wrist_in_camera`), radius ``wrist_reach_m - REACH_MARGIN_M``, widened to
    5 mm beyond the path's ends where they lie farther (the ends are given: the arm took the
    initial view, and the estimated end is the VVS's, see END_EXCUSE_M)."""
    T = invert_transform(views.T_world_initial)
    r = Reach(T[:3, :3] @ kin.shoulder() + T[:3, 3], kin.wrist_in_camera(),
              kin.wrist_reach_m() - REACH_MARGIN_M)
    ends = max(r.distance(np.eye(4)), r.distance(T_estimate))
    return Reach(r.shoulder, r.wrist_in_camera, max(r.radius, ends + 0.005))


#: path points this close to the planned end (position [m] and rotation [rad]) are not
#: required reachable: the planned end is the VVS estimate, several cm from the desired view
#: on random scenes, and beyond the arm's reach there the final convergence on the measured
#: view takes over; the desired view itself was taken by the arm. Set on the sphere scenes of
#: seeds 7000-7099 (tuning data since): checking every end but the last refused 5 of 100, on 4
#: of which the straight strategy, following the same path, converged; the refused points of
#: spheres_07041 and 07045 were 5.6 and 5.4 cm, 7.4 and 5.4 degrees from the planned end, with
#: estimates 12.7 and 5.7 cm off.
END_EXCUSE_M = 0.1
END_EXCUSE_RAD = 0.2


def check_reachable(plan: Plan, kin: Kinematics, views: Views, max_checks: int = 40,
                    limit_margin: float = 0.02) -> tuple[bool, str]:
    """Whether the arm can execute the planned camera poses: IK at up to ``max_checks`` evenly
    spaced segment ends before the last, ``limit_margin`` inside the joint limits (the
    controller's margin), away from singular configurations: the first solution, over the
    seeds of :meth:`Kinematics.branch_seeds` (the interpolation between the two views'
    configurations, the previous solution, ...), that is not within ``SINGULAR_REGION / 2``
    of a singularity (smallest singular value of the camera Jacobian). The desired view itself
    must lie outside the controller's damped region (``SINGULAR_REGION``): there the arm
    cannot follow the commanded twist, and the run would time out."""
    from .control import SINGULAR_REGION

    s_end = kin.jacobian_smin(views.q_desired)
    if s_end < SINGULAR_REGION:
        return False, (f"the desired view needs the arm near a singular configuration "
                       f"(smallest singular value of the camera Jacobian {s_end:.3f} < "
                       f"{SINGULAR_REGION}): it cannot follow a twist precisely there")
    # the last end, and the ends within END_EXCUSE_M / END_EXCUSE_RAD of it, are left out: the
    # desired view was taken by the arm, so it is reachable, and the planned end is only the
    # *estimate* of it (which can sit just past a joint limit)
    idx = np.unique(np.linspace(0, plan.num_seg, min(plan.num_seg, max_checks) + 1).round()
                    .astype(int))[:-1]
    q = views.q_initial
    end = plan.poses[-1]
    for i in idx:
        D = invert_transform(plan.poses[i]) @ end
        if np.linalg.norm(D[:3, 3]) <= END_EXCUSE_M and \
                np.linalg.norm(matrix_to_rotvec(D[:3, :3])) <= END_EXCUSE_RAD:
            continue  # within the estimate's error of the planned end (see END_EXCUSE_M)
        T = views.T_world_initial @ plan.poses[i]
        try:
            seeds = kin.branch_seeds(q, float(plan.w[i]), views.q_initial, views.q_desired)
            qi, si, err = kin.solve_ik_branch(T, seeds,
                                              limit_margin=limit_margin,
                                              smin_min=0.5 * SINGULAR_REGION)
        except UnreachablePoseError as e:
            return False, f"segment end {i} (w = {plan.w[i]:.3f}): {e}"
        if si < 0.5 * SINGULAR_REGION:
            return False, f"segment end {i} (w = {plan.w[i]:.3f}): {err}"
        q = qi
    return True, ""


#: feasible paths re-planned from random starts when the arm cannot follow the first one
IK_REPLANS = 4


#: other configurations at the path's end for the time law's IK chain, tried in this order
#: when the arm does not execute the plan on the desired view's: IK at the planned end seeded
#: at the desired view's configuration with joint 7, then joint 5, turned by these [rad] (the
#: joints a 130-170 degree roll holds at their margins), then ARM_END_RANDOM seeded random
#: configurations. Found on fov_spheres_08512 and 08520 (tuning seeds): refused on the desired
#: view's branch (joint 7, and joints 4 and 7, held), executed on j7 + 1 and j5 - 2.
ARM_END_TURNS = ((6, 1.0), (6, -1.0), (6, 2.0), (6, -2.0),
                 (4, 1.0), (4, -1.0), (4, 2.0), (4, -2.0))
ARM_END_RANDOM = 4


def arm_end_candidates(kin: Kinematics, views: Views, T_end: np.ndarray,
                       limit_margin: float = 0.05) -> list[tuple[str, np.ndarray]]:
    """Configurations (name, q (7,) [rad]) placing the camera at ``T_end`` (4, 4, world), on
    other branches than the desired view's: IK from the seeds of ``ARM_END_TURNS`` and
    ``ARM_END_RANDOM`` (deterministic), ``limit_margin`` inside the limits, outside the
    controller's damped region, each at least 0.1 rad (norm) from the desired view's and from
    the others."""
    from .control import SINGULAR_REGION

    seeds = []
    for j, turn in ARM_END_TURNS:
        q = np.array(views.q_desired, dtype=float)
        q[j] += turn
        seeds.append((f"joint {j + 1} {turn:+g} rad", q))
    rng = np.random.default_rng(0xA4E)
    seeds += [(f"random {k}", kin.q_lower + rng.uniform(size=7) * (kin.q_upper - kin.q_lower))
              for k in range(ARM_END_RANDOM)]
    out: list[tuple[str, np.ndarray]] = []
    for name, seed in seeds:
        try:
            q = kin.solve_ik(T_end, seed, limit_margin=limit_margin)
        except UnreachablePoseError:
            continue
        if kin.jacobian_smin(q) < SINGULAR_REGION:
            continue
        if all(np.linalg.norm(q - o) > 0.1 for o in [views.q_desired, *(c for _, c in out)]):
            out.append((f"from the desired view's with {name}", q))
    return out


EndCandidates = Callable[[np.ndarray], list[tuple[str, np.ndarray]]]
#: the name :func:`arm_follows` gives the chain by continuation (the plan's arm_continuation)
CONTINUATION = "the arm's joint path by continuation from its start"


@dataclass(frozen=True)
class ArmChain:
    """Another IK chain than the default one, on which the arm executes a plan
    (:func:`arm_follows`).

    Attributes:
        name: what the chain is, for the plan's notes.
        q_end: (7,) [rad] the configuration the chain is led to at the path's end
            (``Plan.arm_end``); None for the chain by continuation from the arm's start
            (``Plan.arm_continuation``).
    """

    name: str
    q_end: np.ndarray | None = None

    @property
    def continuation(self) -> bool:
        """Whether this is the chain by continuation."""
        return self.q_end is None


def arm_follows(plan: Plan, kin: Kinematics, views: Views, cfg: ControllerConfig,
                execution: bool = False, end_candidates: EndCandidates | None = None
                ) -> tuple[bool, str, ArmChain | None]:
    """Whether the arm can execute ``plan``: every checked pose reachable away from the limits
    and singular configurations (:func:`check_reachable`) and, with ``execution`` and the
    trajectory tracker, the plan executed kinematically under the loop's joint command, timed
    by its time law, following the path and settling on the desired view
    (:func:`vs_mujoco.dry_run.dry_run`, ``T_world_final`` the believed desired view: on seeds
    8500-8599 the four feasible plans that timed out passed the first check and failed the
    second; ``planner.check_execution``, on by default). Where it does not on the time law's
    chain towards the desired view's configuration, the chain by continuation from the arm's
    start (:meth:`Kinematics.follow_poses`; name ``CONTINUATION``) and then the chain towards
    each of :func:`arm_end_candidates` are executed in turn (``end_candidates``: the same,
    given the end pose (4, 4, world), e.g. memoised over the paths of one task). The
    continuation comes first: the seeded chain jumps to the desired view's branch where the
    two branches do not meet (on fov_spheres_08837, a tuning scene of seeds 8800-8899, it
    ended the path with joint 7 held at its margin, refused; the continuation executes it).
    Returns (ok, why not on the default chain, None or the other :class:`ArmChain` on which
    the arm executes it)."""
    ok, why = check_reachable(plan, kin, views)
    if not ok or not execution or cfg.tracking != "trajectory":
        return ok, why, None

    def executes(q_end: np.ndarray, continuation: bool = False) -> tuple[bool, str]:
        law = time_law(plan.path, cfg, kin, views.T_world_initial, views.q_initial,
                       q_hint=q_end, continuation=continuation)
        if continuation and not law.continuation:
            return False, "the arm cannot follow the path by continuation"
        run = dry_run(plan.path, law, kin, views.T_world_initial, views.q_initial, cfg,
                      T_world_final=views.T_world_desired)
        return run.reached, run.reason()

    ok, why = executes(views.q_desired)
    if ok:
        return True, "", None
    if executes(views.q_desired, continuation=True)[0]:
        return True, why, ArmChain(CONTINUATION)
    ends = end_candidates or (lambda T: arm_end_candidates(kin, views, T))
    for name, q in ends(views.T_world_initial @ plan.poses[-1]):
        if executes(q)[0]:
            return True, why, ArmChain(name, q)
    return False, why, None


def plan_scene(scene: Scene, model: tuple[Target, ...], views: Views, T_estimate: np.ndarray,
               kin: Kinematics | None = None,
               rng: np.random.Generator | None = None) -> tuple[Plan, Plan]:
    """The straight (b = d = 0) evaluation and the planned path from F0 to ``T_estimate``.

    The IK check (``planner.check_ik``, :func:`arm_follows`): when the arm cannot follow
    the plan, the straight path is taken if it keeps every image constraint and the arm can
    follow it; else up to ``IK_REPLANS`` other feasible paths are planned from random starts
    and the first the arm can follow is taken (noted); else the plan is marked infeasible,
    with a note saying where.
    """
    reach = arm_reach(kin, views, T_estimate) if scene.planner.check_ik and kin is not None \
        else None
    prob = planning_problem(scene, model, views, reach)
    straight = evaluate_path(PolynomialPath(T_estimate, scene.planner.sigma,
                                            1 if scene.planner.straight_line else
                                            scene.planner.tau), prob)
    plan = plan_path(T_estimate, prob, rng)
    if scene.planner.check_ik and kin is not None and plan.feasible:
        found: dict[bytes, list[tuple[str, np.ndarray]]] = {}

        def ends(T_end: np.ndarray) -> list[tuple[str, np.ndarray]]:
            """arm_end_candidates, once per end pose: every path here ends at T_estimate"""
            key = T_end.tobytes()
            if key not in found:
                found[key] = arm_end_candidates(kin, views, T_end)
            return found[key]

        def follows(p: Plan) -> tuple[bool, str, Plan]:
            """(ok, why not, p with its other end configuration where it needs one)"""
            ok, why, end = arm_follows(p, kin, views, scene.controller,
                                       scene.planner.check_execution, ends)
            if end is not None and end.continuation:
                p = replace(p, arm_continuation=True, notes=(
                    *p.notes, f"the arm's joints follow {end.name}, on which it executes "
                    f"the path; on the chain towards the desired view's, {why}"))
            elif end is not None:
                p = replace(p, arm_end=end.q_end, notes=(
                    *p.notes, f"the arm's joints are led to another configuration at the "
                    f"path's end ({end.name}), on which it executes the path; on the chain "
                    f"towards the desired view's, {why}"))
            return ok, why, p

        ok, why, plan = follows(plan)
        tried = 0
        if not ok and straight.feasible:
            s_ok, _, s_plan = follows(straight)
            if s_ok:  # the unplanned path keeps the image constraints too, the arm follows it
                plan, ok = replace(s_plan, notes=(
                    *s_plan.notes, f"the straight path (b = d = 0) is taken: it keeps every "
                    f"image constraint and the arm can follow it, the optimised path not "
                    f"({why})")), True
        while not ok and tried < IK_REPLANS:  # another feasible path, from a random start
            tried += 1
            other = plan_path(T_estimate, prob, np.random.default_rng([tried, 0x1C]),
                              random_first=True)
            if not other.feasible:
                continue
            o_ok, _, other = follows(other)
            if o_ok:
                plan, ok = replace(other, notes=(*other.notes, f"re-planned {tried} time(s): "
                                                 f"the arm could not follow the first path "
                                                 f"({why})")), True
        if not ok:
            plan = replace(plan, feasible=False,
                           notes=(*plan.notes, f"unreachable by the arm: {why}"
                                  + (f" (and {tried} re-planned paths)" if tried else "")))
    return straight, plan
