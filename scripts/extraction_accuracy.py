"""Accuracy and cost of feature extraction on rendered 800 x 600 images vs the analytic
projection through the true K, over random poses near each paper scene's path. Prints the
errors over the detections flagged ok, and the render and detect_targets times per frame
(median, p90 and max, after one untimed warm-up frame).

With sensor models (:mod:`vs_mujoco.perception.sensor`) on the cameras: ``--blur PX``,
``--noise SIGMA`` (grey levels), ``--k1 K1`` (barrel distortion, estimated exactly);
``--boxes-only`` extracts with the colour boxes alone (no blur-aware masks, no undistortion),
to see what those do; ``--true-k`` gives the pipeline the true intrinsics instead of the
scene's estimate.

Example:
    python scripts/extraction_accuracy.py --poses 50
    python scripts/extraction_accuracy.py --poses 20 --blur 1.0 [--boxes-only]
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np

from vs_mujoco.studies.straight_path import poses_between

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def main() -> None:
    import tempfile

    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.perception.extraction import STATUS_OK, ExtractionOptions, detect_targets
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.simulation import Simulation
    from vs_mujoco.studies.robustness import scene_variant

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=50, help="random poses per scene")
    p.add_argument("--blur", type=float, default=0.0, help="camera.blur_px")
    p.add_argument("--noise", type=float, default=0.0, help="camera.image_noise_sigma")
    p.add_argument("--k1", type=float, default=0.0, help="camera.distortion k1")
    p.add_argument("--boxes-only", action="store_true",
                   help="extract with the colour boxes alone")
    p.add_argument("--supersample", type=int, default=None,
                   help="camera.distortion_supersample (with --k1)")
    p.add_argument("--true-k", action="store_true",
                   help="the true intrinsics as the estimate (undistortion with the right K)")
    args = p.parse_args()
    cam = {k: v for k, v in (("blur_px", args.blur), ("image_noise_sigma", args.noise),
                             ("distortion", [args.k1, 0.0, 0.0, 0.0, 0.0]),
                             ("distortion_supersample", args.supersample))
           if v is not None and np.any(v)}
    tmp = Path(tempfile.mkdtemp(prefix="vs_mujoco_accuracy_"))
    for name in ("two_circles", "three_spheres"):
        path = SCENES / f"{name}.toml"
        if cam or args.true_k:
            text = (SCENES / f"{name}.toml").read_text()
            if args.true_k:
                text = re.sub(r"(?m)^intrinsics_estimate\s*=.*\n", "", text)
            path = tmp / f"{name}.toml"
            path.write_text(scene_variant(text, cam, {}) if cam else text)
        scene = load_scene(path)
        intr = scene.camera.intrinsics
        cen, ext, area, n, n_ok, t_r, t_x = [], [], [], 0, 0, [], []
        with Simulation(scene) as sim:
            opts = ExtractionOptions() if args.boxes_only else sim.extraction_options
            # warm-up (first-call costs: lazy imports, render buffers), not timed
            detect_targets(sim.render_camera(), scene.targets, options=opts)
            for q in poses_between(scene, args.poses, 0):
                sim.set_q(q)
                t0 = time.perf_counter()
                img = sim.render_camera()
                t1 = time.perf_counter()
                dets = detect_targets(img, scene.targets, options=opts)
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
        print(f"{name}{' ' + str(cam) if cam else ''}{' (boxes only)' if args.boxes_only else ''}"
              f": {n_ok}/{n} detections ok; over the ok ones (px):")
        for label, v in (("centroid", cen), ("extremes", ext), ("1/m00 rel", area)):
            v = np.array(v)
            if not len(v):
                continue
            print(f"  {label:10s} median {np.median(v):.4f}  p90 {np.percentile(v, 90):.4f}"
                  f"  worst {v.max():.4f}")
        t_r, t_x = 1e3 * np.array(t_r), 1e3 * np.array(t_x)
        print(f"  per frame (ms): render median {np.median(t_r):.1f} max {t_r.max():.1f};"
              f" detect_targets median {np.median(t_x):.2f} p90 {np.percentile(t_x, 90):.2f}"
              f" max {t_x.max():.2f}")


if __name__ == "__main__":
    main()
