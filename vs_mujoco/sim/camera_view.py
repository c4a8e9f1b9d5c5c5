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

__all__ = ["CameraView"]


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
        import mujoco

        if self._renderer is None:
            self._build()
        self._data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self._data)
        mujoco.mj_camlight(self.model, self._data)
        self._renderer.update_scene(self._data, camera=self._camera_id,
                                    scene_option=self._option)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
