"""Many generated scenes, every strategy on each, in parallel processes.

Each scene is a task: generate ``scenes/<name>.toml`` (a scene family of
:mod:`vs_mujoco.studies.families`: ``easy`` is the random scenes of
:mod:`vs_mujoco.studies.random_scenes`),
run the planned pipeline, the ``--no-plan`` baseline (classical IBVS) and the straight path
into ``runs/<name>/{planned,baseline,straight}/`` (no video), and write
``runs/<name>/row.json`` last: a scene with that file is finished and skipped on a rerun
(resumable; written atomically, so a kill leaves it complete or absent, and a resume never
reads a torn one). Any run can be replayed with ``vs-mujoco run scenes/<name>.toml``. A run
whose outputs meet a full disk stops the sweep (no row: a rerun runs it again). Tasks run in
a ``concurrent.futures.ProcessPoolExecutor`` (each worker process has its own renderer and
ends with the sweep's process: :mod:`vs_mujoco.studies.tasks`), or
on a Dask cluster with ``dask_address`` (``pip install -e .[cluster]``). The collected rows
go to ``sweep.csv``, the aggregate to ``summary.json`` and ``summary.md`` (success rates with
their 95 % Wilson intervals), the success rates to ``success.png``.

A run *succeeds* when it converged and every executed frame kept every target in the image
(measured FOV margin >= 0), no sphere images touched (measured gap >= 0) and the joints inside
their limits.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vs_mujoco.exceptions import DependencyError, InvalidArgumentError, SceneError
from vs_mujoco.outputs.atomic import remove_temporaries, write_text
from vs_mujoco.outputs.jsonio import write_json
from vs_mujoco.outputs.outdir import FolderLock, check_output_path, write_marker
from vs_mujoco.scene.robots import DEFAULT_ROBOT
from vs_mujoco.servo.records import Margins, RunRecord, Tracking
from vs_mujoco.studies.compare import RUNS
from vs_mujoco.studies.tasks import map_tasks, read_row, stop_if_storage_failed

__all__ = ["CSV_FIELDS", "SWEEP_ENTRIES", "Median", "Task", "map_tasks", "outcomes",
           "read_row", "run_success", "run_sweep", "run_task", "stop_if_interrupted",
           "stop_if_storage_failed", "summarise",
           "summary_markdown", "wilson_interval"]

#: what a sweep writes into its folder (its marker lists these)
SWEEP_ENTRIES = ("scenes", "runs", "sweep.csv", "summary.json", "summary.md", "success.png")
#: (label in the sweep, strategy of run_pipeline)
CSV_FIELDS = ("name", "family", "kind", "seed", "run", "status", "success", "failure",
              "final_error_px", "pose_error_m", "pose_error_deg", "time_to_converge_s",
              "path_length_m", "straight_length_m", "path_ratio", "planned_length_m",
              "smoothed_path_length_m", "max_deviation_m", "min_fov_px", "min_occlusion_gap_px",
              "min_joint_limit_rad", "min_jacobian_smin", "planning_time_s", "frames",
              "loop_wall_s")


@dataclass(frozen=True)
class Task:
    """One scene of a sweep."""

    kind: str
    seed: int
    out: str
    resolution: tuple[int, int]
    time_limit: float
    family: str = "easy"
    #: draw each run's figures (the runs' PNGs: about three quarters of a sweep's time)
    figures: bool = False
    #: (label, strategy) of the runs of each scene (:func:`~vs_mujoco.studies.compare.runs_for`)
    runs: tuple[tuple[str, str], ...] = RUNS
    #: the arm of the generated scenes (a name of :data:`vs_mujoco.scene.robots.ROBOTS`)
    robot: str = DEFAULT_ROBOT.name


def stop_if_interrupted(r: RunRecord) -> None:
    """A run that ended ``interrupted`` (SIGINT or SIGTERM during its loop) is not a result:
    raise :class:`~vs_mujoco.servo.signals.Interrupted` before its row is written, so that the
    sweep stops and a rerun runs it again."""
    import signal

    from vs_mujoco.servo.records import Status
    from vs_mujoco.servo.signals import Interrupted, received

    if r.status == Status.INTERRUPTED:
        raise Interrupted(received() or signal.SIGINT)


def run_success(r: RunRecord) -> tuple[bool, str]:
    """Converged with every margin kept on every frame; else False and the cause."""
    if not r.success or r.min_margins is None:
        return False, str(r.status)
    m = r.min_margins
    if m.fov_px is not None and m.fov_px < 0:
        return False, "fov_violated"
    if m.occlusion_gap_px is not None and m.occlusion_gap_px < 0:
        return False, "occlusion"
    if m.joint_limit_rad is not None and m.joint_limit_rad < 0:
        return False, "joint_limit"
    return True, ""


def run_task(task: Task) -> list[dict]:
    """Generate the scene, run both strategies, write and return the rows (or read them back
    if the scene is already finished)."""
    from vs_mujoco.outputs.run_folder import run_scene
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.scene.robots import robot_named
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views
    from vs_mujoco.studies.families import family_scene, scene_name

    out = Path(task.out)
    name = scene_name(task.family, task.kind, task.seed)
    done = out / "runs" / name / "row.json"
    finished = read_row(done, list)
    if finished is not None:
        return finished
    remove_temporaries(done.parent)  # a killed attempt's half row
    try:
        path = family_scene(task.family, task.kind, task.seed, out / "scenes", task.resolution,
                            time_limit=task.time_limit, robot=robot_named(task.robot))
    except SceneError as e:  # no scene for this seed: recorded, and the sweep goes on
        done.parent.mkdir(parents=True, exist_ok=True)
        write_json(done.parent / "generation_error.json", {"seed": task.seed, "error": str(e)})
        write_json(done, [])
        return []
    scene = load_scene(path)
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    chord = float(np.linalg.norm(views.T_initial_desired[:3, 3]))
    rows = []
    for label, strategy in task.runs:
        d = out / "runs" / name / label
        d.mkdir(parents=True, exist_ok=True)
        remove_temporaries(d)  # a killed attempt's half files
        r = run_scene(scene, kin, views, d, strategy=strategy, video=False,
                      progress=False, figures=task.figures).record
        stop_if_interrupted(r)
        stop_if_storage_failed(r)
        write_marker(d, "run")
        ok, why = run_success(r)
        length = r.executed_path_length_m
        pe = r.final_pose_error
        m = r.min_margins or Margins()
        rows.append({
            "name": name, "family": task.family, "kind": task.kind, "seed": task.seed,
            "run": label,
            "status": str(r.status), "success": ok, "failure": why,
            "final_error_px": r.final_error_px,
            "pose_error_m": pe.translation_m if pe else None,
            "pose_error_deg": pe.rotation_deg if pe else None,
            "time_to_converge_s": (r.tracking or Tracking()).time_to_converge_s if ok else None,
            "path_length_m": length, "straight_length_m": chord,
            "path_ratio": length / chord if length and chord > 0 else None,
            "planned_length_m": (r.plan.path_length_m if r.plan else None),
            "smoothed_path_length_m": (r.tracking or Tracking()).smoothed_path_length_m,
            "max_deviation_m": (r.tracking or Tracking()).max_deviation_m,
            "min_fov_px": m.fov_px, "min_occlusion_gap_px": m.occlusion_gap_px,
            "min_joint_limit_rad": m.joint_limit_rad, "min_jacobian_smin": m.jacobian_smin,
            "planning_time_s": (r.plan.planning_time_s if r.plan else None),
            "frames": r.frames, "loop_wall_s": r.loop_wall_time_s})
    write_json(done, rows)
    return json.loads(done.read_text())  # the same plain types as a resumed scene's


def run_sweep(kind: str, n: int, seed: int, out: Path, *, jobs: int = 1,
              resolution: tuple[int, int] = (320, 240), time_limit: float = 30.0,
              dask_address: str | None = None, progress: bool = True,
              family: str = "easy", figures: bool = False,
              runs: tuple[tuple[str, str], ...] = RUNS, robot: str = DEFAULT_ROBOT.name) -> dict:
    """Run (or resume) a sweep of ``n`` scenes of ``family`` for the arm ``robot`` (a name of
    :data:`vs_mujoco.scene.robots.ROBOTS`) with seeds ``seed .. seed + n - 1``; write
    ``sweep.csv``, ``summary.json``, ``summary.md`` and ``success.png`` into ``out`` and
    return the summary.

    Each run's folder has its result.json, estimate.json, plan.json and trajectory.npz;
    with ``figures`` also its figures (``vs-mujoco run`` on the kept scene file replays any
    run with them: the same seed gives the same run).

    Raises:
        InvalidArgumentError: an unknown family or robot, or a kind the family does not build
            (before any work).
    """
    from vs_mujoco.scene.robots import ROBOTS
    from vs_mujoco.studies.families import check_family

    check_family(family, kind)
    if robot not in ROBOTS:
        raise InvalidArgumentError(f"robot must be one of {', '.join(ROBOTS)}, got {robot!r}")
    out = check_output_path(Path(out))
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out):
        for folder in (out, out / "scenes"):
            remove_temporaries(folder)  # a killed sweep's half tables and scene files
        write_marker(out, "sweep", list(SWEEP_ENTRIES))
        return _run_sweep(kind, n, seed, out, jobs, resolution, time_limit, dask_address,
                          progress, family, figures, runs, robot)


def _run_sweep(kind: str, n: int, seed: int, out: Path, jobs: int, resolution: tuple[int, int],
               time_limit: float, dask_address: str | None, progress: bool, family: str,
               figures: bool, runs: tuple[tuple[str, str], ...], robot: str) -> dict:
    from vs_mujoco.studies.families import scene_name

    res = (resolution[0], resolution[1])
    tasks = [Task(kind, s, str(out), res, time_limit, family, figures, runs, robot)
             for s in range(seed, seed + n)]
    skipped = sum(read_row(out / "runs" / scene_name(family, kind, t.seed) / "row.json",
                           list) is not None for t in tasks)
    rows: list[dict] = []
    bar = None
    if progress:
        from vs_mujoco.outputs.progress import progress_bar

        bar = progress_bar(n, f"sweep {family} {kind}", "scenes")
    if dask_address is not None:
        try:
            from dask.distributed import Client
            from dask.distributed import as_completed as dask_completed
        except ImportError as e:
            raise DependencyError("--dask needs dask.distributed: pip install -e '.[cluster]'"
                                  ) from e
        with Client(dask_address) as client:
            for fut in dask_completed(client.map(run_task, tasks, pure=False)):
                rows += fut.result()
                if bar is not None:
                    bar.update()
    else:
        for r in map_tasks(run_task, tasks, jobs):
            rows += r
            if bar is not None:
                bar.update()
    if bar is not None:
        bar.close()
    order = [label for label, _ in runs]
    rows.sort(key=lambda r: (r["seed"], order.index(r["run"]) if r["run"] in order
                             else len(order)))
    table = io.StringIO(newline="")
    w = csv.DictWriter(table, fieldnames=CSV_FIELDS)
    w.writeheader()
    w.writerows(rows)
    write_text(out / "sweep.csv", table.getvalue())
    summary = summarise(rows, kind, n, seed, family, runs)
    summary["robot"] = robot
    with_rows = {r["seed"] for r in rows}
    summary["generation_failed"] = [t.seed for t in tasks if t.seed not in with_rows]
    summary["skipped_finished"] = skipped
    write_json(out / "summary.json", summary)
    write_text(out / "summary.md", summary_markdown(summary) + "\n")
    try:
        from vs_mujoco.outputs.figures import success_figure

        success_figure([summary], out / "success.png")
    except Exception as e:  # a figure must not lose the sweep's tables
        summary["warnings"] = [f"success.png: {type(e).__name__}: {e}"]
        write_json(out / "summary.json", summary)
    return summary


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval (lo, hi) of a success rate k / n (0, 1 for n = 0)."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if k == 0 else float(max(0.0, mid - half))  # exact at the edges
    hi = 1.0 if k == n else float(min(1.0, mid + half))
    return lo, hi


class Median(Protocol):
    """``med(key, sel)``: the median of the field ``key`` over the rows ``sel`` (by default
    the successful ones), None where no row has it."""

    def __call__(self, key: str, sel: list[dict] = ...) -> float | None: ...


def outcomes(rs: list[dict]) -> tuple[list[dict], dict[str, int], Median]:
    """Of result rows (each with ``success`` and ``failure``): the successful ones, the
    failures by cause, and ``med(key, sel=successful)``, the median of a field over rows
    (None where no row has it)."""
    ok = [r for r in rs if r["success"]]
    causes: dict[str, int] = {}
    for r in rs:
        if not r["success"]:
            causes[r["failure"]] = causes.get(r["failure"], 0) + 1

    def med(key: str, sel: list[dict] = ok) -> float | None:
        v = [r[key] for r in sel if r[key] is not None]
        return float(np.median(v)) if v else None

    return ok, causes, med


def summarise(rows: list[dict], kind: str, n: int, seed: int, family: str = "easy",
              runs: tuple[tuple[str, str], ...] = RUNS) -> dict:
    """Success rate (with its 95 % Wilson interval), failures by cause and medians, per
    strategy."""
    out: dict[str, Any] = {"family": family, "kind": kind, "n": n, "seed": seed, "runs": {}}
    for label, _ in runs:
        rs = [r for r in rows if r["run"] == label]
        if not rs:
            continue
        ok, causes, med = outcomes(rs)
        out["runs"][label] = {
            "scenes": len(rs), "success": len(ok),
            "success_rate": len(ok) / len(rs), "success_interval_95": list(wilson_interval(
                len(ok), len(rs))), "failures": causes,
            "median_time_to_converge_s": med("time_to_converge_s"),
            "median_path_ratio": med("path_ratio"),
            "long_paths": sum(1 for r in rs if _long(r)),
            "median_pose_error_m": med("pose_error_m"),
            "median_planning_time_s": med("planning_time_s", rs),
            "p90_planning_time_s": (float(np.percentile(
                [r["planning_time_s"] for r in rs if r["planning_time_s"] is not None], 90))
                if any(r["planning_time_s"] is not None for r in rs) else None)}
    return out


def _long(r: dict) -> bool:
    """The executed camera path is over twice the longer of the straight and planned ones."""
    ref = max(r["straight_length_m"] or 0.0, r.get("planned_length_m") or 0.0)
    return bool(r["path_length_m"] and ref > 0 and r["path_length_m"] > 2.0 * ref)


def summary_markdown(s: dict) -> str:
    """The summary as a markdown table."""
    def f(v: float | None, fmt: str = "{:.3g}") -> str:
        return "-" if v is None else fmt.format(v)

    lines = [f"{s.get('family', 'easy')} {s['kind']}: {s['n']} scenes (seeds {s['seed']}.."
             f"{s['seed'] + s['n'] - 1})",
             "", "| strategy | success (95 % interval) | failures by cause | median time to "
             "converge (s) | median path / straight | paths > 2x the straight and planned | "
             "median final pose error (mm) |",
             "|---|---|---|---|---|---|---|"]
    for label, r in s["runs"].items():
        causes = ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "-"
        pe, rate = r["median_pose_error_m"], r["success_rate"]
        ivl = r.get("success_interval_95")
        ci = f", {100 * ivl[0]:.0f}-{100 * ivl[1]:.0f}%" if ivl else ""
        lines.append(f"| {label} | {r['success']}/{r['scenes']} "
                     f"({f(100 * rate if rate is not None else None, '{:.0f}')}%{ci}) | "
                     f"{causes} | {f(r['median_time_to_converge_s'])} | "
                     f"{f(r['median_path_ratio'])} | {r.get('long_paths', '-')} | "
                     f"{f(1000 * pe if pe is not None else None)} |")
    if s.get("generation_failed"):
        lines.append(f"\nNo valid scene for seeds {s['generation_failed']} (see "
                     "runs/<name>/generation_error.json).")
    return "\n".join(lines)
