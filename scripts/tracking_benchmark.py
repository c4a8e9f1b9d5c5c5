"""The paper's scenes, every strategy, several noise seeds: how the runs end and how the
camera followed its path. Prints markdown; writes out/tracking/*.json.

    python scripts/tracking_benchmark.py [--seeds 10] [--tracking trajectory|segments]
    python scripts/tracking_benchmark.py --time-laws [--joint-fractions 0.8,0.8]

``--time-laws`` runs no loop: per scene, each time law (``controller.time_law``) on the
straight path, its duration, and the joint velocities and accelerations it asks for (IK
along the timed path at 121 instants, finite differences) against the limits.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from vs_mujoco.outputs.jsonio import write_json
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.records import Tracking
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import resolve_views

ROOT = Path(__file__).resolve().parent.parent


def row(rec) -> dict:
    tr = rec.tracking or Tracking()
    m = rec.min_margins
    pe = rec.final_pose_error
    return {"status": str(rec.status), "message": rec.message,
            "time_to_converge_s": tr.time_to_converge_s,
            "raw_m": tr.executed_path_length_m,
            "smoothed_m": tr.smoothed_path_length_m,
            "path_m": tr.path_length_m,
            "max_dev_m": tr.max_deviation_m,
            "end_error_m": tr.estimate_end_error_m,
            "final_px": rec.final_error_px,
            "pose_cm": 100 * pe.translation_m if pe else None,
            "pose_deg": pe.rotation_deg if pe else None,
            "fov_px": m.fov_px if m else None, "gap_px": m.occlusion_gap_px if m else None}


def _min(rows, k):
    return min((r[k] for r in rows if r[k] is not None), default=None)


def fmt(v, f="{:.2f}"):
    return "-" if v is None else f.format(v)


def time_law_table(names: list[str], fractions: tuple[float, float] | None) -> str:
    """The ``--time-laws`` table (see the module docstring)."""
    from vs_mujoco.geometry.path import PolynomialPath
    from vs_mujoco.planning.trajectory import time_law
    lines = ["| scene, law | duration | largest joint velocity / limit | largest joint "
             "acceleration / limit |", "|---|---|---|---|"]
    for name in names:
        scene = load_scene(ROOT / "scenes" / f"{name}.toml")
        kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
        views = resolve_views(scene, kin)
        path = PolynomialPath(views.T_initial_desired)
        for law_name in ("pass", "optimal"):
            cfg = dataclasses.replace(scene.controller, time_law=law_name)
            if fractions is not None:
                cfg = dataclasses.replace(cfg, joint_velocity_fraction=fractions[0],
                                          joint_acceleration_fraction=fractions[1])
            law = time_law(path, cfg, kin, views.T_world_initial, views.q_initial)
            ts = np.linspace(0.0, law.duration, 121)
            q, qs = views.q_initial, []
            for w in np.interp(ts, law.t, law.w):
                q = kin.solve_ik(views.T_world_initial @ path.pose(float(w)), q,
                                 limit_margin=0.0)
                qs.append(q)
            qd = np.gradient(np.array(qs), ts, axis=0)
            qdd = np.gradient(qd, ts, axis=0)
            lines.append(f"| {name}, `{law_name}` | {law.duration:.3f} s | "
                         f"{np.max(np.abs(qd) / kin.v_max):.2f} | "
                         f"{np.max(np.abs(qdd) / kin.a_max):.2f} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="number of noise seeds")
    ap.add_argument("--first-seed", type=int, default=0, help="the first noise seed")
    ap.add_argument("--tracking", choices=("trajectory", "segments"), default=None,
                    help="override controller.tracking (default: the scene's)")
    ap.add_argument("--filter", choices=("none", "alpha_beta"), default=None,
                    help="override controller.feature_filter")
    ap.add_argument("--scenes", default="two_circles,three_spheres")
    ap.add_argument("--strategies", default="planned,ibvs,straight")
    ap.add_argument("--time-laws", action="store_true",
                    help="compare the time laws on the straight paths (no loop)")
    ap.add_argument("--joint-fractions", default=None,
                    help="with --time-laws: joint velocity,acceleration fractions")
    a = ap.parse_args()
    if a.time_laws:
        fr = None if a.joint_fractions is None else tuple(
            float(x) for x in a.joint_fractions.split(","))
        print(time_law_table(a.scenes.split(","), fr))
        return 0
    out = ROOT / "out" / "tracking"
    out.mkdir(parents=True, exist_ok=True)
    allrows = {}
    for name in a.scenes.split(","):
        scene = load_scene(ROOT / "scenes" / f"{name}.toml")
        over = {k: v for k, v in (("tracking", a.tracking), ("feature_filter", a.filter)) if v}
        if over:
            scene = dataclasses.replace(scene, controller=dataclasses.replace(
                scene.controller, **over))
        kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
        views = resolve_views(scene, kin)
        with Simulation(scene) as sim:
            for st in a.strategies.split(","):
                rows = [row(run_pipeline(scene, strategy=st, seed=s, kin=kin, views=views,
                                         sim=sim).record)
                        for s in range(a.first_seed, a.first_seed + a.seeds)]
                allrows[f"{name}/{st}"] = rows
    write_json(out / f"tracking_{a.tracking or 'scene'}_{a.filter or 'scene'}_"
                     f"{a.first_seed}.json", allrows)
    print(f"tracking = {a.tracking or 'the scenes default'}, feature filter = "
          f"{a.filter or 'the scenes default'}; seeds {a.first_seed}-"
          f"{a.first_seed + a.seeds - 1}; "
          "the first seed | median over the seeds (converged runs for times and lengths)\n")
    print("| scene / strategy | converged | time to converge [s] | raw / planned length | "
          "smoothed / planned | max deviation from the path [cm] (its end's error) | "
          "final error [px] | pose error [cm, deg] | min FOV [px] | min sphere gap [px] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for key, rows in allrows.items():
        conv = [r for r in rows if r["status"] == "converged"]

        def med(k, sel=conv, rows=rows):
            v = [r[k] for r in sel if r[k] is not None]
            return float(np.median(v)) if v else None

        def both(k, f="{:.2f}", r0=rows[0]):
            return f"{fmt(r0[k], f)} / {fmt(med(k), f)}"

        def ratio(k, r):
            return r[k] / r["path_m"] if r[k] is not None and r["path_m"] else None

        r0 = rows[0]
        rr = [ratio("raw_m", r) for r in conv]
        sr = [ratio("smoothed_m", r) for r in conv]
        causes = sorted({r["message"].split(": ", 1)[-1][:40] for r in rows
                         if r["status"] != "converged"})
        print(f"| {key} | {len(conv)}/{len(rows)} ({r0['status']} at seed 0"
              + (f"; {'; '.join(causes)}" if causes else "") + ") | "
              f"{both('time_to_converge_s')} | "
              f"{fmt(ratio('raw_m', r0))} / {fmt(np.median(rr) if rr else None)} | "
              f"{fmt(ratio('smoothed_m', r0))} / {fmt(np.median(sr) if sr else None)} | "
              f"{fmt(r0['max_dev_m'] and 100 * r0['max_dev_m'])} "
              f"({fmt(r0['end_error_m'] and 100 * r0['end_error_m'])}) / "
              f"{fmt(med('max_dev_m') and 100 * med('max_dev_m'))} "
              f"({fmt(med('end_error_m', rows) and 100 * med('end_error_m', rows))}) | "
              f"{both('final_px')} | {fmt(r0['pose_cm'])}, {fmt(r0['pose_deg'])} / "
              f"{fmt(med('pose_cm'))}, {fmt(med('pose_deg'))} | "
              f"{fmt(_min(rows, 'fov_px'), '{:.1f}')} | {fmt(_min(rows, 'gap_px'), '{:.1f}')} |")
    print(f"\nwrote {out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
