"""Targets seen from a camera: world-frame primitives to camera frame, their projections."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import (
    FeatureLayout,
    feature_values,
    interaction_matrix,
)
from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.primitives import Circle, Sphere, Target
from vs_mujoco.geometry.projection import Ellipse, Projection, project_circle, project_sphere

__all__ = ["choose_interaction", "ellipse_margin_px", "ellipses_along", "fov_margin_px",
           "interaction_with_planes", "perturb_model", "project_target", "project_targets",
           "stacked_features", "targets_in_frame"]


def project_target(target: Target, T_camera_world: np.ndarray) -> Projection:
    """Projection of a world-frame target seen by a camera at ``inv(T_camera_world)``."""
    R, t = T_camera_world[:3, :3], T_camera_world[:3, 3]
    c = R @ target.center + t
    if isinstance(target, Circle):
        return project_circle(c, R @ target.normal, target.radius)
    return project_sphere(c, target.radius)


def project_targets(targets: tuple[Target, ...] | list[Target],
                    T_world_camera: np.ndarray) -> list[Projection]:
    """Projections of all targets from a camera at ``T_world_camera`` (4, 4).

    Raises:
        ProjectionError: a target has no elliptical image from there (message names it).
    """
    T_cw = invert_transform(T_world_camera)
    out = []
    for t in targets:
        try:
            out.append(project_target(t, T_cw))
        except ProjectionError as e:
            raise ProjectionError(f"target {t.name!r}: {e}") from None
    return out






def stacked_features(projections: list[Projection],
                     layout: FeatureLayout) -> tuple[np.ndarray, np.ndarray]:
    """Stacked features (F,) and interaction matrix (F, 6), normalised coordinates."""
    s = np.concatenate([feature_values(p, k) for p, k in zip(projections, layout.kinds,
                                                              strict=True)])
    L = np.vstack([interaction_matrix(p, k) for p, k in zip(projections, layout.kinds,
                                                            strict=True)])
    return s, L


def interaction_with_planes(ellipses: list[Ellipse], reference: list[Projection],
                            layout: FeatureLayout) -> np.ndarray:
    """Interaction matrix (F, 6) of the features of ``ellipses`` (normalised), with each
    target's plane (a, b, c) taken from ``reference`` and 1/z = a Xbar + b Ybar + c. (The
    conic of these ellipses is not known: it is left NaN, and L does not use it.)"""
    rows = []
    no_conic = np.full(6, np.nan)
    for e, p, k in zip(ellipses, reference, layout.kinds, strict=True):
        a, b, c = p.plane
        rows.append(interaction_matrix(Projection(no_conic, e, p.plane, a * e.xc + b * e.yc + c),
                                       k))
    return np.vstack(rows)


def fov_margin_px(projection: Projection, intr: Intrinsics) -> float:
    """Smallest distance [px] from the ellipse's extremes to the image border (< 0: cut)."""
    return ellipse_margin_px(projection.ellipse.to_pixels(intr), intr)


def ellipse_margin_px(e_px: Ellipse, intr: Intrinsics) -> float:
    """Smallest distance [px] from a pixel ellipse's extremes to the border of ``intr``'s
    image (its outer pixel edges, -0.5 and size - 0.5; < 0: cut)."""
    xmax, ymax, xmin, ymin = e_px.extremes
    return float(min(xmin + 0.5, intr.width - 0.5 - xmax, ymin + 0.5, intr.height - 0.5 - ymax))


def targets_in_frame(targets: tuple[Target, ...] | list[Target],
                     T_world_frame: np.ndarray) -> tuple[Target, ...]:
    """The targets expressed in another frame (``T_world_frame``: that frame in the world)."""
    T = invert_transform(T_world_frame)
    R, t = T[:3, :3], T[:3, 3]
    out: list[Target] = []
    for g in targets:
        c = R @ g.center + t
        if isinstance(g, Circle):
            out.append(Circle(g.name, c, R @ g.normal, g.radius, g.color, g.width))
        else:
            out.append(Sphere(g.name, c, g.radius, g.color))
    return tuple(out)


def perturb_model(targets: tuple[Target, ...], sigma_m: float,
                  rng: np.random.Generator) -> tuple[Target, ...]:
    """The "approximately known" model: centres and radii with Gaussian noise of std sigma_m."""
    if sigma_m <= 0:
        return tuple(targets)
    out: list[Target] = []
    for g in targets:
        c = g.center + rng.normal(0.0, sigma_m, 3)
        r = max(g.radius + rng.normal(0.0, sigma_m), 0.2 * g.radius)
        if isinstance(g, Circle):
            out.append(Circle(g.name, c, g.normal, r, g.color, g.width))
        else:
            out.append(Sphere(g.name, c, r, g.color))
    return tuple(out)


def ellipses_along(targets: tuple[Target, ...] | list[Target], T_world_cameras: np.ndarray,
                   intr: Intrinsics) -> list[list[Ellipse] | None]:
    """Each target's image ellipse (pixels of ``intr``) from each camera pose of
    ``T_world_cameras`` (N, 4, 4), or None for a pose where a target has no elliptical image."""
    out: list[list[Ellipse] | None] = []
    for T in T_world_cameras:
        try:
            out.append([p.ellipse.to_pixels(intr) for p in project_targets(targets, T)])
        except ProjectionError:
            out.append(None)
    return out


def choose_interaction(which: str, current: Callable[[], np.ndarray],
                       desired: Callable[[], np.ndarray]) -> np.ndarray:
    """L^ as the scene asks (``controller.interaction`` / ``estimation.interaction``): the
    ``current`` one, the ``desired`` one, or their ``mean`` (each computed only if needed).

    Raises:
        InvalidArgumentError: ``which`` is none of these.
    """
    if which == "current":
        return current()
    if which == "desired":
        return desired()
    if which == "mean":
        return 0.5 * (current() + desired())
    raise InvalidArgumentError(f"interaction must be current, desired or mean; got {which!r}")
