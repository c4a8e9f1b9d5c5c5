"""The subcommands of ``vs-mujoco``: one function per command, each taking the parsed
arguments and returning the exit status (:mod:`vs_mujoco.cli.main` parses and dispatches)."""


from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vs_mujoco.exceptions import StorageError
from vs_mujoco.outputs.console import print_estimate, print_plan, print_result
from vs_mujoco.outputs.jsonio import write_json

if TYPE_CHECKING:
    from vs_mujoco.geometry.camera import Intrinsics
    from vs_mujoco.geometry.primitives import Target
    from vs_mujoco.geometry.projection import Ellipse, Projection
    from vs_mujoco.outputs.outdir import OutputFolder
    from vs_mujoco.pipeline.estimate import EstimateReport
    from vs_mujoco.pipeline.run import RunResult
    from vs_mujoco.scene.settings import Scene
    from vs_mujoco.servo.records import RunRecord
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.simulation import Simulation
    from vs_mujoco.sim.views import Views

__all__ = ["EXIT_STORAGE", "cmd_compare", "cmd_estimate", "cmd_features", "cmd_model",
           "cmd_plan", "cmd_render", "cmd_report", "cmd_run", "cmd_sweep"]

#: the exit status of a command stopped by a storage fault (disk full, I/O error)
EXIT_STORAGE = 3


def _load(args: argparse.Namespace) -> Scene:
    """The validated scene, and the output folder checked before any work is done."""
    from vs_mujoco.outputs.outdir import check_output_path
    from vs_mujoco.scene.loader import load_scene

    scene = load_scene(args.scene)
    check_output_path(args.out, scene.path)
    if getattr(args, "require_margin", False):
        scene = dataclasses.replace(scene, planner=dataclasses.replace(scene.planner,
                                                                      require_margin=True))
    return scene


def _views(scene: Scene) -> tuple[Kinematics, Views]:
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views

    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    return kin, resolve_views(scene, kin)


def _setup(args: argparse.Namespace) -> tuple[Scene, Kinematics, Views]:
    scene = _load(args)
    return (scene, *_views(scene))


def _output(args: argparse.Namespace, scene: Scene, keep_on_error: bool = False
            ) -> OutputFolder:
    """The command's output folder (:class:`~vs_mujoco.outputs.outdir.OutputFolder`)."""
    from vs_mujoco.outputs.outdir import OutputFolder

    return OutputFolder(args.out, args.command, scene.path, keep_on_error=keep_on_error)


def cmd_render(args: argparse.Namespace) -> int:
    """Render the initial and desired camera images and an external view."""
    import imageio.v3 as iio

    from vs_mujoco.sim.simulation import Simulation

    scene, kin, views = _setup(args)
    with _output(args, scene) as out:
        with Simulation(scene) as sim:
            record = {"scene": scene.name, "resolution": [scene.camera.intrinsics.width,
                                                          scene.camera.intrinsics.height],
                      "K_true": scene.camera.intrinsics.matrix,
                      "K_estimate": scene.camera.intrinsics_estimate.matrix}
            for which, q in (("initial", views.q_initial), ("desired", views.q_desired)):
                sim.set_q(q)
                iio.imwrite(out.tmp / f"{which}.png", sim.render_camera())
                record[which] = {"q": q, "T_world_camera": sim.camera_pose()}
            sim.set_q(views.q_initial)
            iio.imwrite(out.tmp / "external.png", sim.render_external())
        record["T_initial_desired"] = views.T_initial_desired
        write_json(out.tmp / "views.json", record)
    print(f"wrote {out.out}/initial.png, desired.png, external.png, views.json")
    return 0


