"""Which target and obstacle geoms a windowed render of the hand camera draws: those whose
bounding sphere reaches into the box's frustum (:func:`~vs_mujoco.sim.windowed.frustum_normals`,
grown by 2 px). Leaving the others out changes no pixel of the box: the scene casts no
shadows and has no reflections, so a geom shows only where it is drawn.

The arm's geoms are not culled here (the simulation leaves the whole arm out by its links'
bounding boxes, :meth:`~vs_mujoco.sim.simulation.Simulation.arm_may_be_in_view`); nor are
planes (the floor) and geoms without a bounding radius.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.perception.windows import Box
from vs_mujoco.sim.windowed import frustum_normals

__all__ = ["GeomCulling", "box_corners", "spheres_in_view"]


def box_corners(aabb: np.ndarray) -> np.ndarray:
    """The 8 corners (G, 8, 3), geom frame, of MuJoCo's geom_aabb rows (G, 6: centre, half
    sizes) [m]."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return aabb[:, None, :3] + aabb[:, None, 3:] * signs[None]


def spheres_in_view(centres: np.ndarray, radii: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(G,) bool: whether each sphere of ``centres`` (G, 3) [m] and ``radii`` (G,) [m]
    (OpenCV camera frame) reaches inside every plane of ``planes`` (P, 3; inward normals
    through the camera centre, as :func:`~vs_mujoco.sim.windowed.frustum_normals`; any
    length)."""
    n = planes / np.linalg.norm(planes, axis=1, keepdims=True)
    return np.all(centres @ n.T >= -np.asarray(radii)[:, None], axis=1)


class GeomCulling:
    """The cullable geoms of a model (``ids``: not in ``skip_groups``, not planes, with a
    bounding radius) and, after :meth:`update`, their bounding spheres in the camera frame.
    """

    def __init__(self, model: Any, intr: Intrinsics, skip_groups: Sequence[int]):
        import mujoco

        self.intr = intr
        self.ids = np.flatnonzero((model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE)
                                  & (model.geom_rbound > 0)
                                  & ~np.isin(model.geom_group, list(skip_groups)))
        self.radii = model.geom_rbound[self.ids].copy()
        self._slot = {int(g): k for k, g in enumerate(self.ids)}
        self.centres = np.zeros((len(self.ids), 3))
        self._geom_obj = int(mujoco.mjtObj.mjOBJ_GEOM)

    def update(self, data: Any, T_world_camera: np.ndarray) -> None:
        """The bounding spheres' centres at ``data``'s pose, in the camera frame of
        ``T_world_camera`` (4, 4; OpenCV axes)."""
        T = T_world_camera
        self.centres = (data.geom_xpos[self.ids] - T[:3, 3]) @ T[:3, :3]

    def in_box(self, box: Box) -> np.ndarray:
        """(G,) bool: which cullable geoms may show in ``box`` (image px, half-open)."""
        return spheres_in_view(self.centres, self.radii,
                               frustum_normals(self.intr, box=box))

    def count(self, box: Box) -> int:
        """How many cullable geoms a render of ``box`` draws."""
        return int(np.count_nonzero(self.in_box(box)))

    def keep(self, scene: Any, boxes: Sequence[Box]) -> list[list[int]]:
        """Per box, the indices of ``scene``'s geoms (a ``mujoco.MjvScene`` after
        ``update_scene``) its render draws, in order: every geom but the cullable ones that
        cannot show in the box."""
        slots = [self._slot.get(g.objid, -1) if g.objtype == self._geom_obj else -1
                 for g in scene.geoms[:scene.ngeom]]
        out = []
        for box in boxes:
            seen = self.in_box(box)
            out.append([i for i, k in enumerate(slots) if k < 0 or seen[k]])
        return out
