"""Command-line interface: ``vs-mujoco <stage> SCENE --out DIR``.

Each subcommand runs one stage of the pipeline and writes JSON beside its pictures (schemas in
the README). Exit status: 0 success, 1 a run that ended without success, 2 bad input.
Outputs are written to a temporary folder and moved into place only when complete; a folder
that holds anything vs-mujoco did not write is never touched (:mod:`vs_mujoco.outputs.outdir`).
SIGINT/SIGTERM end a command with 128 + the signal number (:mod:`vs_mujoco.servo.signals`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from vs_mujoco import __version__
from vs_mujoco.exceptions import (
    DependencyError,
    InvalidArgumentError,
    OutputError,
    SceneError,
    VsMujocoError,
)
from vs_mujoco.outputs.console import print_estimate, print_plan, print_result
from vs_mujoco.outputs.jsonio import write_json

__all__ = ["build_parser", "cmd_compare", "cmd_estimate", "cmd_features", "cmd_model", "cmd_plan",
           "cmd_render", "cmd_run", "cmd_sweep", "main"]


def _load(args):
    """The validated scene, and the output folder checked before any work is done."""
    from vs_mujoco.outputs.outdir import check_output_path
    from vs_mujoco.scene.loader import load_scene

    scene = load_scene(args.scene)
    check_output_path(args.out, scene.path)
    return scene


def _views(scene):
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views

    kin = Kinematics(scene.camera.T_hand_camera)
    return kin, resolve_views(scene, kin)


def _setup(args):
    scene = _load(args)
    return (scene, *_views(scene))


def _output(args, scene, keep_on_error: bool = False):
    """The command's output folder (:class:`~vs_mujoco.outputs.outdir.OutputFolder`)."""
    from vs_mujoco.outputs.outdir import OutputFolder

    return OutputFolder(args.out, args.command, scene.path, keep_on_error=keep_on_error)


def cmd_render(args) -> int:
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


def cmd_features(args) -> int:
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
    record = {"scene": scene.name, "views": {}}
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
                record["views"][which] = {"targets": rows,
                                          "T_world_camera": sim.camera_pose()}
        record["K_estimate"] = intr_est.matrix
        write_json(out.tmp / "features.json", record)
    print(f"\nwrote {out.out}/features.json, initial_features.png, desired_features.png")
    return 0


def _proj_of(ellipse):
    from vs_mujoco.geometry.projection import Projection

    return Projection(np.full(6, np.nan), ellipse, np.full(3, np.nan), float("nan"))


def _features_px(s, kind, intr):
    from vs_mujoco.geometry.features import FeatureLayout

    return FeatureLayout.build(["t"], [kind]).to_pixels(s, intr)


def cmd_model(args) -> int:
    """Write the compiled MJCF of a scene."""
    from vs_mujoco.sim.model import build_spec

    scene = _load(args)
    with _output(args, scene) as out:
        spec = build_spec(scene)
        spec.compile()
        (out.tmp / "scene.xml").write_text(spec.to_xml())
    print(f"wrote {out.out}/scene.xml")
    return 0


def cmd_estimate(args) -> int:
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


def _estimate_or_truth(args, scene, sim, views, arm):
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


def cmd_plan(args) -> int:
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


def cmd_run(args) -> int:
    """The whole pipeline on a scene: estimate, plan, servo; result files, video, figures."""
    from vs_mujoco.outputs.run_folder import run_scene

    scene, kin, views = _setup(args)
    rerun_path = None
    if args.rerun is not None:
        from vs_mujoco.outputs.rerun_recording import check_rerun_path

        rerun_path = check_rerun_path(args.rerun)  # before the run, not after it
    # a run that fails part-way keeps what it wrote
    with _output(args, scene, keep_on_error=True) as out:
        result = run_scene(scene, kin, views, out.tmp, strategy=args.strategy, seed=args.seed,
                           video=not args.no_video, progress=_progress(args))
        _report(out.tmp)
    print_result(result.record, out.out)
    if rerun_path is not None and result.loop is not None and result.loop.frames:
        from vs_mujoco.outputs.rerun_recording import write_rerun

        try:
            write_rerun(rerun_path, scene, views, result)
            print(f"  wrote {rerun_path} (open it with: rerun {rerun_path})")
        except Exception as e:  # the run and its files stand; say what is missing
            print(f"vs-mujoco: warning: {rerun_path} not written: {type(e).__name__}: {e}",
                  file=sys.stderr)
    return _exit_code(result.record.success)


