"""Every scene family, every strategy: one sweep per family and kind, then one
figure of the success rates with their 95 % intervals and one markdown table.

    python scripts/hard_scenes.py [--n 30] [--seed 8000] [--jobs 2] [--resolution 320x240]
                                  [--robot panda|ur5] [--out out/families]
    python scripts/hard_scenes.py --report [--out out/families]

Each sweep is a normal ``vs-mujoco sweep --family F --kind K`` folder under ``--out`` (resumable:
a rerun skips finished scenes); ``families.png`` and ``families.md`` summarise them.
``--report`` runs nothing: it summarises the sweep folders already under ``--out`` (each with
its own n, e.g. sweeps run separately with ``vs-mujoco sweep --family``). A second table
pairs the planned and the classical IBVS run of each scene where both converged: the ratio of
their times to converge (planned / IBVS), its median and quartiles per family.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from vs_mujoco.outputs.figures import STRATEGY_LABELS, success_figure
from vs_mujoco.scene.robots import DEFAULT_ROBOT, ROBOTS
from vs_mujoco.studies.sweep import run_sweep

SWEEPS = (("easy", "spheres"), ("fov", "spheres"), ("occlusion", "spheres"),
          ("rotation", "spheres"), ("rotation", "circles"))


def table(summaries: list[dict]) -> str:
    lines = ["| family | strategy | success (95 % interval) | failures by cause | median time "
             "to converge | median final pose error |", "|---|---|---|---|---|---|"]
    for s in summaries:
        for label, r in s["runs"].items():
            lo, hi = r["success_interval_95"]
            causes = ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "-"
            t, pe = r["median_time_to_converge_s"], r["median_pose_error_m"]
            lines.append(f"| {s['family']} {s['kind']} | {STRATEGY_LABELS[label]} | "
                         f"{r['success']}/{r['scenes']} ({100 * lo:.0f}-{100 * hi:.0f} %) | "
                         f"{causes} | {'-' if t is None else f'{t:.2f} s'} | "
                         f"{'-' if pe is None else f'{1000 * pe:.1f} mm'} |")
    return "\n".join(lines)


def paired_ratios(rows: list[dict[str, str]], num: str = "planned", den: str = "baseline"
                  ) -> list[float]:
    """Per scene (``name``) where the runs ``num`` and ``den`` (classical IBVS) both
    converged, the ratio of their times to converge; ``rows`` a sweep.csv's rows."""
    times: dict[str, dict[str, float]] = {}
    for r in rows:
        if r["success"] in ("True", "true", "1") and r["time_to_converge_s"] not in ("", None):
            times.setdefault(r["name"], {})[r["run"]] = float(r["time_to_converge_s"])
    return [t[num] / t[den] for t in times.values() if num in t and den in t]


def ratio_table(out: Path) -> str:
    """The paired ratio of times to converge, planned / classical IBVS, per family under
    ``out``: pairs, median, quartiles, range, and how many are at most 1.1."""
    lines = ["| family | pairs | median planned / IBVS | quartiles | range | pairs <= 1.1 |",
             "|---|---|---|---|---|---|"]
    for f, k in SWEEPS:
        table = out / f"{f}_{k}" / "sweep.csv"
        if not table.is_file():
            continue
        with table.open(newline="") as fh:
            r = np.array(paired_ratios(list(csv.DictReader(fh))))
        if len(r) == 0:
            lines.append(f"| {f} {k} | 0 | - | - | - | - |")
            continue
        q1, med, q3 = np.percentile(r, [25, 50, 75])
        lines.append(f"| {f} {k} | {len(r)} | {med:.2f} | {q1:.2f}-{q3:.2f} | "
                     f"{r.min():.2f}-{r.max():.2f} | {int(np.sum(r <= 1.1))} |")
    return "\n".join(lines)


def margin_shortfalls(run_dir: Path, scene_file: Path) -> tuple[float | None, float | None]:
    """One planned run: (FOV, sphere gap) shortfall [px], the margin its plan kept to losing
    a target (the scene's ``fov_margin_px`` / ``occlusion_margin_px`` plus the plan's
    smallest margin) less the smallest margin measured over the run (None: not measured)."""
    from vs_mujoco.scene.loader import load_scene

    plan_file, result_file = run_dir / "plan.json", run_dir / "result.json"
    if not (plan_file.is_file() and result_file.is_file()):
        return None, None
    cfg = load_scene(scene_file).planner
    cons = json.loads(plan_file.read_text())["constraints"]
    got = json.loads(result_file.read_text()).get("min_margins") or {}
    fov = [c["margin_min"] for c in cons if c["unit"] == "px" and c["name"].endswith(".fov")]
    gap = [c["margin_min"] for c in cons if c["name"].endswith(".occlusion")]
    f = (cfg.fov_margin_px + min(fov) - got["fov_px"]
         if fov and got.get("fov_px") is not None else None)
    g = (cfg.occlusion_margin_px + min(gap) - got["occlusion_gap_px"]
         if gap and got.get("occlusion_gap_px") is not None else None)
    return f, g


def margin_table(out: Path) -> str:
    """Per family, how much thinner the planned runs' executed image margins were than their
    plans' (:func:`margin_shortfalls`): runs, median, 90th and 95th percentile, largest."""
    lines = ["| family | margin | runs | median shortfall | 90 % | 95 % | largest |",
             "|---|---|---|---|---|---|---|"]
    for f, k in SWEEPS:
        runs = sorted((out / f"{f}_{k}" / "runs").glob("*/planned"))
        rows = [margin_shortfalls(r, out / f"{f}_{k}" / "scenes" / f"{r.parent.name}.toml")
                for r in runs]
        for j, what in enumerate(("FOV", "sphere gap")):
            v = np.array([x[j] for x in rows if x[j] is not None])
            if len(v):
                p50, p90, p95 = np.percentile(v, [50, 90, 95])
                lines.append(f"| {f} {k} | {what} | {len(v)} | {p50:.1f} px | {p90:.1f} px | "
                             f"{p95:.1f} px | {v.max():.1f} px |")
    return "\n".join(lines)


