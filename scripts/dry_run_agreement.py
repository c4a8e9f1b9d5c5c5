"""Does the execution check's dry run agree with the loop? For each family scene given, the
planned run with the check off (what the loop does with the first plan) and the dry run
(:mod:`vs_mujoco.planning.execution_check`) of that plan, settled on the desired view (what the
check does)
and on the path's end (the check's earlier condition; the other two conditions, near the
path's end and no joint held when it ends, apply to both). Prints one row per scene and the table of
agreement; writes the scenes into a temporary folder that is removed afterwards.

    python scripts/dry_run_agreement.py fov:spheres:8742 easy:spheres:8715 ... [--jobs 2]
    python scripts/dry_run_agreement.py --tuning [--jobs 2]

``--tuning`` takes the 20 scenes the dry run's conditions were tuned on (:data:`TUNING`).
Each scene is ``family:kind:seed``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from vs_mujoco.studies.sweep import map_tasks

#: the scenes the dry run's conditions were tuned on
TUNING = (
    "easy:spheres:8215", "easy:spheres:8715", "easy:spheres:8733", "easy:spheres:8744",
    "easy:spheres:8752", "fov:spheres:8218", "fov:spheres:8228", "fov:spheres:8509",
    "fov:spheres:8514", "fov:spheres:8605", "fov:spheres:8654", "fov:spheres:8677",
    "fov:spheres:8742", "rotation:spheres:8523", "rotation:spheres:8626",
    "rotation:spheres:8679", "rotation:circles:8523", "rotation:circles:8727",
    "rotation:circles:8789", "rotation:circles:8793",
)


def agreement(task: tuple[str, str, int, str]) -> dict:
    """The loop's status on the first plan (check off) and the dry run's two verdicts."""
    from dataclasses import replace

    from vs_mujoco.pipeline.run import believed_kinematics, run_pipeline
    from vs_mujoco.planning.execution_check import dry_run
    from vs_mujoco.planning.trajectory import time_law
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views
    from vs_mujoco.studies.families import family_scene

    family, kind, seed, out = task
    scene = load_scene(family_scene(family, kind, seed, Path(out)))
    scene = replace(scene, planner=replace(scene.planner, check_execution=False))
    res = run_pipeline(scene, strategy="planned")
    row: dict = {"name": scene.name, "loop": str(res.record.status),
                 "final_error_px": res.record.final_error_px}
    if res.plan is None or not res.plan.feasible:
        return row
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    kin, views = believed_kinematics(scene, kin, resolve_views(scene, kin))
    law = time_law(res.plan.path, scene.controller, kin, views.T_world_initial,
                   views.q_initial, q_hint=views.q_desired)
    for key, final in (("desired", views.T_world_desired), ("path_end", None)):
        run = dry_run(res.plan.path, law, kin, views.T_world_initial, views.q_initial,
                      scene.controller, T_world_final=final)
        row[key] = {"reached": run.reached, "end_error_mm": 1000 * run.end_error_m,
                    "closest_to_path_end_mm": 1000 * run.closest_to_plan_end_m,
                    "held_at_path_end": list(run.held_at_path_end),
                    "min_smin": run.min_jacobian_smin}
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="*", help="family:kind:seed")
    ap.add_argument("--tuning", action="store_true", help="the 20 tuning scenes")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    names = list(dict.fromkeys(list(a.scenes) + (list(TUNING) if a.tuning else [])))
    if not names:
        ap.error("give scenes as family:kind:seed, or --tuning")
    with tempfile.TemporaryDirectory() as out:
        tasks = []
        for n in names:
            try:
                family, kind, seed = n.split(":")
                tasks.append((family, kind, int(seed), out))
            except ValueError:
                ap.error(f"{n!r}: expected family:kind:seed, e.g. fov:spheres:8742")
        rows = sorted(map_tasks(agreement, tasks, a.jobs), key=lambda r: r["name"])
    print("| scene | loop (check off) | dry run: desired view | dry run: path's end |")
    print("|---|---|---|---|")
    counts: dict[tuple[str, bool, bool], int] = {}
    for r in rows:
        cells = []
        for key in ("desired", "path_end"):
            d = r.get(key)
            cells.append("-" if d is None else (
                f"{'passes' if d['reached'] else 'refuses'} (end {d['end_error_mm']:.1f} mm, "
                f"closest {d['closest_to_path_end_mm']:.1f} mm, held "
                f"{','.join(map(str, d['held_at_path_end'])) or '-'})"))
        print(f"| {r['name']} | {r['loop']} | {cells[0]} | {cells[1]} |")
        if "desired" in r:
            k = (r["loop"], r["desired"]["reached"], r["path_end"]["reached"])
            counts[k] = counts.get(k, 0) + 1
    print("\n| loop | desired view passes | path's end passes | scenes |")
    print("|---|---|---|---|")
    for (loop, d, p), n in sorted(counts.items()):
        print(f"| {loop} | {d} | {p} | {n} |")


if __name__ == "__main__":
    main()
