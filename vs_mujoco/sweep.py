"""Many random scenes, planned pipeline vs classical IBVS, in parallel processes.

Each scene is a task: generate ``scenes/<kind>_<seed>.toml``, run the planned pipeline and the
``--no-plan`` baseline into ``runs/<name>/{planned,baseline}/`` (no video), and write
``runs/<name>/row.json`` last: a scene with that file is finished and skipped on a rerun
(resumable). Tasks run in a ``concurrent.futures.ProcessPoolExecutor`` (each worker process has
its own renderer), or on a Dask cluster with ``dask_address`` (``pip install -e .[cluster]``).
The collected rows go to ``sweep.csv``, the aggregate to ``summary.json`` and ``summary.md``.

A run *succeeds* when it converged and every executed frame kept every target in the image
(measured FOV margin >= 0), no sphere images touched (measured gap >= 0) and the joints inside
their limits.
"""

from __future__ import annotations

import csv
import json
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import DependencyError
from .jsonio import write_json
from .outdir import FolderLock, check_output_path, write_marker
from .records import Margins, RunRecord

__all__ = ["CSV_FIELDS", "SWEEP_ENTRIES", "Task", "run_sweep", "run_task", "summarise",
           "summary_markdown"]

#: what a sweep writes into its folder (its marker lists these)
SWEEP_ENTRIES = ("scenes", "runs", "sweep.csv", "summary.json", "summary.md")
CSV_FIELDS = ("name", "kind", "seed", "run", "status", "success", "failure", "final_error_px",
              "pose_error_m", "pose_error_deg", "time_to_converge_s", "path_length_m",
              "straight_length_m", "path_ratio", "planned_length_m", "smoothed_path_length_m",
              "max_deviation_m", "min_fov_px", "min_occlusion_gap_px",
              "min_joint_limit_rad", "planning_time_s", "frames", "loop_wall_s")


@dataclass(frozen=True)
class Task:
    """One scene of a sweep."""

    kind: str
    seed: int
    out: str
    resolution: tuple[int, int]
    time_limit: float


def _success(r: RunRecord) -> tuple[bool, str]:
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
    from .random_scenes import random_scene
    from .robot import Kinematics
    from .run import run_scene
    from .scene import load_scene
    from .views import resolve_views

    out = Path(task.out)
    name = f"{task.kind}_{task.seed:05d}"
    done = out / "runs" / name / "row.json"
    if done.is_file():
        return json.loads(done.read_text())
    path = random_scene(task.kind, task.seed, out / "scenes", task.resolution,
                        time_limit=task.time_limit)
    scene = load_scene(path)
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    chord = float(np.linalg.norm(views.T_initial_desired[:3, 3]))
    rows = []
    for label, strategy in (("planned", "planned"), ("baseline", "ibvs")):
        d = out / "runs" / name / label
        d.mkdir(parents=True, exist_ok=True)
        r = run_scene(scene, kin, views, d, strategy=strategy, video=False,
                      progress=False).record
        write_marker(d, "run")
        ok, why = _success(r)
        length = r.executed_path_length_m
        pe = r.final_pose_error
        m = r.min_margins or Margins()
        rows.append({
            "name": name, "kind": task.kind, "seed": task.seed, "run": label,
            "status": str(r.status), "success": ok, "failure": why,
            "final_error_px": r.final_error_px,
            "pose_error_m": pe.translation_m if pe else None,
            "pose_error_deg": pe.rotation_deg if pe else None,
            "time_to_converge_s": (r.tracking or {}).get("time_to_converge_s") if ok else None,
            "path_length_m": length, "straight_length_m": chord,
            "path_ratio": length / chord if length and chord > 0 else None,
            "planned_length_m": (r.plan or {}).get("path_length_m"),
            "smoothed_path_length_m": (r.tracking or {}).get("smoothed_path_length_m"),
            "max_deviation_m": (r.tracking or {}).get("max_deviation_m"),
            "min_fov_px": m.fov_px, "min_occlusion_gap_px": m.occlusion_gap_px,
            "min_joint_limit_rad": m.joint_limit_rad,
            "planning_time_s": (r.plan or {}).get("planning_time_s"),
            "frames": r.frames, "loop_wall_s": r.loop_wall_time_s})
    write_json(done, rows)
    return json.loads(done.read_text())  # the same plain types as a resumed scene's


