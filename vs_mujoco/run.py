"""A whole scenario: scene -> render -> features -> VVS estimate -> plan -> IBVS on the arm.

:func:`run_scene` writes, into its output folder, ``result.json``, ``trajectory.npz``,
``plan.json`` (planned runs), ``estimate.json``, ``video.mp4`` and ``figures/*.png`` (schemas in
the README). A run that fails part-way still writes what it has.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__, signals
from .config import Scene
from .exceptions import (
    EstimationError,
    InvalidArgumentError,
    PlanInfeasibleError,
    TargetNotVisibleError,
)
from .frames import invert_transform, pose_error
from .jsonio import write_json
from .loop import (
    CONVERGED,
    ERROR,
    INTERRUPTED,
    STATUS_CODES,
    LoopResult,
    make_reference,
    servo_loop,
)
from .pipeline import estimate_scene, plan_scene, planning_problem
from .robot import Kinematics
from .simulation import Simulation
from .targets import project_targets
from .views import Views

#: the external view in the video is re-rendered every this many camera frames (it costs as
#: much as the camera image; the arm moves little in one frame).
EXTERNAL_EVERY = 2
INFEASIBLE_PLAN = "infeasible_plan"
ESTIMATION_FAILED = "estimation_failed"


@dataclass
class RunOutcome:
    """What :func:`run_scene` returns: the result.json record and the loop result (if any)."""

    result: dict
    loop: LoopResult | None

    @property
    def status(self) -> str:
        return self.result["status"]


def _nanmin(a) -> float | None:
    a = np.asarray(a, dtype=float)
    return float(np.nanmin(a)) if a.size and np.any(np.isfinite(a)) else None


def run_scene(scene: Scene, kin: Kinematics, views: Views, out: Path, *, no_plan: bool = False,
              seed: int | None = None, video: bool = True, progress: bool = True) -> RunOutcome:
    """Run the scenario and write its outputs into ``out`` (an existing, empty folder).

    Every way the run can end leaves ``result.json`` with a status and a message, and, once
    the loop has started, ``trajectory.npz`` up to the last frame: a stage's own failure
    (``estimation_failed``, ``infeasible_plan``), a loop fault, SIGINT/SIGTERM
    (``interrupted``; see :mod:`vs_mujoco.signals`) or an unexpected exception (``error``,
    the message names it). Figures are drawn last; one that fails is listed in ``warnings``.
    """
    t_wall = time.perf_counter()
    seed = scene.camera.seed if seed is None else seed
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidArgumentError(f"seed must be an integer >= 0, got {seed!r}")
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    result = {"scene": scene.name, "scene_file": str(scene.path), "scene_sha256": scene.sha256,
              "version": __version__, "seed": seed, "no_plan": no_plan, "status": None,
              "message": "", "stage": None, "estimate": None, "plan": None, "warnings": []}
    ctx: dict = {"loop": None}
    try:
        with Simulation(scene) as sim:
            _run_stages(scene, kin, views, sim, out, no_plan, seed, video, progress,
                        result, ctx)
    except signals.Interrupted as e:
        result.update(status=INTERRUPTED, message=f"{e} during {result['stage']}")
    except Exception as e:  # never a status-less result.json
        result.update(status=ERROR, message=f"{type(e).__name__} during {result['stage']}: {e}")
    finally:
        with signals.deferred():
            _finish(scene, views, ctx, result, out, t_wall)
    return RunOutcome(result, ctx["loop"])


def _run_stages(scene, kin, views, sim, out, no_plan, seed, video, progress, result,
                ctx) -> None:
    """estimate -> plan -> servo, filling ``result`` (and ``ctx["loop"]``) as it goes."""
    intr_est = scene.camera.intrinsics_estimate
    result["stage"] = "estimation"
    try:
        rep = estimate_scene(scene, sim, views, seed=seed)
    except (EstimationError, TargetNotVisibleError) as e:
        result.update(status=ESTIMATION_FAILED, message=str(e))
        return
    result["estimate"] = {k: v for k, v in rep.to_dict().items() if k != "starts"}
    write_json(out / "estimate.json", {"scene": scene.name, **rep.to_dict()})
    ctx["figures"] = [("estimate", lambda: _estimate_figures(scene, rep, intr_est, out))]
    rng = np.random.default_rng(seed + 1)
    if no_plan:
        ref = make_reference(np.array([np.eye(4), rep.estimate.T]), np.array([0.0, 1.0]),
                             rep.model, rep.layout, rep.s_desired)
    else:
        result["stage"] = "planning"
        try:
            straight, plan = plan_scene(scene, rep.model, views, rep.estimate.T, kin)
        except PlanInfeasibleError as e:
            result.update(status=INFEASIBLE_PLAN, message=str(e))
            return
        result["plan"] = _plan_summary(plan)
        write_json(out / "plan.json", {"scene": scene.name, **plan.to_dict(intr_est),
                                       "straight": {"g_star": straight.g_star,
                                                    "feasible": straight.feasible}})
        ctx["figures"].append(("plan", lambda: _plan_figures(scene, rep, views, straight,
                                                             plan, intr_est, out)))
        if not plan.feasible:
            result.update(status=INFEASIBLE_PLAN, message=plan.infeasibility())
            return
        ref = make_reference(plan.poses, plan.w, rep.model, rep.layout, rep.s_desired)
    result["stage"] = "servoing"
    sim.reset(views.q_initial)
    ctx["loop"] = _servo(sim, scene, kin, ref, rep, rng, out, video, progress)
    result.update(status=ctx["loop"].status, message=ctx["loop"].message)
    ctx["figures"].append(("servo", lambda: _servo_figures(scene, ctx["loop"],
                                                           out / "figures")))


def _estimate_figures(scene, rep, intr_est, out) -> None:
    from .figures import estimate_figures

    estimate_figures(scene.name, rep, intr_est, out / "figures")


def _plan_figures(scene, rep, views, straight, plan, intr_est, out) -> None:
    from .figures import plan_figures

    plan_figures(scene.name, rep.model, planning_problem(scene, rep.model, views).obstacles,
                 straight, plan, intr_est, out / "figures")


def _finish(scene, views, ctx, result, out, t_wall) -> None:
    """Write trajectory.npz and result.json (first), then the figures (last, guarded; a
    signal while they are drawn skips the rest)."""
    loop_res = ctx["loop"]
    if loop_res is not None:
        try:
            _write_run(scene, views, loop_res, result, out)
        except Exception as e:
            result["warnings"].append(f"trajectory.npz: {type(e).__name__}: {e}")
    result["wall_time_s"] = time.perf_counter() - t_wall
    write_json(out / "result.json", result)
    for name, draw in ctx.get("figures", []):
        if signals.poll() is not None:
            result["warnings"].append(f"{name} figures skipped: interrupted")
            continue
        try:
            draw()
        except Exception as e:
            result["warnings"].append(f"{name} figures: {type(e).__name__}: {e}")
    if result["warnings"]:
        write_json(out / "result.json", result)


def _servo(sim, scene, kin, ref, rep, rng, out, video, progress) -> LoopResult:
    intr_est = scene.camera.intrinsics_estimate
    colors = [t.color for t in scene.targets]
    tracks = [np.array([[p[i].ellipse.to_pixels(intr_est).xc, p[i].ellipse.to_pixels(
        intr_est).yc] for p in ref.projections]) for i in range(len(scene.targets))]
    writer = None
    if video:
        from .video import RunVideo, external_size

        writer = RunVideo(out / "video.mp4", scene.controller.camera_rate_hz)
        ext_size = external_size(writer.height)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=ref.num_seg, desc=f"{scene.name} servo (segments)", unit="seg",
                   leave=False)

    ext = {}

    def on_frame(k, img, dets, row):
        if writer is not None:
            if k % EXTERNAL_EVERY == 0 or "img" not in ext:
                ext["img"] = sim.render_external(ext_size)
            desired = [p.ellipse.to_pixels(intr_est) for p in ref.projections[row["segment"]]]
            writer.add(img, ext["img"], [d.ellipse_px for d in dets], desired,
                       tracks, colors, f"frame {k}  t = {row['t']:.2f} s  segment "
                       f"{row['segment']}/{ref.num_seg}  max error {row['error_px']:.1f} px")

    def on_progress(seg, n):
        if bar is not None and seg != bar.n:
            bar.update(seg - bar.n)

    try:
        return servo_loop(sim, scene, kin, ref, rep.layout, rng, on_frame=on_frame,
                          progress=on_progress)
    finally:
        if writer is not None:
            writer.close()
        if bar is not None:
            bar.close()


def _plan_summary(plan) -> dict:
    return {"b": plan.path.b, "d": plan.path.d, "g_star": plan.g_star, "feasible": plan.feasible,
            "path_length_m": plan.length_m, "num_seg": plan.num_seg,
            "planning_time_s": plan.planning_time_s,
            "binding": [c.name for c in plan.binding], "notes": plan.notes}


def _write_run(scene: Scene, views: Views, res: LoopResult, result: dict, out: Path) -> None:
    r = res.record
    names = [t.name for t in scene.targets]
    from .targets import default_layout

    layout = default_layout(scene.targets)
    np.savez_compressed(out / "trajectory.npz", **r, feature_names=np.array(layout.names),
                        target_names=np.array(names), status_codes=np.array(STATUS_CODES))
    T_last = r["T_world_camera"][-1]
    dt, dr = pose_error(T_last, views.T_world_desired)
    # true target depths and obstacle distances over the executed frames (evaluation only)
    depth = []
    for T in r["T_world_camera"]:
        T_cw = invert_transform(T)
        depth.append(min((T_cw[:3, :3] @ g.center + T_cw[:3, 3])[2] - g.radius
                         for g in scene.targets))
    obst = [float(np.min(np.linalg.norm(r["T_world_camera"][:, :3, 3] - o.center, axis=1)))
            for o in scene.obstacles]
    sim_t = float(r["t"][-1]) if len(r["t"]) else 0.0
    result.update({
        "frames": res.frames, "simulated_time_s": sim_t, "loop_wall_time_s": res.wall_time_s,
        "executed_path_length_m": float(np.sum(np.linalg.norm(
            np.diff(r["T_world_camera"][:, :3, 3], axis=0), axis=1))),
        "loop_rate_hz": res.frames / res.wall_time_s if res.wall_time_s > 0 else None,
        "stage_ms_per_frame": {k: 1000 * v / max(res.frames, 1)
                               for k, v in res.stage_time_s.items()},
        "final_error_px": _last_finite(r["error_px"]),
        "final_error_frame": _last_finite_index(r["error_px"]),
        "final_pose_error": {"translation_m": dt, "rotation_rad": dr},
        "min_margins": {"fov_px": _nanmin(r["fov_margin_px"]),
                        "occlusion_gap_px": _nanmin(r["occlusion_gap_px"]),
                        "target_depth_m": float(np.min(depth)) if depth else None,
                        "obstacle_distance_m": min(obst) if obst else None,
                        "joint_limit_rad": _nanmin(r["joint_limit_margin"])},
        "converged": res.status == CONVERGED, "end_frame": res.frame,
        "braking_frames": int(np.sum(r["braking"])),
        "last_command_rad_s": r["qdot_cmd"][-1] if len(r["qdot_cmd"]) else None,
    })


def _last_finite_index(a) -> int | None:
    idx = np.flatnonzero(np.isfinite(np.asarray(a, dtype=float)))
    return int(idx[-1]) if idx.size else None


def _last_finite(a) -> float | None:
    a = np.asarray(a, dtype=float)
    f = a[np.isfinite(a)]
    return float(f[-1]) if f.size else None


def _servo_figures(scene, res: LoopResult, fig: Path) -> None:
    from .exceptions import ProjectionError
    from .figures import image_tracks_figure, pose_curves_figure

    r = res.record
    if not len(r["t"]):
        return
    T0 = invert_transform(r["T_world_camera"][0])
    poses = np.array([T0 @ T for T in r["T_world_camera"]])
    pose_curves_figure(np.arange(len(poses)), poses, "camera frame (iteration)",
                       f"{scene.name}: servoed camera pose in F0 (true, {res.status})",
                       fig / "servo_pose.png")
    intr = scene.camera.intrinsics
    ells = []
    for T in r["T_world_camera"]:
        try:
            ells.append([p.ellipse.to_pixels(intr) for p in project_targets(scene.targets, T)])
        except ProjectionError:
            continue
    image_tracks_figure({f"servoed ({res.status})": ells}, intr, scene.targets,
                        f"{scene.name}: image trajectories during servoing (true pose)",
                        fig / "servo_image.png", every=max(1, len(ells) // 10))
