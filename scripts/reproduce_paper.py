"""Reproduce one of the paper's scenarios (Sect. 5): the planned run, classical IBVS
(baseline) and the unplanned straight camera path, the paper's figure types, and the paper's
numbers next to this project's.

    python scripts/reproduce_paper.py two_circles   [--out out/paper] [--docs]
    python scripts/reproduce_paper.py three_spheres [--out out/paper] [--docs]

Writes ``OUT/<scene>/{planned,baseline,straight}/`` (result.json, trajectory.npz, plan.json,
estimate.json, video.mp4, figures/) and ``OUT/<scene>/compare.{json,png}``, and prints the
comparison. ``--docs`` also copies the documentation's images into ``docs/`` (a video frame and the
main figures, shrunk).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from vs_mujoco.outputs.outdir import OutputFolder
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.compare import compare_runs, format_table

ROOT = Path(__file__).resolve().parent.parent
#: What the paper reports (Sect. 5; r is the rotation vector, t in cm).
PAPER = {
    "two_circles": {"r": (0.2630, 0.6949, -0.5228), "t_cm": (-34.9791, 10.0063, 3.9968),
                    "path_length_cm": 36.6011, "segment_length_cm": 0.2, "num_seg": 183,
                    "claims": ["straight path: the circles leave the image (Fig. 5b)",
                               "planned straight-line path keeps both circles in view (Fig. 5c)"]},
    "three_spheres": {"r": (0.0087, 0.8442, -0.5209), "t_cm": (-20.0225, 7.0415, 18.1116),
                      "path_length_cm": 36.1924, "segment_length_cm": 1.4477, "num_seg": 25,
                      "claims": ["straight path: the sphere images occlude (Fig. 8b)",
                                 "planned path: no occlusion, all in view (Fig. 8c)"]},
}


def vec(v, f="{:8.4f}"):
    return "(" + ", ".join(f.format(x) for x in v) + ")"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", choices=sorted(PAPER))
    ap.add_argument("--out", default="out/paper")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--docs", action="store_true",
                    help="refresh the documentation's images in docs/")
    a = ap.parse_args()
    scene = load_scene(ROOT / "scenes" / f"{a.scene}.toml")
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    # an output folder as the CLI's: it replaces only what vs-mujoco wrote there
    with OutputFolder(Path(a.out) / a.scene, "reproduce_paper", scene.path,
                      keep_on_error=True) as folder:
        rows = compare_runs(scene, kin, views, folder.tmp, seed=a.seed,
                            progress=sys.stderr.isatty())
    out = folder.out
    print(format_table(rows))
    pl = json.loads((out / "planned" / "result.json").read_text())
    plan = json.loads((out / "planned" / "plan.json").read_text())
    p = PAPER[a.scene]
    est = pl["estimate"]
    print(f"\n{a.scene}: the paper vs this project (machine: see the documentation)")
    e, t = est["estimated"], est["true"]
    print(f"  estimated r [rad]   paper {vec(p['r'])}   here {vec(e['rotation_vector'])}"
          f"   (true here {vec(t['rotation_vector'])})")
    print(f"  estimated t [cm]    paper {vec(p['t_cm'])}   here {vec(e['translation_cm'])}"
          f"   (true here {vec(t['translation_cm'])})")
    print(f"  estimate error here: {100 * est['difference']['translation_error_m']:.2f} cm, "
          f"{est['difference']['rotation_error_deg']:.2f} deg (noise +-{est['noise_px']} px)")
    print(f"  path_length [cm]    paper {p['path_length_cm']:.4f}   here "
          f"{100 * plan['path_length_m']:.4f}")
    print(f"  segment_length [cm] paper {p['segment_length_cm']}   here "
          f"{100 * scene.planner.segment_length:.4f}; num_seg paper {p['num_seg']}, here "
          f"{plan['num_seg']}")
    st = plan["straight"]
    ok = "feasible" if st["feasible"] else "violated"
    print(f"  straight path: g* = {st['g_star']:.3f} ({ok}); planned: g* = "
          f"{plan['g_star']:.3f}, feasible {plan['feasible']}")
    for c in p["claims"]:
        print(f"  paper: {c}")
    if a.docs:
        _docs(a.scene, out)


def _docs(name: str, out: Path) -> None:
    import imageio.v3 as iio

    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    for src, dst in ((out / "planned" / "figures" / "plan_image.png", f"{name}_plan_image.png"),
                     (out / "planned" / "figures" / "vvs_pose.png", f"{name}_vvs_pose.png"),
                     (out / "planned" / "figures" / "plan_path_3d.png", f"{name}_plan_3d.png"),
                     (out / "compare.png", f"{name}_compare.png")):
        shutil.copy(src, docs / dst)
    frames = iio.imread(out / "planned" / "video.mp4")
    iio.imwrite(docs / f"{name}_video_frame.png", frames[len(frames) // 3])
    print(f"  docs: wrote docs/{name}_*.png (video frame {len(frames) // 3} of {len(frames)})")


if __name__ == "__main__":
    np.set_printoptions(precision=4, suppress=True)
    main()
