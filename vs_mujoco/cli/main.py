"""``vs-mujoco``: the argument parser, the strategies and default output folders, and the
exit status of each way a command can end (:func:`main`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vs_mujoco import __version__
from vs_mujoco.cli.commands import (
    EXIT_STORAGE,
    cmd_compare,
    cmd_estimate,
    cmd_features,
    cmd_model,
    cmd_plan,
    cmd_render,
    cmd_report,
    cmd_run,
    cmd_sweep,
)
from vs_mujoco.exceptions import (
    DependencyError,
    InvalidArgumentError,
    OutputError,
    SceneError,
    StorageError,
    VsMujocoError,
)
from vs_mujoco.scene.robots import DEFAULT_ROBOT, ROBOTS

__all__ = ["build_parser", "main"]

DESCRIPTION = ("Visual servoing path-planning with elliptical projections: "
               "vs-mujoco <command> SCENE --out DIR")


def _number(kind: type[int] | type[float], lo: float, lo_open: bool = False
            ) -> Callable[[str], float]:
    """An argparse type: a finite ``kind`` (int or float) >= lo (> lo with ``lo_open``)."""
    what = "an integer" if kind is int else "a finite number"
    bound = f"{'>' if lo_open else '>='} {lo:g}"

    def parse(text: str) -> float:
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
    p = argparse.ArgumentParser(prog="vs-mujoco", description=DESCRIPTION)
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
                            "pbvs: classical position-based servoing to the VVS estimate's pose; "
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
        if name in ("run", "compare"):
            sp.add_argument("--require-margin", action="store_true",
                            help="refuse a plan whose thinnest image margin is below the "
                            "execution allowance (planner.require_margin = true) instead of "
                            "running it with a thin_margin note")
        if name == "plan":
            sp.add_argument("--true-displacement", action="store_true",
                            help="plan to the true displacement instead of the VVS estimate")
        sp.set_defaults(func=fn)
    _add_sweep(sub)
    rp = sub.add_parser("report", help="index.html for a run, compare or sweep folder "
                        "(static: open it from the file system)")
    rp.add_argument("folder", help="the output folder of run, compare or sweep")
    rp.set_defaults(func=cmd_report, scene=None, out="")
    return p


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    """The ``sweep`` subcommand's parser."""
    sw = sub.add_parser("sweep", help="generated scenes: planned vs classical IBVS vs the "
                        "straight path (resumable)")
    sw.add_argument("--family", choices=("easy", "fov", "occlusion", "rotation"),
                    default="easy", help="scene family (vs_mujoco.studies.families; fov and "
                    "occlusion: spheres only)")
    sw.add_argument("--kind", choices=("spheres", "circles"), default="spheres")
    sw.add_argument("--robot", choices=tuple(ROBOTS), default=DEFAULT_ROBOT.name,
                    help="the arm of the generated scenes (vs_mujoco.scene.robots)")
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
                    "out/sweep_<kind>, out/sweep_<family>_<kind> for the hard families, "
                    "with <robot>_ before the family for another arm than the Panda)")
    sw.set_defaults(func=cmd_sweep, scene=None)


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
    out/sweep_<family>_<kind> for a sweep (out/sweep_<robot>_... for another robot than the
    default)."""
    if args.command == "sweep":
        robot = "" if args.robot == DEFAULT_ROBOT.name else f"{args.robot}_"
        return str(Path("out") / ("sweep_" + robot + ("" if args.family == "easy" else
                                                       f"{args.family}_") + args.kind))
    stem = Path(args.scene).stem
    sub = args.command
    if args.command == "run":
        sub = {"planned": "", "ibvs": "no_plan"}.get(args.strategy.name, args.strategy.name)
    return str(Path("out") / stem / sub) if sub else str(Path("out") / stem)


#: the help of compare's and sweep's --strategy
STRATEGIES_HELP = ("a strategy to run (repeat it for several): planned, ibvs, straight, pbvs, or "
                   "your own as package.module:Name; default: planned, ibvs and straight")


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
        except StorageError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_STORAGE
        except OSError as e:  # a write outside the writers: a storage fault in one line too
            from vs_mujoco.outputs.atomic import is_storage_fault, storage_error

            if not is_storage_fault(e):
                raise
            print(f"error: {storage_error(Path(e.filename or args.out or '.'), e)}",
                  file=sys.stderr)
            return EXIT_STORAGE
        except VsMujocoError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        except Interrupted as e:
            print(f"vs-mujoco: {e}; {args.command} stopped (nothing half-written is left)",
                  file=sys.stderr)
            return e.exit_code