def _progress(args) -> bool:
    """Progress shown unless --quiet: a bar on a terminal, plain periodic lines in a log
    (:func:`vs_mujoco.outputs.progress.progress_bar`)."""
    return not args.quiet


def _exit_code(success: bool) -> int:
    """0 success, 1 a run that ended without success, 128 + N after signal N."""
    from vs_mujoco.servo.signals import received

    sig = received()
    return 128 + sig if sig is not None else (0 if success else 1)


def cmd_compare(args) -> int:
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


def cmd_report(args) -> int:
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


def cmd_sweep(args) -> int:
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
                  figures=args.figures, runs=args.runs)
    _report(Path(args.out))
    print(summary_markdown(s))
    print(f"wrote {args.out}/sweep.csv, summary.json, summary.md, success.png, index.html "
          f"({s['skipped_finished']} scenes were already finished)")
    return 0


def _number(kind: type, lo: float, lo_open: bool = False):
    """An argparse type: a finite ``kind`` (int or float) >= lo (> lo with ``lo_open``)."""
    what = "an integer" if kind is int else "a finite number"
    bound = f"{'>' if lo_open else '>='} {lo:g}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what} {bound}, got {text!r}") from None
        if not np.isfinite(v) or v < lo or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"must be {what} {bound}, got {text}")
        return v

    return parse


