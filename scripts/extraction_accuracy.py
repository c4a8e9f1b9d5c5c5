"""Accuracy and cost of feature extraction on rendered 800 x 600 images vs the analytic
projection through the true K, over random poses near each paper scene's path. Prints the
errors over the detections flagged ok, and the render and detect_targets times per frame
(median, p90 and max, after one untimed warm-up frame).

Example:
    python scripts/extraction_accuracy.py --poses 50
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vs_mujoco.analysis import poses_between

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def main() -> None:
    from vs_mujoco.extraction import STATUS_OK, detect_targets
    from vs_mujoco.scene import load_scene
    from vs_mujoco.simulation import Simulation
    from vs_mujoco.targets import project_targets

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=50, help="random poses per scene")
    args = p.parse_args()
    for name in ("two_circles", "three_spheres"):
        scene = load_scene(SCENES / f"{name}.toml")
        intr = scene.camera.intrinsics
        cen, ext, area, n, n_ok, t_r, t_x = [], [], [], 0, 0, [], []
        with Simulation(scene) as sim:
            # warm-up (first-call costs: lazy imports, render buffers), not timed
            detect_targets(sim.render_camera(), scene.targets)
            for q in poses_between(scene, args.poses, 0):
                sim.set_q(q)
                t0 = time.perf_counter()
                img = sim.render_camera()
                t1 = time.perf_counter()
                dets = detect_targets(img, scene.targets)
                t2 = time.perf_counter()
                t_r.append(t1 - t0)
                t_x.append(t2 - t1)
                for d, pr in zip(dets, project_targets(scene.targets, sim.camera_pose()),
                                 strict=True):
                    n += 1
                    if d.status != STATUS_OK:
                        continue
                    n_ok += 1
                    et, e = pr.ellipse.to_pixels(intr), d.ellipse_px
                    cen.append(np.hypot(e.xc - et.xc, e.yc - et.yc))
                    ext.append(np.abs(np.subtract(e.extremes, et.extremes)).max())
                    area.append(abs(et.m00 / e.m00 - 1))
        print(f"{name}: {n_ok}/{n} detections ok; over the ok ones (px):")
        for label, v in (("centroid", cen), ("extremes", ext), ("1/m00 rel", area)):
            v = np.array(v)
            print(f"  {label:10s} median {np.median(v):.4f}  p90 {np.percentile(v, 90):.4f}"
                  f"  worst {v.max():.4f}")
        t_r, t_x = 1e3 * np.array(t_r), 1e3 * np.array(t_x)
        print(f"  per frame (ms): render median {np.median(t_r):.1f} max {t_r.max():.1f};"
              f" detect_targets median {np.median(t_x):.2f} p90 {np.percentile(t_x, 90):.2f}"
              f" max {t_x.max():.2f}")


if __name__ == "__main__":
    main()
