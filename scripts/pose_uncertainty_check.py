"""The linearised pose covariance against the spread of noisy VVS fits. Prints numbers; writes
nothing.

For each paper scene and noise level: N draws of uniform feature noise of half-width a px on
every feature's pixel length, averaged over ``frames`` images, each fitted by VVS (unit-gain
Gauss-Newton from the true pose to the stationary point, as ``refine`` ends). The twists of the
fits from the true pose are read in two charts: the se(3) logarithm of ``T^-1 T_hat`` (the chart
``pose_uncertainty``'s covariance is defined in) and ``[t, rotvec]`` of the same transform (the
camera-centre offset and the rotation vector). Printed: the largest and smallest eigenvalues of
each chart's sample covariance whitened by the linearised one, and the largest generalised
eigenvalue of each against the covariance of the first-order predictions ``(J^T J)^-1 J^T eps``
of the same draws (1 + the second-order excess along the worst axis, free of sampling spread).

    python scripts/pose_uncertainty_check.py [--draws 2000]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.spatial.transform import Rotation

from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
from vs_mujoco.perception.estimation import pose_uncertainty, servo
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.settings import default_layout
from vs_mujoco.sim.views import resolve_views

ROOT = Path(__file__).resolve().parent.parent
CASES = ((0.5, 2), (1.0, 1), (2.0, 2))  # (a px, frames)


def se3_log(D: np.ndarray) -> np.ndarray:
    """[v, omega] (6,) with ``D = exp(twist)``, by the matrix logarithm."""
    X = scipy.linalg.logm(D).real
    return np.array([X[0, 3], X[1, 3], X[2, 3], X[2, 1], X[0, 2], X[1, 0]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=2000)
    args = ap.parse_args()
    print("scene        a px frames | chart      whitened eig min..max | excess vs first order")
    for name in ("two_circles", "three_spheres"):
        scene = load_scene(ROOT / "scenes" / f"{name}.toml")
        views = resolve_views(scene)
        model = targets_in_frame(scene.targets, views.T_world_initial)
        lay, intr, T = default_layout(model), scene.camera.intrinsics, views.T_initial_desired
        s_true, L = stacked_features(project_targets(model, T), lay)
        J = lay.pixel_length_jacobian(s_true, intr) @ L
        A = np.linalg.solve(J.T @ J, J.T)
        ell0 = lay.pixel_lengths(lay.to_pixels(s_true, intr))
        cfg = dataclasses.replace(scene.estimation, restarts=0, threshold_px=1e3)
        for a, frames in CASES:
            rng = np.random.default_rng(5)
            W = np.linalg.inv(np.linalg.cholesky(
                pose_uncertainty(model, T, lay, intr, a, frames).covariance))
            lin, log, trv = [], [], []
            for _ in range(args.draws):
                eps = rng.uniform(-a, a, (frames, lay.size)).mean(axis=0)
                s = lay.to_normalised(lay.from_pixel_lengths(ell0 + eps), intr)
                D = invert_transform(T) @ servo(model, s, lay, intr, cfg, T).T
                lin.append(A @ eps)
                log.append(se3_log(D))
                trv.append(np.concatenate([D[:3, 3],
                                           Rotation.from_matrix(D[:3, :3]).as_rotvec()]))
            C_lin = np.cov(np.array(lin).T)
            for chart, X in (("se3 log", log), ("t, rotvec", trv)):
                C = np.cov(np.array(X).T)
                ev = np.linalg.eigvalsh(W @ C @ W.T)
                gen = scipy.linalg.eigh(C, C_lin, eigvals_only=True)[-1]
                print(f"{name:13s} {a:4.2f} {frames:5d} | {chart:10s} {ev[0]:.3f}..{ev[-1]:.3f}"
                      f"              | {gen:.3f}")


if __name__ == "__main__":
    main()