_nonneg_int = _number(int, 0)
_positive_int = _number(int, 1)
_nonneg_float = _number(float, 0.0)
_positive_float = _number(float, 0.0, lo_open=True)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (one subcommand per pipeline stage)."""
    p = argparse.ArgumentParser(prog="vs-mujoco", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"vs-mujoco {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name, fn, help_ in (("render", cmd_render, "camera images at both ends + external view"),
                            ("features", cmd_features, "extracted vs analytic features"),
                            ("model", cmd_model, "write the compiled MJCF of a scene"),
                            ("estimate", cmd_estimate, "VVS estimate of the displacement"),
                            ("plan", cmd_plan, "polynomial path plan (after the estimate)"),
                            ("run", cmd_run, "the whole pipeline: estimate, plan, servo"),
                            ("compare", cmd_compare,
                             "planned vs classical IBVS vs the straight path")):
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("scene", help="scene file (TOML), e.g. scenes/two_circles.toml")
        sp.add_argument("--out", default=None, help="output folder (default out/<scene>/<cmd>)")
        if name in ("run", "compare"):
            sp.add_argument("--no-video", action="store_true", help="skip video.mp4")
            sp.add_argument("--quiet", action="store_true",
                            help="no progress (a bar on a terminal, else a line per 10 s)")
        if name == "run":
            sp.add_argument("--rerun", default=None, metavar="FILE.rrd",
                            help="also write a rerun recording of the run (needs the viz "
                            "extra: pip install -e '.[viz]'); open it with: rerun FILE.rrd")
            sp.add_argument("--strategy", default=None, metavar="NAME",
                            help="planned (default): the planned path; ibvs: classical IBVS "
                            "straight to the desired features; straight: the unplanned "
                            "straight camera path (b = d = 0), tracked like the planned one; "
                            "or your own as package.module:Name")
            sp.add_argument("--no-plan", action="store_true", help="the same as --strategy ibvs")
        if name == "compare":
            sp.add_argument("--strategy", action="append", default=None, metavar="NAME",
                            help=STRATEGIES_HELP)
        if name in ("estimate", "plan", "run", "compare"):
            sp.add_argument("--seed", type=_nonneg_int, default=None,
                            help="noise seed (default: the scene's)")
        if name == "estimate":
            sp.add_argument("--noise", type=_nonneg_float, default=None,
                            help="feature noise half-width [px] (default: the scene's)")
            sp.add_argument("--true-intrinsics", action="store_true",
                            help="normalise with the true K instead of the scene's estimate")
        if name == "plan":
            sp.add_argument("--true-displacement", action="store_true",
                            help="plan to the true displacement instead of the VVS estimate")
        sp.set_defaults(func=fn)
    sw = sub.add_parser("sweep", help="generated scenes: planned vs classical IBVS vs the "
                        "straight path (resumable)")
    sw.add_argument("--family", choices=("easy", "fov", "occlusion", "rotation"),
                    default="easy", help="scene family (vs_mujoco.studies.families; fov and "
                    "occlusion: spheres only)")
    sw.add_argument("--kind", choices=("spheres", "circles"), default="spheres")
    sw.add_argument("--n", type=_positive_int, default=20, help="number of scenes")
    sw.add_argument("--seed", type=_nonneg_int, default=0, help="first scene seed")
    sw.add_argument("--jobs", type=_positive_int, default=1, help="parallel worker processes")
    sw.add_argument("--resolution", default="320x240", help="camera resolution WxH")
    sw.add_argument("--time-limit", type=_positive_float, default=30.0,
                    help="simulated s per run")
    sw.add_argument("--dask", default=None, metavar="ADDRESS",
                    help="run the scenes on a Dask cluster (scheduler address)")
    sw.add_argument("--strategy", action="append", default=None, metavar="NAME",
                    help=STRATEGIES_HELP)
    sw.add_argument("--quiet", action="store_true")
    sw.add_argument("--figures", action="store_true",
                    help="draw every run's figures (off: a quarter of the time; `vs-mujoco run` "
                    "on a kept scene file replays any run with its figures)")
    sw.add_argument("--out", default=None, help="output folder (default "
                    "out/sweep_<kind>, out/sweep_<family>_<kind> for the hard families)")
    sw.set_defaults(func=cmd_sweep, scene=None)
    rp = sub.add_parser("report", help="index.html for a run, compare or sweep folder "
                        "(static: open it from the file system)")
    rp.add_argument("folder", help="the output folder of run, compare or sweep")
    rp.set_defaults(func=cmd_report, scene=None, out="")
    return p


def _resolve_strategies(args: argparse.Namespace) -> None:
    """``args.strategy`` of run as a strategy, ``args.runs`` of compare and sweep as (label,
    strategy) pairs (an unknown strategy raises InvalidArgumentError: exit 2, before any
    work)."""
    from vs_mujoco.pipeline.strategies import resolve_strategy
    from vs_mujoco.studies.compare import runs_for

    if args.command == "run":
        args.strategy = resolve_strategy(args.strategy)
    elif args.command in ("compare", "sweep"):
        args.runs = runs_for(args.strategy)


def _default_out(args: argparse.Namespace) -> str:
    """out/<scene>/<command> (a run: out/<scene> for the planned strategy, out/<scene>/no_plan
    for ibvs, else out/<scene>/<the strategy's name>); out/sweep_<kind> or
    out/sweep_<family>_<kind> for a sweep."""
    if args.command == "sweep":
        return str(Path("out") / ("sweep_" + ("" if args.family == "easy" else
                                               f"{args.family}_") + args.kind))
    stem = Path(args.scene).stem
    sub = args.command
    if args.command == "run":
        sub = {"planned": "", "ibvs": "no_plan"}.get(args.strategy.name, args.strategy.name)
    return str(Path("out") / stem / sub) if sub else str(Path("out") / stem)


#: the help of compare's and sweep's --strategy
STRATEGIES_HELP = ("a strategy to run (repeat it for several): planned, ibvs, straight, or your "
                   "own as package.module:Name; default: planned, ibvs and straight")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vs-mujoco``."""
    args = build_parser().parse_args(argv)
    if args.command == "run":  # --no-plan is an alias of --strategy ibvs
        if args.no_plan and args.strategy not in (None, "ibvs"):
            print(f"error: --no-plan means --strategy ibvs; it contradicts --strategy "
                  f"{args.strategy}", file=sys.stderr)
            return 2
        args.strategy = "ibvs" if args.no_plan else (args.strategy or "planned")
    from vs_mujoco.servo.signals import Interrupted, handling_signals

    with handling_signals():
        try:
            _resolve_strategies(args)
            if args.out is None:
                args.out = _default_out(args)
            return args.func(args)
        except (SceneError, DependencyError, OutputError, InvalidArgumentError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except VsMujocoError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        except Interrupted as e:
            print(f"vs-mujoco: {e}; {args.command} stopped (nothing half-written is left)",
                  file=sys.stderr)
            return e.exit_code


if __name__ == "__main__":
    sys.exit(main())
