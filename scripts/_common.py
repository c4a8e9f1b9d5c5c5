"""Helpers shared by the scripts in this folder (imported as ``_common``: Python puts a
script's own folder first on ``sys.path``). Nothing here is imported from tests/.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


def poses_between(scene, n: int, seed: int, min_margin_px: float = 3.0) -> list[np.ndarray]:
    """``n`` random joint configurations near the straight joint path between the scene's two
    views (uniform along it, N(0, 0.05 rad) about it) that keep every target fully in view
    (``min_margin_px`` from the border, true K) and, for spheres, their images apart.

    The same (scene, n, seed) always gives the same poses (those of the tests' fixtures
    ``circle_poses``/``sphere_poses`` for seeds 0/1).
    """
    from vs_mujoco.exceptions import ProjectionError
    from vs_mujoco.robot import Kinematics
    from vs_mujoco.targets import fov_margin_px, project_targets
    from vs_mujoco.views import resolve_views

    kin = Kinematics(scene.camera.T_hand_camera)
    v = resolve_views(scene, kin)
    rng = np.random.default_rng(seed)
    out = []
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


def spheres_apart(projs, gap: float = 3e-3) -> bool:
    """Whether the images of every pair are apart by ``gap`` (normalised units) beyond the
    sum of their semi-major axes (a cheap, conservative test)."""
    for i in range(len(projs)):
        for j in range(i):
            ei, ej = projs[i].ellipse, projs[j].ellipse
            d = np.hypot(ei.xc - ej.xc, ei.yc - ej.yc)
            if d < ei.semi_axes[0] + ej.semi_axes[0] + gap:
                return False
    return True
