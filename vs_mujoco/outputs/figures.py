"""The paper's figure types, drawn with matplotlib (headless, Agg).

* :func:`pose_curves_figure`: translation (cm) and rotation vector (rad) of a sequence of
  camera poses against iteration or path abscissa (Figs. 4a-b, 5d-e, 7a-b, 8d-e).
* :func:`path_3d_figure`: the camera path in 3-D with camera axes and the targets
  (Figs. 4c, 5a, 7c, 8a).
* :func:`image_tracks_figure`: ellipse tracks in the image with the image border
  (Figs. 4d, 5b-c, 7d, 8b-c).

Poses are (N, 4, 4) camera-to-reference transforms in OpenCV camera axes; image tracks are in
pixels of the given intrinsics (v down, so the v axis is inverted).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import matrix_to_rotvec
from vs_mujoco.geometry.primitives import Circle, Obstacle, Target
from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.outputs.atomic import atomic_file

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.axes3d import Axes3D

    from vs_mujoco.pipeline.estimate import EstimateReport
    from vs_mujoco.planning.plan import Plan

__all__ = ["AXIS_COLOURS", "SAME_PATH_M", "STRATEGY_LABELS", "estimate_figures",
           "image_tracks_figure", "path_3d_figure", "plan_figures", "pose_curves_figure",
           "save_figure", "success_figure"]

AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
#: two camera paths whose centres are this close at every sample [m] are drawn as one path
SAME_PATH_M = 1e-4


def save_figure(fig: Figure, png: Path, dpi: int = 90, tight: bool = True) -> Path:
    """Write ``fig`` to ``png`` atomically (written aside, renamed into place: a PNG that
    exists is complete) and close it, also on failure.

    Raises:
        StorageError: the disk is full or failing.
    """
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_file(png) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None, format="png")
    finally:
        plt.close(fig)
    return png


def pose_curves_figure(x: np.ndarray, poses: np.ndarray, xlabel: str, title: str,
                       png: Path, truth: np.ndarray | None = None) -> Path:
    """Translation [cm] and rotation vector [rad] of ``poses`` (N, 4, 4) against ``x`` (N,).

    ``truth`` (4, 4), if given, is drawn as dashed horizontal lines.
    """
    poses = np.asarray(poses)
    t = 100.0 * poses[:, :3, 3]
    r = np.array([matrix_to_rotvec(T[:3, :3]) for T in poses])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
    for k in range(3):
        a1.plot(x, t[:, k], color=AXIS_COLOURS[k], label=f"t{'xyz'[k]}")
        a2.plot(x, r[:, k], color=AXIS_COLOURS[k], label=f"r{k + 1}")
        if truth is not None:
            a1.axhline(100 * truth[k, 3], color=AXIS_COLOURS[k], ls="--", lw=0.8)
            a2.axhline(matrix_to_rotvec(truth[:3, :3])[k], color=AXIS_COLOURS[k], ls="--",
                       lw=0.8)
    a1.set_ylabel("translation [cm]")
    a2.set_ylabel("rotation vector [rad]")
    for a in (a1, a2):
        a.set_xlabel(xlabel)
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    extra = " (dashed: truth)" if truth is not None else ""
    fig.suptitle(title + extra, fontsize=10)
    return save_figure(fig, png)


def _draw_targets_3d(ax: Axes3D, targets: Sequence[Target]) -> None:
    for g in targets:
        if isinstance(g, Circle):
            n = g.normal
            u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
            u /= np.linalg.norm(u)
            v = np.cross(n, u)
            th = np.linspace(0, 2 * np.pi, 80)
            p = g.center + g.radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)
            ax.plot(*p.T, color=g.color, lw=2)
        else:
            th, ph = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
            ax.plot_wireframe(g.center[0] + g.radius * np.cos(th) * np.sin(ph),
                              g.center[1] + g.radius * np.sin(th) * np.sin(ph),
                              g.center[2] + g.radius * np.cos(ph), color=g.color, lw=0.5)


def path_3d_figure(poses: np.ndarray, targets: Sequence[Target], title: str, png: Path,
                   frame_every: int = 0, label: str = "camera path",
                   others: dict[str, np.ndarray] | None = None,
                   obstacles: Sequence[Obstacle] = ()) -> Path:
    """Camera path (N, 4, 4) in the reference frame [m], camera axes at both ends (and every
    ``frame_every`` poses), the targets; ``others`` maps labels to more (N, 4, 4) paths (one
    within :data:`SAME_PATH_M` of the camera path everywhere is labelled as the same path, since
    it hides it)."""
    poses = np.asarray(poses)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    c = poses[:, :3, 3]
    ax.plot(*c.T, color="k", lw=1.5, label=label)
    for lab, P in (others or {}).items():
        oc = np.asarray(P)[:, :3, 3]
        same = oc.shape == c.shape and float(np.abs(oc - c).max()) < SAME_PATH_M
        ax.plot(*oc.T, lw=1, ls="--", label=f"{lab} (the same path)" if same else lab)
    pts = [c] + [g.center[None] for g in targets]
    scale = 0.25 * max(np.ptp(np.vstack(pts), axis=0).max(), 0.05)
    idx = {0, len(poses) - 1}
    if frame_every:
        idx |= set(range(0, len(poses), frame_every))
    for i in sorted(idx):
        for k in range(3):
            ax.quiver(*c[i], *(scale * poses[i, :3, k]), color=AXIS_COLOURS[k], lw=1,
                      arrow_length_ratio=0.15)
    _draw_targets_3d(ax, targets)
    for o in obstacles:
        ax.scatter(*o.center, color="k", s=40, marker="x")
    ax.scatter(*c[0], color="k", marker="o", s=20, label="start")
    ax.scatter(*c[-1], color="k", marker="*", s=60, label="end")
    allp = np.vstack(pts)
    mid, half = allp.mean(axis=0), 0.55 * np.ptp(allp, axis=0).max()
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title + "\n(camera axes: x red, y green, z = optical axis blue)", fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    return save_figure(fig, png)


def image_tracks_figure(tracks: dict[str, list[list[Ellipse]]], intr: Intrinsics,
                        targets: Sequence[Target], title: str, png: Path,
                        every: int | None = 10) -> Path:
    """Ellipse tracks in the image [px]: ``tracks`` maps a label (one panel each) to a list,
    per pose, of the targets' ellipses in pixels (``every=None``: a tenth of each panel's
    poses). Centroid tracks dotted, every ``every``-th
    outline thin, the first dashed and the last thick; the image border in black."""
    n = len(tracks)
    fig, axes = plt.subplots(1, n, figsize=(7 * n, 5.6), squeeze=False)
    for ax, (lab, ells) in zip(axes[0], tracks.items(), strict=True):
        ax.add_patch(plt.Rectangle((-0.5, -0.5), intr.width, intr.height, fill=False, lw=2,
                                   color="k"))
        step = every or max(1, len(ells) // 10)
        lo = np.array([-0.5, -0.5])
        hi = np.array([intr.width - 0.5, intr.height - 0.5])
        for k, g in enumerate(targets):
            cen = np.array([[e[k].xc, e[k].yc] for e in ells])
            ax.plot(cen[:, 0], cen[:, 1], color=g.color, lw=1, ls=":", label=f"{g.name}")
            for i, es in enumerate(ells):
                last = i == len(ells) - 1
                if i % step == 0 or last:
                    b = es[k].boundary(120)
                    lo, hi = np.minimum(lo, b.min(0)), np.maximum(hi, b.max(0))
                    ax.plot(*np.vstack([b, b[:1]]).T, color=g.color,
                            lw=2.0 if (i == 0 or last) else 0.5, ls="--" if i == 0 else "-")
        pad = 20
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(hi[1] + pad, lo[1] - pad)
        ax.set_aspect("equal")
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px] (down)")
        ax.set_title(lab, fontsize=9)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title + f"\n(black: {intr.width} x {intr.height} image border; dashed: "
                 "start, thick: end)", fontsize=10)
    return save_figure(fig, png)


def plan_figures(name: str, model: tuple[Target, ...], obstacles: Sequence[Obstacle],
                 straight: Plan, plan: Plan, intr: Intrinsics, outdir: Path,
                 n: int = 101) -> list[Path]:
    """The paper's Figs. 5a-e / 8a-e for a plan: the planned path in 3-D (with the straight
    one), the image tracks for the straight and the planned path, the planned translation and
    rotation against w. Paths in the initial camera frame F0; images in px of ``intr``."""
    from vs_mujoco.exceptions import ProjectionError
    from vs_mujoco.geometry.targets import project_targets

    outdir = Path(outdir)
    w = np.linspace(0.0, 1.0, n)
    tracks = {}
    for lab, p in ((f"straight path (g* = {straight.g_star:.3f})", straight),
                   (f"planned path (g* = {plan.g_star:.3f})", plan)):
        ells = []
        for T in p.path.poses(w):
            try:
                ells.append([e.ellipse.to_pixels(intr) for e in project_targets(model, T)])
            except ProjectionError:
                continue
        tracks[lab] = ells
    out = [
        path_3d_figure(plan.path.poses(w), model, f"{name}: planned camera path in F0 "
                       f"(length {100 * plan.length_m:.1f} cm)", outdir / "plan_path_3d.png",
                       frame_every=n // 5, label="planned",
                       others={"straight": straight.path.poses(w)}, obstacles=obstacles),
        image_tracks_figure(tracks, intr, model, f"{name}: planned image trajectories",
                            outdir / "plan_image.png"),
        pose_curves_figure(w, plan.path.poses(w), "path abscissa w",
                           f"{name}: planned camera pose in F0", outdir / "plan_pose.png"),
    ]
    return out


def estimate_figures(name: str, rep: EstimateReport, intr: Intrinsics,
                     outdir: Path) -> list[Path]:
    """The paper's Figs. 4/7 for a VVS estimate: virtual camera pose against iteration (with
    the truth dashed), the virtual camera path in 3-D, the elliptical tracks in the image."""
    from vs_mujoco.geometry.targets import project_targets

    outdir = Path(outdir)
    run = rep.estimate.best
    ells = [[p.ellipse.to_pixels(intr) for p in project_targets(rep.model, T)]
            for T in run.poses]
    return [
        pose_curves_figure(np.arange(run.iterations + 1), run.poses, "VVS iteration",
                           f"{name}: virtual camera in the initial camera frame F0",
                           outdir / "vvs_pose.png", truth=rep.T_true),
        path_3d_figure(run.poses, rep.model, f"{name}: virtual camera path (VVS), F0",
                       outdir / "vvs_path_3d.png", frame_every=max(1, run.iterations // 5)),
        image_tracks_figure({f"virtual image ({rep.intrinsics} K)": ells}, intr, rep.model,
                            f"{name}: elliptical tracks of the VVS", outdir / "vvs_image.png",
                            every=max(1, run.iterations // 8)),
    ]


#: the sweep's strategies as the figures name them
STRATEGY_LABELS = {"planned": "planned", "baseline": "classical IBVS", "straight": "straight path",
                   "pbvs": "PBVS"}


def success_figure(summaries: list[dict], png: Path) -> Path:
    """Success rate by scene family (groups) and strategy (bars), with the 95 % Wilson
    intervals, from sweep summaries (:func:`vs_mujoco.studies.sweep.summarise`)."""
    fig, ax = plt.subplots(figsize=(max(5.0, 2.2 * len(summaries) + 1.5), 3.6))
    labels = list(STRATEGY_LABELS)
    labels += [k for s in summaries for k in s["runs"] if k not in labels]
    labels = [k for k in dict.fromkeys(labels) if any(k in s["runs"] for s in summaries)]
    width = 0.8 / max(1, len(labels))
    for j, label in enumerate(labels):
        xs, ys, lo, hi = [], [], [], []
        for i, s in enumerate(summaries):
            r = s["runs"].get(label)
            if r is None:
                continue
            a, b = r["success_interval_95"]
            xs.append(i + (j - (len(labels) - 1) / 2) * width)
            ys.append(100 * r["success_rate"])
            lo.append(100 * (r["success_rate"] - a))
            hi.append(100 * (b - r["success_rate"]))
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=STRATEGY_LABELS.get(label, label))
    ax.set_xticks(range(len(summaries)))
    ax.set_xticklabels([f"{s.get('family', 'easy')} {s['kind']}\n(n = {s['n']}, seeds "
                        f"{s['seed']}-{s['seed'] + s['n'] - 1})" for s in summaries], fontsize=8)
    ax.set_ylabel("success rate [%] (95 % Wilson interval)")
    ax.set_ylim(0, 105)
    ax.set_title("success by scene family and strategy")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, png)
