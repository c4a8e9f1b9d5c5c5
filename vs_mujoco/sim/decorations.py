"""3-D decorations of the external view: the camera's frustum and camera paths as lines.

They are MuJoCo scene decorations (``mjvGeom`` lines added to a renderer's ``mjvScene``
after ``update_scene``), so they are drawn by the same renderer, hidden where the arm or a
target is in front of them, and never enter the hand camera's image (only
:class:`vs_mujoco.sim.simulation.ExternalView` adds them). Points are world coordinates [m].

Lines, not tubes: each decoration geom costs a fixed time to draw whatever its size, several
times more as a capsule than as a line (on a software renderer); a path is therefore thinned
to :data:`MAX_POINTS` points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics

if TYPE_CHECKING:
    import mujoco

__all__ = ["EXECUTED_RGBA", "EXECUTED_WIDTH", "FRUSTUM_RGBA", "FRUSTUM_WIDTH", "MAX_POINTS",
           "OTHER_STRATEGY_RGBA", "PLANNED_RGBA", "PLANNED_WIDTH", "STRATEGY_RGBA", "Polyline",
           "add_polylines", "frustum_polylines", "thin"]

#: colours (r, g, b, a in [0, 1]) of the decorations in the video and the figures
#: (lines are drawn unlit, in exactly these colours)
PLANNED_RGBA = (0.85, 0.3, 0.0, 1.0)  # orange
EXECUTED_RGBA = (0.0, 0.25, 0.85, 1.0)  # blue
FRUSTUM_RGBA = (0.75, 0.75, 0.1, 1.0)  # yellow
#: per strategy, its executed trace in ``compare``'s 3-D view
STRATEGY_RGBA = {"planned": EXECUTED_RGBA, "ibvs": (0.75, 0.05, 0.05, 1.0),
                 "straight": (0.05, 0.55, 0.1, 1.0)}
#: the traces of other strategies (a user's), in turn
OTHER_STRATEGY_RGBA = ((0.55, 0.1, 0.7, 1.0), (0.0, 0.6, 0.65, 1.0), (0.5, 0.5, 0.5, 1.0),
                       (0.9, 0.1, 0.55, 1.0))
#: line widths [px]: the executed trace is drawn thicker than the path it follows, so the
#: planned path shows ahead of the camera and wherever the two part
PLANNED_WIDTH, EXECUTED_WIDTH, FRUSTUM_WIDTH = 2.0, 4.0, 1.5
#: a polyline is thinned to at most this many points before it is drawn
MAX_POINTS = 60


@dataclass(frozen=True)
class Polyline:
    """A line through ``points`` (N, 3) [m, world], ``width`` [px] wide, colour ``rgba``."""

    points: np.ndarray
    rgba: tuple[float, float, float, float]
    width: float = 2.0


def thin(points: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """At most ``max_points`` of the rows of ``points`` (N, 3), evenly spaced in index, the
    first and the last kept."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) <= max_points:
        return p
    return p[np.unique(np.linspace(0, len(p) - 1, max_points).round().astype(int))]


def frustum_polylines(T_world_camera: np.ndarray, intr: Intrinsics, depth: float = 0.1,
                      rgba: tuple[float, float, float, float] = FRUSTUM_RGBA,
                      width: float = FRUSTUM_WIDTH) -> list[Polyline]:
    """The camera's viewing pyramid, cut at ``depth`` [m] along its optical axis: four
    edges from the camera centre to the image corners' rays and the rectangle joining them.
    ``T_world_camera`` (4, 4), OpenCV axes; ``intr`` in pixels."""
    W, H = intr.width, intr.height
    corners_px = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [W - 0.5, H - 0.5], [-0.5, H - 0.5]])
    XY = intr.pixels_to_normalised(corners_px)
    cam = np.column_stack([XY * depth, np.full(4, depth)])  # (4, 3), camera frame
    world = cam @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]
    o = T_world_camera[:3, 3]
    lines = [Polyline(np.stack([o, c]), rgba, width) for c in world]
    lines.append(Polyline(np.vstack([world, world[:1]]), rgba, width))
    return lines


def add_polylines(scene: mujoco.MjvScene, polylines: list[Polyline]) -> int:
    """Append each polyline's segments (thinned by :func:`thin`) to an ``mujoco.MjvScene``
    as lines (after ``update_scene``); segments beyond the scene's ``maxgeom`` are dropped.
    Returns the number of segments added."""
    import mujoco

    added = 0
    eye3, zero3 = np.eye(3).ravel(), np.zeros(3)
    for pl in polylines:
        p = thin(pl.points)
        rgba = np.asarray(pl.rgba, dtype=np.float32)
        for a, b in zip(p[:-1], p[1:], strict=True):
            if np.linalg.norm(b - a) < 1e-9:
                continue
            if scene.ngeom >= scene.maxgeom:
                return added
            g = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, zero3, zero3, eye3, rgba)
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, pl.width, a, b)
            scene.ngeom += 1
            added += 1
    return added
