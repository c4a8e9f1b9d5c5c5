"""The run record's evaluation fields, computed after the loop from what it logged.

The loop logs, per frame, the true camera pose and the measured ellipses (pixels); the ground
truth features and the measured margins are for evaluation only and are computed here, over
all frames at once, off the loop's critical path:

* :func:`fov_margins_px`: the smallest distance of a measured ellipse's extremes to the image
  border, per frame (vectorised over frames and targets);
* :func:`sphere_gaps_px`: the smallest signed gap between measured sphere images, per frame
  (vectorised over frames; the same sampling as :func:`vs_mujoco.projection.ellipse_gap_px`);
* :func:`true_features_px`: the analytic features from the true pose and the true K.

Ellipse arrays are (N, M, 5) ``[xc, yc, mu20, mu11, mu02]`` in pixels (N frames, M targets),
NaN where a target has no fitted ellipse.
"""

from __future__ import annotations

import numpy as np

from .camera import Intrinsics
from .exceptions import ProjectionError
from .features import FeatureLayout
from .targets import project_targets, stacked_features

__all__ = ["GAP_SAMPLES", "ellipse_rows", "fov_margins_px", "sphere_gaps_px",
           "true_features_px"]

#: outline samples per ellipse of the sphere-gap test (as the loop always used).
GAP_SAMPLES = 90


def ellipse_rows(detections) -> np.ndarray:
    """(M, 5) ``[xc, yc, mu20, mu11, mu02]`` [px] of each detection's ellipse (NaN: none)."""
    out = np.full((len(detections), 5), np.nan)
    for i, d in enumerate(detections):
        e = d.ellipse_px
        if e is not None:
            out[i] = (e.xc, e.yc, e.mu20, e.mu11, e.mu02)
    return out


def fov_margins_px(ellipses: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(N,) smallest distance [px] from a measured ellipse's extremes (eq. 14) to the outer
    pixel edges of ``intr``'s image, over the targets that have one (< 0: cut; NaN: none)."""
    E = np.asarray(ellipses, dtype=float)
    sx, sy = np.sqrt(E[..., 2]), np.sqrt(E[..., 4])
    m = np.minimum.reduce([E[..., 0] - sx + 0.5, intr.width - 0.5 - (E[..., 0] + sx),
                           E[..., 1] - sy + 0.5, intr.height - 0.5 - (E[..., 1] + sy)])
    m = np.where(np.isnan(E[..., 0]), np.inf, m)
    out = np.min(m, axis=-1) if m.shape[-1] else np.full(m.shape[:-1], np.inf)
    return np.where(np.isinf(out), np.nan, out)


def _boundary(E: np.ndarray, n: int) -> np.ndarray:
    """(K, n, 2) outline samples of K ellipses (as Ellipse.boundary)."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    M = np.stack([np.stack([E[:, 2], E[:, 3]], -1), np.stack([E[:, 3], E[:, 4]], -1)], -2)
    L = np.linalg.cholesky(M)
    u = np.stack([np.cos(t), np.sin(t)], -1)
    return E[:, None, :2] + np.einsum("nj,kij->kni", u, L)


def _inside_depth(b: np.ndarray, E: np.ndarray) -> np.ndarray:
    """(K, n) how far each sample of b lies inside ellipse E (< 0: outside), in px."""
    d = b - E[:, None, :2]
    M = np.stack([np.stack([E[:, 2], E[:, 3]], -1), np.stack([E[:, 3], E[:, 4]], -1)], -2)
    rho = np.sqrt(np.einsum("kni,kij,knj->kn", d, np.linalg.inv(M), d))
    return (1.0 - rho) * np.linalg.norm(d, axis=-1) / np.maximum(rho, 1e-12)


def _pair_gaps(E1: np.ndarray, E2: np.ndarray, n: int) -> np.ndarray:
    """(K,) signed gaps of K ellipse pairs (all finite), as ellipse_gap_px."""
    b1, b2 = _boundary(E1, n), _boundary(E2, n)
    pen = np.maximum(_inside_depth(b1, E2).max(axis=1), _inside_depth(b2, E1).max(axis=1))
    dist = np.min(np.linalg.norm(b1[:, :, None, :] - b2[:, None, :, :], axis=-1), axis=(1, 2))
    return np.where(pen > 0, -pen, dist)


def sphere_gaps_px(ellipses: np.ndarray, kinds: list[str], n: int = GAP_SAMPLES) -> np.ndarray:
    """(N,) smallest signed gap [px] between the measured images of two spheres per frame
    (over the spheres that have an ellipse; NaN with fewer than two)."""
    E = np.asarray(ellipses, dtype=float)
    N = E.shape[0]
    sph = [i for i, k in enumerate(kinds) if k == "sphere"]
    out = np.full(N, np.inf)
    for ia in range(len(sph)):
        for ib in range(ia):
            a, b = sph[ia], sph[ib]
            ok = ~(np.isnan(E[:, a, 0]) | np.isnan(E[:, b, 0]))
            if np.any(ok):
                out[ok] = np.minimum(out[ok], _pair_gaps(E[ok, a], E[ok, b], n))
    return np.where(np.isinf(out), np.nan, out)


def true_features_px(T_world_camera: np.ndarray, targets, layout: FeatureLayout,
                     intr: Intrinsics) -> np.ndarray:
    """(N, F) analytic features [px] from the true camera poses (N, 4, 4) and the true K;
    NaN rows where a target cannot be projected."""
    out = np.full((len(T_world_camera), layout.size), np.nan)
    for k, T in enumerate(T_world_camera):
        try:
            s, _ = stacked_features(project_targets(targets, T), layout)
        except ProjectionError:
            continue
        out[k] = layout.to_pixels(s, intr)
    return out
