"""The whole task, once: scene -> estimate -> plan -> servo -> :class:`RunResult`, with no
file I/O (:func:`run_pipeline`). The CLI, the sweep, the tests and the benchmarks all run it;
:mod:`vs_mujoco.outputs.run_folder` writes its result to files.

The stages themselves live in :mod:`vs_mujoco.pipeline.estimate` (re-exported here).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from vs_mujoco import __version__
from vs_mujoco.exceptions import (
    EstimationError,
    InvalidArgumentError,
    ProjectionError,
    TargetNotVisibleError,
)
from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec, pose_error
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.perception.extraction import Detection
from vs_mujoco.pipeline.estimate import EstimateReport, estimate_scene
from vs_mujoco.pipeline.strategies import Prepared, Strategy, StrategyTask, get_strategy
from vs_mujoco.planning.allowance import (
    ExecutionAllowance,
    image_effect_px,
    planned_margins_px,
    thin_margin_note,
)
from vs_mujoco.planning.plan import Plan
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo import signals
from vs_mujoco.servo.loop import LoopResult, servo_loop
from vs_mujoco.servo.records import Margins, PoseError, RunRecord, Status, Tracking
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.model import TESSELLATION_TOLERANCE_PX
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import Views, resolve_views

__all__ = ["LoopObserver", "RunResult", "initial_record", "loop_summary", "margin_note",
           "run_pipeline"]

#: frames of the moving average behind ``tracking.smoothed_path_length_m`` (0.5 s at 30 Hz)
SMOOTHING_FRAMES = 15


class LoopObserver(Protocol):
    """Watches the servo loop (the video and the progress bar of
    :mod:`vs_mujoco.outputs.run_folder`)."""

    def start(self, sim: Simulation, ref: Reference,
              planned_path: np.ndarray | None = None) -> None: ...

    def frame(self, k: int, image: np.ndarray, detections: list[Detection],
              row: dict) -> None: ...

    def progress(self, segment: int, num_seg: int) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class RunResult:
    """Everything a run produced, in memory (:func:`run_pipeline`); the writers of
    :mod:`vs_mujoco.outputs.run_folder` turn it into files.

    Attributes:
        record: the typed result.json record (status, margins, ...).
        estimate: the VVS estimate (None if estimation failed before it).
        straight, plan: the straight-path evaluation and the planned path (None for the
            ``ibvs`` strategy or if not reached).
        reference: what the loop tracked (None if the loop did not start).
        loop: the loop's result and per-frame record (None if the loop did not start).
    """

    record: RunRecord
    estimate: EstimateReport | None = None
    straight: Plan | None = None
    plan: Plan | None = None
    reference: Reference | None = None
    loop: LoopResult | None = None
    tracked_path: PolynomialPath | None = None

    @property
    def status(self) -> Status:
        return self.record.status


def run_pipeline(scene: Scene, *, strategy: str | Strategy = "planned", seed: int | None = None,
                 kin: Kinematics | None = None, views: Views | None = None,
                 sim: Simulation | None = None,
                 observer: LoopObserver | None = None) -> RunResult:
    """Run the scene's task: estimate the displacement, let the strategy say what to track
    (:mod:`vs_mujoco.pipeline.strategies`: ``"planned"``, ``"ibvs"``, ``"straight"``, a
    registered name, ``"package.module:Name"`` or a strategy object), and servo the simulated
    arm; no file is read or written.

    Every way the run can end gives a :class:`RunResult` with a status: the stages' own
    failures (``estimation_failed``, ``infeasible_plan``), the loop's statuses, SIGINT/SIGTERM
    (``interrupted``) and any unexpected exception (``error``, named in the message).

    Args:
        seed: the noise seed (default: the scene's); the loop's noise uses ``seed + 1``.
        kin, views: the robot model and the resolved views (built if not given).
        sim: a simulation of this scene to reuse (made and closed here if not given).
        observer: watches the loop (video, progress).

    Raises:
        InvalidArgumentError: an unknown strategy or a negative seed (checked first).
    """
    strategy = get_strategy(strategy)
    rec = initial_record(scene, strategy, seed)
    seed = rec.seed
    t_wall = time.perf_counter()
    kin = kin or Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = views or resolve_views(scene, kin)
    parts: dict = {"record": rec}  # filled in as the stages go, so a fault keeps what ran
    own_sim = sim is None
    try:
        if sim is None:
            sim = Simulation(scene)
        _stages(scene, kin, views, sim, strategy, int(seed), observer, parts)
    except signals.Interrupted as e:
        rec = parts["record"]
        parts["record"] = rec.replace(status=Status.INTERRUPTED,
                                      message=f"{e} during {rec.stage}")
    except Exception as e:  # never a run without a status
        rec = parts["record"]
        parts["record"] = rec.replace(status=Status.ERROR,
                                      message=f"{type(e).__name__} during {rec.stage}: {e}")
    finally:
        if own_sim and sim is not None:
            sim.close()
    rec = parts.pop("record")
    if parts.get("loop") is not None:
        rec = rec.replace(**loop_summary(scene, views, parts["loop"]),
                          tracking=tracking_metrics(views, parts["loop"],
                                                    parts.get("tracked_path")))
    rec = rec.replace(wall_time_s=time.perf_counter() - t_wall)
    return RunResult(rec, **parts)


def initial_record(scene: Scene, strategy: str | Strategy = "planned",
                   seed: int | None = None) -> RunRecord:
    """The record a run of ``scene`` starts from: what runs (scene, version, seed: the
    scene's by default, strategy), status ``error`` until the run ends.

    Raises:
        InvalidArgumentError: an unknown strategy or a negative seed.
    """
    strategy = get_strategy(strategy)
    seed = scene.camera.seed if seed is None else seed
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidArgumentError(f"seed must be an integer >= 0, got {seed!r}")
    return RunRecord(scene.name, str(scene.path), scene.sha256, __version__, int(seed),
                     strategy.name, Status.ERROR)


def _stages(scene: Scene, kin: Kinematics, views: Views, sim: Simulation, strategy: Strategy,
            seed: int, observer: LoopObserver | None, parts: dict) -> None:
    """estimate -> plan -> servo; each stage's output goes into ``parts`` as soon as it
    exists, and ``parts["record"]`` says how far the run got."""
    def update(**kw: object) -> None:
        parts["record"] = parts["record"].replace(**kw)

    # the controller's belief: its hand-eye pose (camera.hand_eye_error), and so its
    # Jacobians, IK and initial camera pose; the views stay the truth (for evaluation)
    kin, views_ctrl = believed_kinematics(scene, kin, views)
    update(stage="estimation")
    try:
        rep = estimate_scene(scene, sim, views, seed=seed, arm=(kin, views_ctrl))
    except (EstimationError, TargetNotVisibleError) as e:
        return update(status=Status.ESTIMATION_FAILED, message=str(e))
    parts["estimate"] = rep
    update(estimate=rep.summary())
    if strategy.stage:
        update(stage=strategy.stage)
    prep = strategy.prepare(StrategyTask(scene, kin, views_ctrl, views, rep))
    for key in ("plan", "straight", "tracked_path"):
        if getattr(prep, key) is not None:
            parts[key] = getattr(prep, key)
    if prep.plan is not None:
        update(plan=prep.plan.summary())
    note, allowance = margin_note(scene, rep, prep) if prep.reference is not None else (None,
                                                                                          None)
    if note is not None and parts["record"].plan is not None:
        summary = parts["record"].plan
        update(plan=replace(summary, notes=(*summary.notes, note)))
        if scene.planner.require_margin:
            return update(status=Status.INFEASIBLE_PLAN,
                          message=f"{note} (planner.require_margin = true refuses it)")
    if prep.reference is None:
        return update(status=prep.status, message=prep.message)
    ref = prep.reference
    if allowance is not None and ref.t is not None and scene.controller.tracking == "trajectory":
        # the tracker slows the reference where the measured margin falls short of this
        ref = replace(ref, margins_px=planned_margins_px(
            ref.projections, [t.kind for t in rep.model], scene.camera.intrinsics_estimate),
            margin_allowance_px=allowance.total_px)
    parts["reference"] = ref
    update(stage="servoing")
    sim.reset(views.q_initial)
    rng = np.random.default_rng(seed + 1)
    if observer is not None:
        tracked_path = parts.get("tracked_path")
        planned = (None if tracked_path is None else
                   tracked_path.positions_in(views.T_world_initial))
        observer.start(sim, ref, planned_path=planned)
    try:
        res = servo_loop(sim, scene, kin, ref, ref.layout or rep.layout, rng,
                         on_frame=observer.frame if observer is not None else None,
                         progress=observer.progress if observer is not None else None)
    finally:
        if observer is not None:
            observer.close()
    parts["loop"] = res
    update(status=Status(res.status), message=res.message,
           warnings=(*parts["record"].warnings, *res.warnings))
    if res.largest_sphere_px > sim.sphere_radius_limit_px:
        q = sim.model.vis.quality
        update(warnings=(*parts["record"].warnings,
                         f"a sphere's image reached {res.largest_sphere_px:.0f} px, beyond the "
                         f"{sim.sphere_radius_limit_px:.0f} px its tessellation "
                         f"({q.numslices} x {q.numstacks}, chosen from the task's ends) keeps "
                         f"within {TESSELLATION_TOLERANCE_PX} px of the true outline"))


def margin_note(scene: Scene, rep: EstimateReport, prep: Prepared
                ) -> tuple[str | None, ExecutionAllowance | None]:
    """The execution allowance of the tracked plan (the planned or the straight path;
    :mod:`vs_mujoco.planning.allowance`: the estimate's uncertainty at
    ``planner.margin_sigmas`` plus ``planner.tracking_allowance`` of the image diagonal) and
    its ``thin_margin``
    note where the plan's thinnest image margin is below it (None where it holds); (None,
    None) where nothing planned is tracked."""
    tracked = next((p for p in (prep.plan, prep.straight)
                    if p is not None and p.path is prep.tracked_path), None)
    if tracked is None:
        return None, None
    cfg, intr = scene.planner, scene.camera.intrinsics_estimate
    est = None
    if rep.uncertainty is not None:
        try:
            est = image_effect_px(tracked.path, rep.model, rep.layout, intr,
                                  rep.uncertainty.covariance, cfg.margin_sigmas)
        except ProjectionError:
            est = None
    allowance = ExecutionAllowance(
        est, cfg.tracking_allowance * float(np.hypot(intr.width, intr.height)), cfg.margin_sigmas)
    return thin_margin_note(tracked, cfg, allowance), allowance


def believed_kinematics(scene: Scene, kin: Kinematics, views: Views
                        ) -> tuple[Kinematics, Views]:
    """The kinematics the controller believes (its hand-eye pose,
    :attr:`~vs_mujoco.scene.settings.CameraConfig.T_hand_camera_believed`) and the views as it
    believes them (the camera poses from the same joints through that hand-eye pose); ``kin``
    and ``views`` themselves when the hand-eye pose is known exactly."""
    if scene.camera.T_hand_camera_estimate is None:
        return kin, views
    kb = Kinematics(scene.camera.T_hand_camera_believed, scene.robot)
    return kb, Views(views.q_initial, views.q_desired, kb.camera_pose(views.q_initial),
                     kb.camera_pose(views.q_desired))


def loop_summary(scene: Scene, views: Views, res: LoopResult) -> dict:
    """The result.json fields of a loop (:data:`~vs_mujoco.servo.records.LOOP_FIELDS`): timing,
    final error and the frame it was measured at, the true final pose error, and the smallest
    margins over every executed frame (true target depths and obstacle distances from the
    logged true poses: evaluation only)."""
    r = res.record
    T = r["T_world_camera"]
    n = len(r["t"])
    dt, dr = pose_error(T[-1], views.T_world_desired) if n else (float("nan"),) * 2
    depth = [min((Tc[:3, :3] @ g.center + Tc[:3, 3])[2] - g.radius for g in scene.targets)
             for Tc in map(invert_transform, T)]
    obst = [float(np.min(np.linalg.norm(T[:, :3, 3] - o.center, axis=1)))
            for o in scene.obstacles] if n else []
    err = np.asarray(r["error_px"], dtype=float)
    fin = np.flatnonzero(np.isfinite(err))
    return {
        "frames": n, "simulated_time_s": float(r["t"][-1]) if n else 0.0,
        "loop_wall_time_s": res.wall_time_s,
        "executed_path_length_m": _polyline_length(T[:, :3, 3]) if n else 0.0,
        "loop_rate_hz": n / res.wall_time_s if res.wall_time_s > 0 else None,
        "stage_ms_per_frame": {k: 1000 * v / max(n, 1) for k, v in res.stage_time_s.items()},
        "final_error_px": float(err[fin[-1]]) if fin.size else None,
        "final_error_frame": int(fin[-1]) if fin.size else None,
        "final_pose_error": PoseError(dt, dr) if n else None,
        "min_margins": Margins(_nanmin(r["fov_margin_px"]), _nanmin(r["occlusion_gap_px"]),
                               float(np.min(depth)) if depth else None,
                               min(obst) if obst else None, _nanmin(r["joint_limit_margin"]),
                               _nanmin(r["jacobian_smin"])),
        "converged": res.status == Status.CONVERGED, "end_frame": res.frame,
        "braking_frames": int(np.sum(r["braking"])) if n else 0,
        "last_command_rad_s": tuple(float(x) for x in r["qdot_cmd"][-1]) if n else None,
        "renderer": dict(res.renderer) or None,
    }


def tracking_metrics(views: Views, res: LoopResult, path: PolynomialPath | None,
                     n: int = 2001) -> Tracking:
    """How the executed camera path (true poses) followed the tracked one: the distance of
    each frame's camera to the nearest of ``n`` samples of the path (placed from the true
    initial camera pose) and the rotation to that sample's; the raw executed length and its
    length after a ``SMOOTHING_FRAMES`` moving average; the time to converge."""
    r = res.record
    T = r["T_world_camera"]
    conv = Tracking(float(r["t"][res.frame]) if res.status == Status.CONVERGED else None)
    if not len(T):
        return conv
    p = T[:, :3, 3]
    k = min(SMOOTHING_FRAMES, len(p))
    # centred moving average, the ends padded with the first and last positions
    pp = np.pad(p, ((k // 2, k - 1 - k // 2), (0, 0)), mode="edge")
    ps = np.array([np.convolve(pp[:, j], np.ones(k) / k, mode="valid") for j in range(3)]).T
    lengths = replace(conv, executed_path_length_m=_polyline_length(p),
                      smoothed_path_length_m=_polyline_length(ps), smoothing_frames=k)
    if path is None:
        return lengths
    ws = np.linspace(0.0, 1.0, n)
    P = views.T_world_initial @ path.poses(ws)
    d = np.linalg.norm(p[:, None, :] - P[None, :, :3, 3], axis=-1)
    j = np.argmin(d, axis=1)
    dev = d[np.arange(len(p)), j]
    rot = [np.linalg.norm(matrix_to_rotvec(P[jj][:3, :3].T @ Tk[:3, :3]))
           for jj, Tk in zip(j, T, strict=True)]
    # the path ends at the *estimated* desired pose: the last stretch, to the true one, is off
    # it by up to the estimate's error
    end_error = float(np.linalg.norm(views.T_world_desired[:3, 3] - P[-1][:3, 3]))
    return replace(lengths, max_deviation_m=float(dev.max()),
                   rms_deviation_m=float(np.sqrt(np.mean(dev**2))),
                   max_deviation_rad=float(np.max(rot)), estimate_end_error_m=end_error,
                   path_length_m=path.length())


def _polyline_length(p: np.ndarray) -> float:
    """Length [m] of the polyline through the points p (N, 3)."""
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def _nanmin(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=float)
    return float(np.nanmin(a)) if a.size and np.any(np.isfinite(a)) else None
