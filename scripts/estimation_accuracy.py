"""VVS accuracy and convergence domain. Prints numbers; writes nothing.

1. Noiseless rendered features, true K, both paper scenes: the error of the estimate.
2. The paper's conditions (uniform +-1 px feature noise, the scene's estimated K): the error
   over N seeds (median and worst), next to the paper's Sect. 5 numbers.
3. Convergence domain: random displacements of each scene's targets (rotation up to 90 deg,
   translation up to 50 cm, targets inside the image at both ends; analytic features, true
   K): the share that converges to the true pose from F0 alone (the paper's method) and with
   the restarts.

    python scripts/estimation_accuracy.py [--seeds 20] [--displacements 100]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import EstimationError, ProjectionError
from vs_mujoco.geometry.features import add_uniform_noise
from vs_mujoco.geometry.frames import make_transform, pose_error
from vs_mujoco.geometry.targets import (
    fov_margin_px,
    project_targets,
    stacked_features,
    targets_in_frame,
)
from vs_mujoco.perception.estimation import estimate_displacement
from vs_mujoco.perception.extraction import detect_targets, measured_features
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.settings import default_layout
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import resolve_views

ROOT = Path(__file__).resolve().parent.parent
# the paper's Sect. 5 reports, for its noisy estimate: (r, t [cm]) -- the truth is not given
PAPER = {"two_circles": ("r = (0.2630, 0.6949, -0.5228), t = (-34.9791, 10.0063, 3.9968) cm"),
         "three_spheres": ("r = (0.0087, 0.8442, -0.5209), t = (-20.0225, 7.0415, 18.1116) cm")}


def fmt(dt, dr):
    return f"{100 * dt:7.3f} cm ({dt:.5f} m), {np.rad2deg(dr):6.3f} deg"


def accuracy(scene_name: str, seeds: int) -> None:
    scene = load_scene(ROOT / "scenes" / f"{scene_name}.toml")
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    lay = default_layout(model)
    with Simulation(scene) as sim:
        sim.set_q(views.q_desired)
        dets = detect_targets(sim.render_camera(), scene.targets)
    T_true = views.T_initial_desired
    for label, intr in (("true K", scene.camera.intrinsics),
                        ("estimated K", scene.camera.intrinsics_estimate)):
        s = measured_features(dets, lay, intr)
        est = estimate_displacement(model, s, lay, intr, scene.estimation)
        print(f"  noiseless, {label:12s}: {fmt(*pose_error(est.T, T_true))}, "
              f"{est.best.iterations} it, residual {est.best.residual_px:.3f} px")
    intr = scene.camera.intrinsics_estimate
    s0 = measured_features(dets, lay, intr)
    errs, its, fails = [], [], 0
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        s = add_uniform_noise(s0, lay, intr, 1.0, rng)
        try:
            est = estimate_displacement(model, s, lay, intr, scene.estimation, rng)
        except EstimationError:
            fails += 1
            continue
        errs.append(pose_error(est.T, T_true))
        its.append(est.best.iterations)
    e = np.array(errs)
    print(f"  +-1 px noise, estimated K, {seeds} seeds ({fails} failed):")
    print(f"    median {fmt(*np.median(e, axis=0))}")
    print(f"    worst  {fmt(e[:, 0].max(), e[:, 1].max())}  (iterations median "
          f"{int(np.median(its))})")
    print(f"    paper: the scene's desired pose is the paper's estimate, {PAPER[scene_name]}; "
          "the paper does not state its error against the truth")


def convergence(scene_name: str, n: int, rng: np.random.Generator) -> None:
    scene = load_scene(ROOT / "scenes" / f"{scene_name}.toml")
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    lay = default_layout(model)
    intr = scene.camera.intrinsics
    cfg0 = dataclasses.replace(scene.estimation, restarts=0)
    ok0 = ok = amb = 0
    t0 = time.perf_counter()
    done = 0
    while done < n:
        rv = rng.normal(size=3)
        rv *= rng.uniform(0, np.pi / 2) / np.linalg.norm(rv)
        d = rng.normal(size=3)
        d *= rng.uniform(0, 0.5) / np.linalg.norm(d)
        T = make_transform(Rotation.from_rotvec(rv).as_matrix(), d)
        try:
            projs = project_targets(model, T)
        except ProjectionError:
            continue
        if min(fov_margin_px(p, intr) for p in projs) < 0:
            continue
        done += 1
        s, _ = stacked_features(projs, lay)
        for cfg in (cfg0, scene.estimation):
            try:
                est = estimate_displacement(model, s, lay, intr, cfg, rng)
            except EstimationError:
                continue
            good = max(pose_error(est.T, T)[0] / 1e-3, np.rad2deg(pose_error(est.T, T)[1]) /
                       0.1) < 1
            if cfg is cfg0:
                ok0 += good
            else:
                ok += good
                amb += est.ambiguous
    wall = time.perf_counter() - t0
    print(f"  {n} random displacements (<= 90 deg, <= 50 cm, in view at both ends), "
          f"analytic features, true K:")
    print(f"    converged to the truth (1 mm, 0.1 deg): from F0 only {ok0}/{n} "
          f"({100 * ok0 / n:.0f}%), with {scene.estimation.restarts} restarts {ok}/{n} "
          f"({100 * ok / n:.0f}%); flagged ambiguous {amb}; {wall:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--displacements", type=int, default=100)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    for name in ("two_circles", "three_spheres"):
        print(name)
        accuracy(name, a.seeds)
        convergence(name, a.displacements, rng)


if __name__ == "__main__":
    main()