def limit_ratios(npz: Path, v_max: np.ndarray, a_max: np.ndarray) -> tuple[float, float]:
    """One run's (largest |joint command| / velocity limit ``v_max`` (n,), largest |change of
    the joint command| / time between the two commands / acceleration limit ``a_max`` (n,))
    over every frame, braking included (the first frame: from rest, over its own interval)."""
    with np.load(npz) as z:
        v, t = z["qdot_cmd"], z["t"]
    if not len(v):
        return 0.0, 0.0
    dv = np.diff(np.vstack([np.zeros(v.shape[1]), v]), axis=0)
    dt = np.diff(t)
    dt = np.concatenate([[dt[0]], dt]) if len(dt) else np.array([1.0 / 30])
    return (float(np.max(np.abs(v) / v_max)),
            float(np.max(np.abs(dv) / dt[:, None] / a_max)))


def limit_table(out: Path, robot: str) -> str:
    """Per family and run, the largest joint velocity and acceleration over the limits of the
    arm ``robot`` on any frame of any scene (:func:`limit_ratios`)."""
    from vs_mujoco.scene.robots import robot_named
    from vs_mujoco.sim.robot import Kinematics

    kin = Kinematics(np.eye(4), robot_named(robot))
    lines = ["| family | run | runs | largest joint velocity / limit | largest joint "
             "acceleration / limit |", "|---|---|---|---|---|"]
    for f, k in SWEEPS:
        for label in ("planned", "baseline", "straight"):
            runs = sorted((out / f"{f}_{k}" / "runs").glob(f"*/{label}/trajectory.npz"))
            r = [limit_ratios(p, kin.v_max, kin.a_max) for p in runs]
            if r:
                lines.append(f"| {f} {k} | {STRATEGY_LABELS[label]} | {len(r)} | "
                             f"{max(x[0] for x in r):.3f} | {max(x[1] for x in r):.3f} |")
    return "\n".join(lines)


def _resolution(text: str) -> tuple[int, int]:
    """``WxH`` as (W, H) [px]."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: use WxH, e.g. 800x600") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: both sizes must be > 0")
    return w, h


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30, help="scenes per family and kind")
    ap.add_argument("--seed", type=int, default=8000, help="first seed")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/families")
    ap.add_argument("--resolution", type=_resolution, default=(320, 240),
                    help="image size WxH [px] of the generated scenes (default 320x240)")
    ap.add_argument("--robot", choices=tuple(ROBOTS), default=DEFAULT_ROBOT.name,
                    help="the arm of the generated scenes (default %(default)s)")
    ap.add_argument("--report", action="store_true",
                    help="only summarise the finished sweep folders under --out")
    a = ap.parse_args()
    out = Path(a.out)
    ours = {f"{f}_{k}" for f, k in SWEEPS} | {"families.png", "families.md", "families.json",
                                              "execution_check"}  # scripts/execution_check.py
    if out.is_file() or (out.is_dir() and any(p.name not in ours for p in out.iterdir())):
        print(f"error: {out} holds files this script did not write; choose another --out",
              file=sys.stderr)
        return 2
    if a.report:
        summaries = [json.loads((out / f"{f}_{k}" / "summary.json").read_text())
                     for f, k in SWEEPS if (out / f"{f}_{k}" / "summary.json").is_file()]
        if not summaries:
            print(f"error: no finished sweep (summary.json) under {out}", file=sys.stderr)
            return 2
        return _write(summaries, out)
    out.mkdir(parents=True, exist_ok=True)
    from vs_mujoco.servo.signals import Interrupted, handling_signals

    summaries = []
    try:
        with handling_signals():  # SIGINT/SIGTERM stop the workers too; finished runs stay
            for family, kind in SWEEPS:
                t0 = time.perf_counter()
                s = run_sweep(kind, a.n, a.seed, out / f"{family}_{kind}", jobs=a.jobs,
                              resolution=a.resolution, family=family, progress=False,
                              robot=a.robot)
                summaries.append(s)
                print(f"{family} {kind} ({time.perf_counter() - t0:.0f} s): " + ", ".join(
                    f"{label} {r['success']}/{r['scenes']}" for label, r in s["runs"].items()),
                    flush=True)
    except (Interrupted, KeyboardInterrupt) as e:
        print(f"interrupted ({e}): the finished runs are kept in {out}; run the same command "
              "again to resume", file=sys.stderr)
        return e.exit_code if isinstance(e, Interrupted) else 130
    return _write(summaries, out)


def _write(summaries: list[dict], out: Path) -> int:
    success_figure(summaries, out / "families.png")
    md = table(summaries) + "\n\nTime to converge, planned / classical IBVS, paired by " \
        "scene where both converged:\n\n" + ratio_table(out) + "\n\nImage margins, " \
        "planned runs: the plan's margin less the executed one:\n\n" + margin_table(out) + \
        "\n\nJoint limits on every frame:\n\n" + limit_table(
            out, summaries[0].get("robot", DEFAULT_ROBOT.name))
    (out / "families.md").write_text(md + "\n")
    (out / "families.json").write_text(json.dumps(summaries, indent=1) + "\n")
    print(md)
    print(f"wrote {out}/families.png, families.md, families.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
