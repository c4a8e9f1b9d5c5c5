"""What the execution check (``planner.check_execution``,
:mod:`vs_mujoco.planning.execution_check`) changes
on a finished family sweep: every scene's planned run again with the check set by ``--check``,
against the sweep's own planned run (made with the scene files' setting: the default, on), and for
each scene that changed, where its rerun ended (final pose error) and how far its VVS
estimate was from the true displacement.

    python scripts/execution_check.py --sweeps out/families [--check off] [--jobs 2] [--out DIR]

``--sweeps`` is a folder of ``scripts/hard_scenes.py`` (one ``vs-mujoco sweep`` folder per
family and kind, each with its ``scenes/`` and ``runs/``). The scene files are run as they are,
with only ``planner.check_execution`` set, so a scene whose plans all pass the dry run gives
the sweep's run again. Writes ``execution_check.json`` (one row per scene: both statuses and
causes, the rerun plan's notes) into ``--out`` (default ``<sweeps>/execution_check``) and
prints the table per family and kind.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from vs_mujoco.servo.records import Tracking
from vs_mujoco.studies.sweep import map_tasks


def check_scene(task: tuple[str, str, bool]) -> dict:
    """Run one scene file ``task[0]``'s planned strategy with ``planner.check_execution`` set
    to ``task[2]``; compare with the sweep's planned row ``task[1]`` (row.json)."""
    from vs_mujoco.exceptions import SceneError
    from vs_mujoco.pipeline.run import run_pipeline
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.studies.sweep import run_success

    scene_file, row_file, check = task
    rows = json.loads(Path(row_file).read_text())
    off = next(r for r in rows if r["run"] == "planned")  # the sweep's
    row = {"name": off["name"], "family": off["family"], "kind": off["kind"],
           "check_execution": check,
           "sweep_success": off["success"], "sweep_failure": off["failure"]}
    try:
        scene = load_scene(scene_file)
    except SceneError as e:  # e.g. a file this version's loader refuses: no run, said so
        return {**row, "rerun_success": False, "rerun_failure": "scene_error",
                "rerun_status": "scene_error", "rerun_message": str(e), "rerun_notes": [],
                "rerun_time_to_converge_s": None, "rerun_pose_error_m": None,
                "rerun_pose_error_deg": None, "estimate_error_m": None}
    scene = replace(scene, planner=replace(scene.planner, check_execution=check))
    rec = run_pipeline(scene, strategy="planned").record
    ok, why = run_success(rec)
    return {**row, "rerun_success": ok, "rerun_failure": why, "rerun_status": str(rec.status),
            "rerun_message": rec.message,
            "rerun_notes": list(rec.plan.notes) if rec.plan else [],
            "rerun_time_to_converge_s": (rec.tracking or Tracking()).time_to_converge_s
            if ok else None,
            # where the run ended (a run succeeds on its image: a nearly ambiguous one can
            # converge at another pose) and how far the VVS estimate was from the truth
            "rerun_pose_error_m": pe.translation_m if (pe := rec.final_pose_error) else None,
            "rerun_pose_error_deg": pe.rotation_deg if pe else None,
            "estimate_error_m": rec.estimate.error[0] if rec.estimate else None}


def table(rows: list[dict], check: bool) -> str:
    c = "on" if check else "off"
    lines = ["| family | sweep: success | sweep: timeouts | sweep: infeasible_plan | "
             f"check {c}: success | check {c}: timeouts | check {c}: infeasible_plan | "
             "scenes that changed |", "|---|---|---|---|---|---|---|---|"]
    for fam in sorted({(r["family"], r["kind"]) for r in rows}):
        rs = [r for r in rows if (r["family"], r["kind"]) == fam]
        changed = [f"{r['name']} ({r['sweep_failure'] or 'converged'} -> "
                   f"{r['rerun_failure'] or 'converged'})" for r in rs
                   if (r["sweep_success"], r["sweep_failure"])
                   != (r["rerun_success"], r["rerun_failure"])]
        lines.append(f"| {fam[0]} {fam[1]} | " + " | ".join(
            [f"{sum(r[f'{w}_success'] for r in rs)}/{len(rs)} | "
             + " | ".join(str(sum(r[f"{w}_failure"] == f for r in rs))
                          for f in ("timeout", "infeasible_plan"))
             for w in ("sweep", "rerun")]) + f" | {', '.join(changed) or '-'} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweeps", required=True, help="a scripts/hard_scenes.py output folder")
    ap.add_argument("--check", choices=("on", "off"), default="on",
                    help="planner.check_execution in the reruns (default on)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None, help="default <sweeps>/execution_check")
    a = ap.parse_args()
    sweeps = Path(a.sweeps)
    check = a.check == "on"
    tasks = sorted((str(s), str(sweeps / d.name / "runs" / s.stem / "row.json"), check)
                   for d in sweeps.iterdir() if (d / "runs").is_dir()
                   for s in (d / "scenes").glob("*.toml")
                   if (d / "runs" / s.stem / "row.json").is_file())
    if not tasks:
        print(f"error: no finished sweep scene (scenes/*.toml with runs/*/row.json) under "
              f"{sweeps}; run scripts/hard_scenes.py --out {sweeps} first", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else sweeps / "execution_check"
    target = out / "execution_check.json"
    if out.is_file() or (out.is_dir() and any(p != target for p in out.iterdir())):
        print(f"error: {out} holds files this script did not write; choose another --out",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = sorted(map_tasks(check_scene, tasks, a.jobs), key=lambda r: r["name"])
    out.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(rows, indent=1) + "\n")
    print(table(rows, check))
    changed = [r for r in rows if (r["sweep_success"], r["sweep_failure"])
               != (r["rerun_success"], r["rerun_failure"])]
    if changed:
        print("\n| scene | rerun | final pose error | VVS estimate's error |\n|---|---|---|---|")
    for r in changed:
        pe, est = r["rerun_pose_error_m"], r["estimate_error_m"]
        print(f"| {r['name']} | {r['rerun_status']} | "
              + ("-" if pe is None else f"{100 * pe:.1f} cm, {r['rerun_pose_error_deg']:.1f} deg")
              + " | " + ("-" if est is None else f"{100 * est:.1f} cm") + " |")
    print(f"{len(rows)} scenes in {time.perf_counter() - t0:.0f} s with {a.jobs} jobs; "
          f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
