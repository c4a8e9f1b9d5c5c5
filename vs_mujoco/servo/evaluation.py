"""The run record's evaluation fields, computed after the loop from what it logged.

The loop logs, per frame, the true camera pose and the measured ellipses (pixels); the ground
truth features and the measured margins are for evaluation only and are computed here, over
all frames at once, off the loop's critical path:

* :func:`fov_margins_px`: the smallest distance of a measured ellipse's extremes to the image
  border, per frame (vectorised over frames and targets);
* :func:`sphere_gaps_px`: the smallest signed gap between measured sphere images, per frame
  (vectorised over frames: :func:`vs_mujoco.geometry.projection.ellipse_gaps_px`);
* :func:`true_features_px`: the analytic features from the true pose and the true K;
* :func:`evaluation_fields`: the :data:`EVALUATION_FIELDS` of a record, from the above and the
  camera Jacobian at the logged joints.

:func:`measured_margins` is the per-frame reference of the two margins, and
:func:`largest_semi_axis_px` the largest semi-axis among the measured ellipses.

Ellipse arrays are (N, M, 5) ``[xc, yc, mu20, mu11, mu02]`` in pixels (N frames, M targets),
NaN where a target has no fitted ellipse.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.projection import smallest_gaps_px
from vs_mujoco.geometry.targets import ellipse_margin_px, project_targets, stacked_features
from vs_mujoco.perception.extraction import Detection
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.robot import Kinematics

__all__ = ["EVALUATION_FIELDS", "ellipse_rows", "evaluation_fields", "fov_margins_px",
           "largest_semi_axis_px", "measured_margins", "sphere_gaps_px", "true_features_px"]

#: record fields computed after the loop from the logged poses and ellipses (evaluation).
EVALUATION_FIELDS = ("features_true_px", "fov_margin_px", "occlusion_gap_px", "jacobian_smin")


def ellipse_rows(detections: Sequence[Detection]) -> np.ndarray:
    """(M, 5) ``[xc, yc, mu20, mu11, mu02]`` [px] of each detection's ellipse (NaN: none)."""
    out = np.full((len(detections), 5), np.nan)
    for i, d in enumerate(detections):
        if d.ellipse_px is not None:
            out[i] = d.ellipse_px.row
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


def sphere_gaps_px(ellipses: np.ndarray, kinds: list[str]) -> np.ndarray:
    """(N,) smallest signed gap [px] between the measured images of two spheres per frame
    (over the spheres that have an ellipse; NaN with fewer than two)."""
    E = np.asarray(ellipses, dtype=float)
    out = smallest_gaps_px(E[:, [i for i, k in enumerate(kinds) if k == "sphere"]])
    return np.where(np.isinf(out), np.nan, out)


def true_features_px(T_world_camera: np.ndarray, targets: tuple[Target, ...] | list[Target],
                     layout: FeatureLayout,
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


def evaluation_fields(record: dict[str, np.ndarray], scene: Scene, layout: FeatureLayout,
                      kin: Kinematics) -> dict[str, np.ndarray]:
    """The :data:`EVALUATION_FIELDS` of a record, from its ``T_world_camera``, ``ellipses_px``
    (true K) and ``q``: the same values the per-frame :func:`measured_margins`, the analytic
    projection and the Jacobian give, over all frames at once."""
    intr = scene.camera.intrinsics
    E = record["ellipses_px"].reshape(len(record["t"]), len(scene.targets), 5)
    return {"features_true_px": true_features_px(
                record["T_world_camera"].reshape(-1, 4, 4), scene.targets, layout, intr),
            "fov_margin_px": fov_margins_px(E, intr),
            "occlusion_gap_px": sphere_gaps_px(E, [t.kind for t in scene.targets]),
            "jacobian_smin": np.array([kin.jacobian_smin(q) for q in record["q"]])}


def largest_semi_axis_px(ellipses: np.ndarray) -> float:
    """The largest semi-axis [px] among ellipse rows (..., 5) ``[xc, yc, mu20, mu11, mu02]``
    (NaN rows skipped; 0 without any): the square root of the larger eigenvalue of the shape
    matrix."""
    E = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    E = E[~np.isnan(E[:, 0])]
    if not len(E):
        return 0.0
    a, b, c = E[:, 2], E[:, 3], E[:, 4]
    return float(np.sqrt(np.max(0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b))))


def measured_margins(dets: list[Detection], intr: Intrinsics,
                     kinds: list[str]) -> tuple[float, float]:
    """(FOV margin [px], smallest sphere-image gap [px]) measured on the extracted ellipses of
    one frame (the reference for :func:`evaluation_fields`)."""
    ok = [d for d in dets if d.ellipse_px is not None]
    if not ok:
        return float("nan"), float("nan")
    fov = min(ellipse_margin_px(d.ellipse_px, intr) for d in ok if d.ellipse_px is not None)
    sph = [d.ellipse_px.row for d, k in zip(dets, kinds, strict=True)
           if k == "sphere" and d.ellipse_px is not None]
    gap = float(smallest_gaps_px(np.reshape(sph, (1, len(sph), 5)))[0])
    return fov, (gap if np.isfinite(gap) else float("nan"))
