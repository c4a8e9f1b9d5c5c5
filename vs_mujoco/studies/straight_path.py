"""Checks of a scene's geometry along a camera path (analytic projections, true K), and poses
sampled near a scene's path (for the tests and the accuracy scripts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.path import path_pose
from vs_mujoco.geometry.projection import Ellipse, Projection, smallest_gaps_px
from vs_mujoco.geometry.targets import fov_margin_px, project_targets
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views

__all__ = ["poses_between", "spheres_apart", "straight_path_report"]


def straight_path_report(scene_path: str | Path, png: Path | None = None, n: int = 101) -> dict:
    """Field-of-view margins and sphere gaps along the b = d = 0 path between the true ends."""
    scene = load_scene(scene_path)
    views = resolve_views(scene)
    intr = scene.camera.intrinsics
    ws = np.linspace(0.0, 1.0, n)
    margins, ells = [], []
    for w in ws:
        T = views.T_world_initial @ path_pose(views.T_initial_desired, w)
        projs = project_targets(scene.targets, T)
        es = [p.ellipse.to_pixels(intr) for p in projs]
        ells.append(es)
        margins.append(min(fov_margin_px(p, intr) for p in projs))
    gaps = (smallest_gaps_px(np.array([[e.row for e in es] for es in ells]))
            if len(scene.targets) > 1 and all(t.kind == "sphere" for t in scene.targets)
            else None)
    rep = {"w": ws, "fov_margin_px": np.array(margins),
           "min_fov_margin_px": float(np.min(margins)), "w_min_fov": float(ws[np.argmin(margins)]),
           "min_gap_px": float(np.min(gaps)) if gaps is not None else None,
           "w_min_gap": float(ws[np.argmin(gaps)]) if gaps is not None else None}
    if png is not None:
        _plot(scene, ells, intr, png, rep)
    return rep


def _plot(scene: Scene, ells: list[list[Ellipse]], intr: Intrinsics, png: Path,
          rep: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 6.4))
    ax.add_patch(plt.Rectangle((-0.5, -0.5), intr.width, intr.height, fill=False, lw=2,
                               color="k", label=f"image border {intr.width} x {intr.height}"))
    for k, t in enumerate(scene.targets):
        col = t.color
        for i, es in enumerate(ells):
            if i % 10 == 0 or i == len(ells) - 1:
                b = es[k].boundary(120)
                ax.plot(*np.vstack([b, b[:1]]).T, color=col, lw=2.0 if i in (0, len(ells) - 1)
                        else 0.7, ls="-" if i != 0 else "--")
        c = np.array([[e[k].xc, e[k].yc] for e in ells])
        ax.plot(c[:, 0], c[:, 1], color=col, lw=1, ls=":", label=f"{t.name} centroid")
    ax.set_xlim(-0.5 * intr.width, 1.5 * intr.width)
    ax.set_ylim(1.5 * intr.height, -0.5 * intr.height)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px] (down)")
    title = (f"{scene.name}: unplanned path b = d = 0; "
             f"min FOV margin {rep['min_fov_margin_px']:.0f} px")
    if rep["min_gap_px"] is not None:
        title += f", min sphere gap {rep['min_gap_px']:.0f} px"
    ax.set_title(title + "\n(dashed: initial, thick: desired, thin: every 0.1 in w)", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    from vs_mujoco.outputs.figures import save_figure

    save_figure(fig, Path(png))


def poses_between(scene: Scene, n: int, seed: int,
                  min_margin_px: float = 3.0) -> list[np.ndarray]:
    """``n`` random joint configurations near the straight joint path between the scene's two
    views (uniform along it, N(0, 0.05 rad) about it) that keep every target fully in view
    (``min_margin_px`` from the border, true K) and, for spheres, their images apart.

    The same (scene, n, seed) always gives the same poses (those of the tests' fixtures
    ``circle_poses``/``sphere_poses`` for seeds 0/1).
    """
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    v = resolve_views(scene, kin)
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        a = rng.uniform(0, 1)
        q = (1 - a) * v.q_initial + a * v.q_desired + rng.normal(scale=0.05, size=7)
        try:
            projs = project_targets(scene.targets, kin.camera_pose(q))
        except ProjectionError:
            continue
        if min(fov_margin_px(p, scene.camera.intrinsics) for p in projs) < min_margin_px:
            continue
        if scene.targets[0].kind == "sphere" and not spheres_apart(projs):
            continue
        out.append(q)
    return out


def spheres_apart(projs: list[Projection], gap: float = 3e-3) -> bool:
    """Whether the images of every pair are apart by ``gap`` (normalised units) beyond the
    sum of their semi-major axes (a cheap, conservative test)."""
    for i in range(len(projs)):
        for j in range(i):
            ei, ej = projs[i].ellipse, projs[j].ellipse
            d = np.hypot(ei.xc - ej.xc, ei.yc - ej.yc)
            if d < ei.semi_axes[0] + ej.semi_axes[0] + gap:
                return False
    return True
