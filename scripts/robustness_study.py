"""The robustness study: each feature set (the paper's extremes / 1/m00, and Table
1's moments) under each sensor imperfection at several levels, planned and classical IBVS,
on the same scenes.

    python scripts/robustness_study.py [--quick] [--out DIR] [--jobs 2] [--per-family 3]

Scenes: the quick scene, and ``--per-family`` scenes (seeds from ``--seed``, 9000 by
default: seeds no tuning used) of each hard family that exists (fov, occlusion, rotation
spheres, rotation circles), 320 x 240; without ``--quick`` also the paper's two scenes as
they are (800 x 600). ``--quick``: the quick scene, two rotation-circles and two occlusion
scenes, and one level per imperfection besides none (under 10 minutes on two cores).

Resumable: a run whose row exists is not run again (see :mod:`vs_mujoco.studies.robustness`). Writes
``study.json``, ``study.md`` and ``robustness.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the hard families and kinds of vs_mujoco.studies.families used by the study
FAMILIES = (("fov", "spheres"), ("occlusion", "spheres"), ("rotation", "spheres"),
            ("rotation", "circles"))
QUICK_FAMILIES = (("rotation", "circles"), ("occlusion", "spheres"))
ENTRIES = ["scenes", "runs", "base_scenes", "study.json", "study.md", "robustness.png"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer scenes and levels (< 10 min)")
    ap.add_argument("--out", default="out/robustness")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--per-family", type=int, default=2, help="scenes per family and kind")
    ap.add_argument("--seed", type=int, default=9000, help="first family seed")
    ap.add_argument("--only", nargs="*", help="imperfections to run (default: all)")
    a = ap.parse_args()

    from vs_mujoco.exceptions import OutputError
    from vs_mujoco.outputs.outdir import check_output_path
    from vs_mujoco.servo.signals import Interrupted, handling_signals
    from vs_mujoco.studies.robustness import IMPERFECTIONS

    if a.only and (bad := [x for x in a.only if x not in IMPERFECTIONS]):
        print(f"error: --only: unknown imperfection(s) {bad}; known: {', '.join(IMPERFECTIONS)}",
              file=sys.stderr)
        return 2
    try:
        out = check_output_path(Path(a.out))
    except OutputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        with handling_signals():
            return _study(a, out, t0)
    except (Interrupted, KeyboardInterrupt) as e:
        n = len(list((out / "runs").rglob("*.json"))) if (out / "runs").is_dir() else 0
        print(f"interrupted ({e}): {n} finished runs are kept in {out}/runs; run the same "
              "command again to resume", file=sys.stderr)
        return e.exit_code if isinstance(e, Interrupted) else 130


def _study(a, out: Path, t0: float) -> int:
    """Generate the scenes, run every cell (resuming), write the tables and the figure."""
    from vs_mujoco.exceptions import SceneError
    from vs_mujoco.outputs.atomic import write_text
    from vs_mujoco.outputs.jsonio import write_json
    from vs_mujoco.outputs.outdir import FolderLock, write_marker
    from vs_mujoco.studies.families import family_scene
    from vs_mujoco.studies.robustness import (
        FEATURE_CHOICES,
        STRATEGIES,
        RunTask,
        conditions,
        run_tasks,
        study_figure,
        study_markdown,
        summarise,
    )

    with FolderLock(out):
        write_marker(out, "robustness_study", ENTRIES)
        scenes: dict[str, str] = {"quick": (ROOT / "scenes" / "quick.toml").read_text()}
        if not a.quick:
            for name in ("two_circles", "three_spheres"):
                scenes[name] = (ROOT / "scenes" / f"{name}.toml").read_text()
        base = out / "base_scenes"
        for family, kind in QUICK_FAMILIES if a.quick else FAMILIES:
            n = 2 if a.quick else a.per_family
            for seed in range(a.seed, a.seed + n):
                try:
                    p = family_scene(family, kind, seed, base)
                except SceneError as e:
                    print(f"no {family} {kind} scene for seed {seed}: {e}", flush=True)
                    continue
                scenes[p.stem] = p.read_text()
        conds = conditions(a.quick, a.only)
        tasks = [RunTask(str(out), name, text, c, fs, st) for name, text in scenes.items()
                 for c in conds for fs in FEATURE_CHOICES for st, _ in STRATEGIES]
        print(f"{len(scenes)} scenes ({', '.join(scenes)}), {len(conds)} conditions, "
              f"{len(FEATURE_CHOICES)} feature sets, {len(STRATEGIES)} strategies: "
              f"{len(tasks)} runs, {a.jobs} jobs", flush=True)
        state = {"n": 0, "t": time.perf_counter()}

        def done(row: dict) -> None:
            state["n"] += 1
            if time.perf_counter() - state["t"] > 20 or state["n"] == len(tasks):
                state["t"] = time.perf_counter()
                print(f"  {state['n']}/{len(tasks)} runs, {time.perf_counter() - t0:.0f} s",
                      flush=True)

        rows = run_tasks(tasks, a.jobs, done)
        rows.sort(key=lambda r: (r["scene"], r["imperfection"], r["level"], r["features"],
                                 r["strategy"]))
        summary = summarise(rows)
        wall = time.perf_counter() - t0
        write_json(out / "study.json", {"quick": a.quick, "scenes": list(scenes),
                                        "wall_time_s": wall, "jobs": a.jobs,
                                        "summary": summary, "rows": rows})
        md = study_markdown(summary, list(scenes))
        write_text(out / "study.md", md + f"\nWall time {wall:.0f} s with {a.jobs} jobs.\n")
        study_figure(summary, out / "robustness.png",
                     f"robustness: {len(scenes)} scenes, {len(rows)} runs"
                     f"{' (quick)' if a.quick else ''}")
    print(md)
    print(f"wall time {wall:.0f} s; wrote {out}/study.json, study.md, robustness.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
