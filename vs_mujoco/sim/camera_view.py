"""The hand camera rendered again from a copy of the joint state, on another thread (the
video's full frames while the loop renders only its search windows).

:class:`CameraView` builds its own model (the simulation's, :func:`build_model`), MjData and
renderer on the thread that first calls :meth:`CameraView.render`: the same pinhole render
as :meth:`vs_mujoco.sim.simulation.Simulation.render_camera` at the same joints, pixel for
pixel, without the sensor models (the loop renders windows only when they are all off).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vs_mujoco.perception.sensor import render_intrinsics
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.model import CAMERA_NAME, VISUAL_GROUP, build_model

__all__ = ["CameraView", "update_posed_scene"]


def update_posed_scene(renderer: Any, model: Any, data: Any, qpos: np.ndarray, camera_id: int,
                       option: Any) -> None:
    """Pose ``data`` at joint positions ``qpos`` (nq,) of ``model`` (kinematics and the
    camera and light frames only) and update ``renderer``'s scene from camera ``camera_id``
    with the visibility ``option`` (an ``mujoco.MjvOption``)."""
    import mujoco

    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    renderer.update_scene(data, camera=camera_id, scene_option=option)


class CameraView:
    """The hand camera's pinhole render of a scene at given joint positions."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self._renderer: Any = None
        self._data: Any = None
        self._option: Any = None
        self.model: Any = None

    def _build(self) -> None:
        import mujoco

        self.model = build_model(self.scene)
        intr = render_intrinsics(self.scene.camera)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[VISUAL_GROUP] = 0  # as the simulation's hand camera
        self._camera_id = self.model.camera(CAMERA_NAME).id
        self._renderer = mujoco.Renderer(self.model, height=intr.height, width=intr.width)
        self._data = mujoco.MjData(self.model)

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB, row 0 at the top, with joint positions ``qpos`` (nq,) of the
        simulation's model."""
        if self._renderer is None:
            self._build()
        update_posed_scene(self._renderer, self.model, self._data, qpos, self._camera_id,
                           self._option)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