def cmd_features(args: argparse.Namespace) -> int:
    """Extract features in the initial and desired views and compare with the analytic ones."""
    import imageio.v3 as iio

    from vs_mujoco.geometry.features import feature_kind, feature_values
    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.outputs.drawing import draw_ellipse, draw_extremes, put_text
    from vs_mujoco.perception.extraction import detect_targets
    from vs_mujoco.perception.sensor import image_point_map
    from vs_mujoco.sim.simulation import Simulation

    scene, kin, views = _setup(args)
    intr, intr_est = scene.camera.intrinsics, scene.camera.intrinsics_estimate
    views_out: dict[str, dict] = {}
    record: dict[str, object] = {"scene": scene.name, "views": views_out}
    # the ellipses are in undistorted pixels: drawn through the lens (the estimated one for the
    # fitted ellipses, the true one for the analytic)
    pm, pm_true = image_point_map(scene.camera), image_point_map(scene.camera, true=True)
    with _output(args, scene) as out:
        with Simulation(scene) as sim:
            for which, q in (("initial", views.q_initial), ("desired", views.q_desired)):
                sim.set_q(q)
                img = sim.render_camera()
                dets = detect_targets(img, scene.targets, options=sim.extraction_options)
                projs = project_targets(scene.targets, sim.camera_pose())
                vis = img.copy()
                rows = []
                print(f"\n{which} view ({scene.name}): extracted vs analytic (true K), px")
                for t, d, p in zip(scene.targets, dets, projs, strict=True):
                    kind = feature_kind(t.kind, getattr(scene.features, t.kind))
                    e_true = p.ellipse.to_pixels(intr)
                    true_px = _features_px(feature_values(p, kind), kind, intr)
                    entry = {**d.to_dict(), "features_true_px": true_px}
                    draw_ellipse(vis, e_true, (255, 255, 255), point_map=pm_true)
                    if d.ellipse_px is not None:
                        meas_px = _features_px(feature_values(
                            _proj_of(d.ellipse_px.to_normalised(intr)), kind), kind, intr)
                        entry["features_px"] = meas_px
                        entry["error_px"] = np.subtract(meas_px, true_px)
                        draw_ellipse(vis, d.ellipse_px, (0, 0, 0), point_map=pm)
                        draw_extremes(vis, d.ellipse_px, (0, 0, 0), pm)
                        print(f"  {t.name:10s} {d.status:14s} " + " ".join(
                            f"{v:9.4g}/{w:9.4g}" for v, w in zip(meas_px, true_px,
                                                                 strict=True)))
                    else:
                        print(f"  {t.name:10s} {d.status}")
                    rows.append(entry)
                put_text(vis, f"{which}: black = fitted, white = analytic (true K)", (10, 20))
                iio.imwrite(out.tmp / f"{which}_features.png", vis)
                views_out[which] = {"targets": rows, "T_world_camera": sim.camera_pose()}
        record["K_estimate"] = intr_est.matrix
        write_json(out.tmp / "features.json", record)
    print(f"\nwrote {out.out}/features.json, initial_features.png, desired_features.png")
    return 0


def _proj_of(ellipse: Ellipse) -> Projection:
    from vs_mujoco.geometry.projection import Projection

    return Projection(np.full(6, np.nan), ellipse, np.full(3, np.nan), float("nan"))


def _features_px(s: np.ndarray, kind: str, intr: Intrinsics) -> np.ndarray:
    from vs_mujoco.geometry.features import FeatureLayout

    return FeatureLayout.build(["t"], [kind]).to_pixels(s, intr)


def cmd_model(args: argparse.Namespace) -> int:
    """Write the compiled MJCF of a scene."""
    from vs_mujoco.sim.model import model_xml

    scene = _load(args)
    with _output(args, scene) as out:
        (out.tmp / "scene.xml").write_text(model_xml(scene))
    print(f"wrote {out.out}/scene.xml")
    return 0