def run_sweep(kind: str, n: int, seed: int, out: Path, *, jobs: int = 1,
              resolution: tuple[int, int] = (320, 240), time_limit: float = 30.0,
              dask_address: str | None = None, progress: bool = True) -> dict:
    """Run (or resume) a sweep of ``n`` scenes with seeds ``seed .. seed + n - 1``; write
    ``sweep.csv``, ``summary.json``, ``summary.md`` into ``out`` and return the summary."""
    out = check_output_path(Path(out))
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out):
        write_marker(out, "sweep", list(SWEEP_ENTRIES))
        return _run_sweep(kind, n, seed, out, jobs, resolution, time_limit, dask_address,
                          progress)


def _run_sweep(kind, n, seed, out, jobs, resolution, time_limit, dask_address, progress):
    tasks = [Task(kind, s, str(out), tuple(resolution), time_limit)
             for s in range(seed, seed + n)]
    skipped = sum((out / "runs" / f"{kind}_{t.seed:05d}" / "row.json").is_file() for t in tasks)
    rows: list[dict] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"sweep {kind}", unit="scene")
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
    elif jobs <= 1:
        for t in tasks:
            rows += run_task(t)
            if bar is not None:
                bar.update()
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
            for fut in as_completed([ex.submit(run_task, t) for t in tasks]):
                rows += fut.result()
                if bar is not None:
                    bar.update()
    if bar is not None:
        bar.close()
    rows.sort(key=lambda r: (r["seed"], r["run"] != "planned"))
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        w.writerows(rows)
    summary = summarise(rows, kind, n, seed)
    summary["skipped_finished"] = skipped
    write_json(out / "summary.json", summary)
    (out / "summary.md").write_text(summary_markdown(summary) + "\n")
    return summary


def summarise(rows: list[dict], kind: str, n: int, seed: int) -> dict:
    """Success rate, failures by cause and medians, per strategy."""
    out: dict[str, Any] = {"kind": kind, "n": n, "seed": seed, "runs": {}}
    for label in ("planned", "baseline"):
        rs = [r for r in rows if r["run"] == label]
        ok = [r for r in rs if r["success"]]
        causes: dict[str, int] = {}
        for r in rs:
            if not r["success"]:
                causes[r["failure"]] = causes.get(r["failure"], 0) + 1

        def med(key, sel=ok):
            v = [r[key] for r in sel if r[key] is not None]
            return float(np.median(v)) if v else None

        out["runs"][label] = {
            "scenes": len(rs), "success": len(ok),
            "success_rate": len(ok) / len(rs) if rs else None, "failures": causes,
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
    def f(v, fmt="{:.3g}"):
        return "-" if v is None else fmt.format(v)

    lines = [f"{s['kind']}: {s['n']} random scenes (seeds {s['seed']}..{s['seed'] + s['n'] - 1})",
             "", "| strategy | success | failures by cause | median time to converge (s) | "
             "median path / straight | paths > 2x the straight and planned | "
             "median final pose error (mm) |",
             "|---|---|---|---|---|---|---|"]
    for label, r in s["runs"].items():
        causes = ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "-"
        pe, rate = r["median_pose_error_m"], r["success_rate"]
        lines.append(f"| {label} | {r['success']}/{r['scenes']} "
                     f"({f(100 * rate if rate is not None else None, '{:.0f}')}%) | "
                     f"{causes} | {f(r['median_time_to_converge_s'])} | "
                     f"{f(r['median_path_ratio'])} | {r.get('long_paths', '-')} | "
                     f"{f(1000 * pe if pe is not None else None)} |")
    return "\n".join(lines)