def cmd_estimate(args: argparse.Namespace) -> int:
    """Estimate the displacement between the views by VVS; compare with the truth."""
    from vs_mujoco.outputs.figures import estimate_figures
    from vs_mujoco.outputs.run_folder import write_estimate
    from vs_mujoco.pipeline.estimate import estimate_scene
    from vs_mujoco.pipeline.run import believed_kinematics
    from vs_mujoco.sim.simulation import Simulation

    scene, kin, views = _setup(args)
    with _output(args, scene) as out:
        with Simulation(scene) as sim:
            rep = estimate_scene(scene, sim, views, noise_px=args.noise, seed=args.seed,
                                 intrinsics="true" if args.true_intrinsics else "estimate",
                                 arm=believed_kinematics(scene, kin, views))
        write_estimate(out.tmp / "estimate.json", scene, rep)
        rec = {"scene": scene.name, **rep.to_dict()}
        intr = (scene.camera.intrinsics if args.true_intrinsics
                else scene.camera.intrinsics_estimate)
        estimate_figures(scene.name, rep, intr, out.tmp / "figures")
    print_estimate(scene.name, rec)
    print(f"wrote {out.out}/estimate.json and figures/vvs_pose.png, vvs_path_3d.png, "
          "vvs_image.png")
    return 0 if rec["converged"] else 1


def _estimate_or_truth(args: argparse.Namespace, scene: Scene, sim: Simulation, views: Views,
                       arm: tuple[Kinematics, Views]
                       ) -> tuple[np.ndarray, tuple[Target, ...], EstimateReport | None]:
    """(T_end, model, estimate report or None): the VVS estimate (ambiguities resolved
    towards what the believed ``arm``, (kinematics, views), can take), or the true
    displacement."""
    from vs_mujoco.geometry.targets import targets_in_frame
    from vs_mujoco.pipeline.estimate import estimate_scene

    if getattr(args, "true_displacement", False):
        return views.T_initial_desired, targets_in_frame(scene.targets,
                                                         views.T_world_initial), None
    rep = estimate_scene(scene, sim, views, seed=getattr(args, "seed", None), arm=arm)
    return rep.estimate.T, rep.model, rep


def cmd_plan(args: argparse.Namespace) -> int:
    """Estimate the displacement, plan the path, report the constraints, draw Figs. 5/8."""
    from vs_mujoco.outputs.figures import plan_figures
    from vs_mujoco.outputs.run_folder import write_plan
    from vs_mujoco.pipeline.run import believed_kinematics
    from vs_mujoco.planning.scene_planner import plan_scene, planning_problem
    from vs_mujoco.sim.simulation import Simulation

    scene, kin, views = _setup(args)
    with _output(args, scene) as out:
        kin_b, views_b = believed_kinematics(scene, kin, views)
        with Simulation(scene) as sim:
            T_end, model, rep = _estimate_or_truth(args, scene, sim, views, (kin_b, views_b))
        straight, plan = plan_scene(scene, model, views_b, T_end, kin_b)
        intr = scene.camera.intrinsics_estimate
        write_plan(out.tmp / "plan.json", scene, plan, straight, intr,
                   displacement_from="truth" if rep is None else "estimate")
        prob = planning_problem(scene, model, views)
        plan_figures(scene.name, model, prob.obstacles, straight, plan, intr,
                     out.tmp / "figures")
    print_plan(scene.name, straight, plan)
    print(f"wrote {out.out}/plan.json and figures/plan_path_3d.png, plan_image.png, "
          "plan_pose.png")
    return 0 if plan.feasible else 1


def cmd_run(args: argparse.Namespace) -> int:
    """The whole pipeline on a scene: estimate, plan, servo; result files, video, figures."""
    from vs_mujoco.outputs.run_folder import run_scene

    scene, kin, views = _setup(args)
    rerun_path = None
    if args.rerun is not None:
        from vs_mujoco.outputs.rerun_recording import check_rerun_path

        rerun_path = check_rerun_path(args.rerun)  # before the run, not after it
    # a run that fails part-way keeps what it wrote
    with _output(args, scene, keep_on_error=True) as out:
        try:
            result = run_scene(scene, kin, views, out.tmp, strategy=args.strategy,
                               seed=args.seed, video=not args.no_video,
                               progress=_progress(args))
        except StorageError as e:  # result.json itself could not be written
            print(f"error: {out.out}: {e}", file=sys.stderr)
            return EXIT_STORAGE
        if rerun_path is not None and result.loop is not None and result.loop.frames:
            result = _write_rerun(result, out.tmp, rerun_path, scene, views)
        result = _report_run(result, out.tmp)
    print_result(result.record, out.out)
    return _run_exit_code(result.record, out.out)


def _write_rerun(result: RunResult, folder: Path, rerun_path: Path, scene: Scene,
                 views: Views) -> RunResult:
    """The run's rerun recording; a failure is a warning of the run's record."""
    from vs_mujoco.outputs.rerun_recording import write_rerun
    from vs_mujoco.outputs.run_folder import write_extra

    n = len(result.record.warnings)
    result = write_extra(result, folder, str(rerun_path),
                         lambda: write_rerun(rerun_path, scene, views, result))
    if len(result.record.warnings) == n and rerun_path.is_file():
        print(f"  wrote {rerun_path} (open it with: rerun {rerun_path})")
    return result


def _report_run(result: RunResult, folder: Path) -> RunResult:
    """The run folder's index.html; a failure is a warning of the run's record."""
    from vs_mujoco.outputs.html import write_report
    from vs_mujoco.outputs.run_folder import write_extra

    return write_extra(result, folder, "index.html", lambda: write_report(folder))


def _run_exit_code(record: RunRecord, out: Path) -> int:
    """:func:`_exit_code` of a run; :data:`EXIT_STORAGE` (and the one-line message) when its
    outputs met a storage fault (status ``error``, stage ``output``)."""
    if record.status == "error" and record.stage == "output":
        print(f"error: {out}: {record.message}", file=sys.stderr)
        return EXIT_STORAGE
    return _exit_code(record.success)


def _progress(args: argparse.Namespace) -> bool:
    """Progress shown unless --quiet: a bar on a terminal, plain periodic lines in a log
    (:func:`vs_mujoco.outputs.progress.progress_bar`)."""
    return not args.quiet


def _exit_code(success: bool) -> int:
    """0 success, 1 a run that ended without success, 128 + N after signal N."""
    from vs_mujoco.servo.signals import received

    sig = received()
    return 128 + sig if sig is not None else (0 if success else 1)


def cmd_compare(args: argparse.Namespace) -> int:
    """Planned run and the classical IBVS baseline on the same scene and seed."""
    from vs_mujoco.studies.compare import compare_runs

    scene, kin, views = _setup(args)
    with _output(args, scene, keep_on_error=True) as out:
        rows = compare_runs(scene, kin, views, out.tmp, seed=args.seed,
                            video=not args.no_video, progress=_progress(args), runs=args.runs)
        _report(out.tmp)
    from vs_mujoco.studies.compare import format_table

    print(format_table(rows))
    print(f"wrote {out.out}/compare.json, compare.png, paths_3d.png, index.html, planned/, "
          "baseline/, straight/")
    return _exit_code(rows[0]["status"] == "converged")


def cmd_report(args: argparse.Namespace) -> int:
    """index.html of an output folder (vs_mujoco.outputs.html)."""
    from vs_mujoco.outputs.html import write_report

    print(f"wrote {write_report(Path(args.folder))}")
    return 0


def _report(folder: Path) -> None:
    """The folder's index.html at the end of a command; a failure is only reported."""
    from vs_mujoco.outputs.html import write_report

    try:
        write_report(folder)
    except Exception as e:
        print(f"vs-mujoco: warning: {folder}/index.html not written: {type(e).__name__}: {e}",
              file=sys.stderr)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Random scenes, planned vs classical IBVS, in parallel; resumable."""
    from vs_mujoco.studies.sweep import run_sweep, summary_markdown

    try:
        w, h = (int(x) for x in args.resolution.lower().split("x"))
    except ValueError:
        print(f"error: --resolution must look like 320x240, got {args.resolution!r}",
              file=sys.stderr)
        return 2
    s = run_sweep(args.kind, args.n, args.seed, Path(args.out), jobs=args.jobs,
                  resolution=(w, h), time_limit=args.time_limit,
                  dask_address=args.dask, progress=not args.quiet, family=args.family,
                  figures=args.figures, runs=args.runs, robot=args.robot)
    _report(Path(args.out))
    print(summary_markdown(s))
    print(f"wrote {args.out}/sweep.csv, summary.json, summary.md, success.png, index.html "
          f"({s['skipped_finished']} scenes were already finished)")
    return 0
