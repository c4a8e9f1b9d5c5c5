"""The simulation state holder: MuJoCo model and data, and the offscreen renderers.

:class:`Simulation` owns one ``MjModel``/``MjData`` and one ``mujoco.Renderer`` per view, reused
for every frame. Joint velocities are commanded through the velocity servos and the physics is
stepped at its own rate (``model.opt.timestep``) between camera frames.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from vs_mujoco.exceptions import ControlError, DependencyError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import R_MJCAM_CVCAM, make_transform
from vs_mujoco.perception.sensor import Sensor, extraction_options
from vs_mujoco.perception.windows import Box, union_box
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.camera_view import update_posed_scene
from vs_mujoco.sim.culling import GeomCulling, box_corners
from vs_mujoco.sim.decorations import Polyline, add_polylines
from vs_mujoco.sim.model import (
    ARM_GROUP,
    CAMERA_NAME,
    EXTERNAL_CAMERA,
    EXTERNAL_RESOLUTION,
    TESSELLATION_TOLERANCE_PX,
    VISUAL_GROUP,
    build_model,
    outline_deviation_px,
)
from vs_mujoco.sim.windowed import (
    CameraFrame,
    RenderCost,
    WindowRenderer,
    choose_boxes,
    frustum_normals,
    renderer_strings,
)

if TYPE_CHECKING:
    import mujoco

__all__ = ["EXTERNAL_SLICES", "ExternalView", "Simulation"]

#: sphere and capsule tessellation (slices; half as many stacks) of the external view
EXTERNAL_SLICES = 32


def _make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    import mujoco

    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # GL backends fail with many exception types
        import os

        raise DependencyError(
            f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({e}). "
            "Install an EGL driver (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri), "
            "or OSMesa (libosmesa6) and set MUJOCO_GL=osmesa. MUJOCO_GL must be set before "
            "mujoco is first imported (import vs_mujoco first, or export it).") from e


def _camera_pose(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """T_world_camera (4, 4) of a MuJoCo camera in ``data``, OpenCV axes (x right, y down, z
    forward): the one place MuJoCo's camera axes (-z forward, y up) are converted."""
    R_world_mjcam = data.cam_xmat[camera_id].reshape(3, 3)
    return make_transform(R_world_mjcam @ R_MJCAM_CVCAM, data.cam_xpos[camera_id])


def _arm_qpos_adr(model: mujoco.MjModel, joints: tuple[str, ...]) -> np.ndarray:
    """(n,) indices in qpos of the arm joints ``joints`` of ``model``, in their order."""
    return np.array([model.jnt_qposadr[model.joint(n).id] for n in joints])


class ExternalView:
    """The external camera's view of a scene, rendered from a copy of the joint state.

    Its model is the scene's with the arm's visual meshes (:func:`build_model` with
    ``arm_visual``; the collision meshes where those are unavailable): same joints and
    bodies as the simulation's, so the simulation's ``qpos`` poses it. The model, renderer
    and MjData are made by the thread that first calls :meth:`render` (and freed by
    :meth:`close`, from the same thread), so it can run beside the loop's renderer.
    """

    def __init__(self, scene: Scene, size: tuple[int, int] = EXTERNAL_RESOLUTION,
                 arm_visual: bool = True):
        self.scene, self.size, self.arm_visual = scene, size, arm_visual
        self.model: Any = None
        self._renderer: Any = None
        self._data: Any = None
        self._option: Any = None

    def _build(self) -> None:
        import mujoco

        self.model = self._compile()
        # the hand camera's sphere tessellation is chosen for 0.05 px outlines (up to 720
        # slices); the external view's spheres are a few tens of px across
        q = self.model.vis.quality
        q.numslices, q.numstacks = EXTERNAL_SLICES, EXTERNAL_SLICES // 2
        g = self.model.vis.global_
        g.offwidth, g.offheight = max(g.offwidth, self.size[0]), max(g.offheight, self.size[1])
        self._option = mujoco.MjvOption()
        #: whether the arm is drawn with its visual meshes (else its collision meshes)
        self.visual = bool(np.any(self.model.geom_group == VISUAL_GROUP))
        self._option.geomgroup[ARM_GROUP] = not self.visual
        self._camera_id = self.model.camera(EXTERNAL_CAMERA).id
        self._renderer = _make_renderer(self.model, self.size[1], self.size[0])
        self._data = mujoco.MjData(self.model)

    def _compile(self) -> Any:
        """The model, with the visual meshes if asked for; if MuJoCo cannot load them, the
        collision meshes, with a one-line warning (the view is a by-product of the run)."""
        if not self.arm_visual:
            return build_model(self.scene)
        try:
            return build_model(self.scene, arm_visual=True)
        except Exception as e:
            reason = f"{type(e).__name__}: {e}".splitlines()[0]
            warnings.warn(f"vs_mujoco: the external view cannot load the "
                          f"{self.scene.robot.title}'s visual meshes ({reason}); it draws "
                          "the collision meshes", RuntimeWarning,
                          stacklevel=3)
            return build_model(self.scene)

    def render(self, qpos: np.ndarray, decorations: list[Polyline] | tuple = ()) -> np.ndarray:
        """(h, w, 3) uint8 RGB of the scene with joint positions ``qpos`` (nq,) of the
        simulation's model, with ``decorations`` (:mod:`vs_mujoco.sim.decorations`) drawn in."""
        if self._renderer is None:
            self._build()
        update_posed_scene(self._renderer, self.model, self._data, qpos, self._camera_id,
                           self._option)
        if decorations:
            add_polylines(self._renderer.scene, list(decorations))
        return self._renderer.render()

    def render_joints(self, q: np.ndarray, decorations: list[Polyline] | tuple = ()
                      ) -> np.ndarray:
        """:meth:`render` with the arm at joint angles ``q`` [rad] (n,: the order of
        ``scene.robot.arm_joints``)."""
        if self._renderer is None:
            self._build()
        qpos = self._data.qpos.copy()
        qpos[_arm_qpos_adr(self.model, self.scene.robot.arm_joints)] = q
        return self.render(qpos, decorations)

    def camera_matrix(self) -> tuple[np.ndarray, Intrinsics]:
        """The external camera's pose T_world_camera (4, 4, OpenCV axes) and its pinhole
        intrinsics at this view's size (MuJoCo's ``fovy``, square pixels, centred)."""
        if self._renderer is None:
            self._build()
        m, d = self.model, self._data
        import mujoco

        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        w, h = self.size
        f = 0.5 * h / np.tan(np.deg2rad(m.cam_fovy[self._camera_id]) / 2)
        intr = Intrinsics(fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)
        return _camera_pose(d, self._camera_id), intr

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class Simulation:
    """MuJoCo simulation of a scene with the hand camera and an external view.

    Attributes:
        scene: the scene.
        model, data: MuJoCo model and data.
        qpos_adr, dof_adr: indices of the n arm joints in qpos / qvel (order of
            ``scene.robot.arm_joints``).
    """

    def __init__(self, scene: Scene):
        import mujoco

        self._mj = mujoco
        self.scene = scene
        self.model = build_model(scene)
        self.data = mujoco.MjData(self.model)
        joints = scene.robot.arm_joints
        ids = [self.model.joint(n).id for n in joints]
        self.qpos_adr = _arm_qpos_adr(self.model, joints)
        self.dof_adr = np.array([self.model.jnt_dofadr[i] for i in ids])
        self.actuator_ids = np.array([self.model.actuator(f"{n}_velocity").id
                                      for n in joints])
        self.camera_id = self.model.camera(CAMERA_NAME).id
        #: the camera's imperfections (:mod:`vs_mujoco.perception.sensor`; all off by default)
        self.sensor = Sensor(scene.camera, np.random.default_rng([scene.camera.seed, 0x5E]))
        #: what the extraction is told of them
        self.extraction_options = extraction_options(scene.camera)
        intr = self.sensor.render_intrinsics  # the pinhole render's (wider under distortion)
        self._renderer = _make_renderer(self.model, intr.height, intr.width)
        g = self.model.vis.global_
        #: how the windows are rendered (``camera.render_window``)
        self.window_route = scene.camera.render_window
        route = "frustum" if self.window_route == "frustum" else "exact"
        self._windowed = WindowRenderer(self._renderer, (int(g.offwidth), int(g.offheight)),
                                        route)
        self.render_cost = RenderCost.for_route(route)
        self.culling = GeomCulling(self.model, intr, (ARM_GROUP, VISUAL_GROUP))
        self._gl_strings: dict[str, str] | None = None
        self._camera_option = mujoco.MjvOption()
        self._arm_geoms = np.flatnonzero(self.model.geom_group == ARM_GROUP)
        self._arm_boxes = box_corners(self.model.geom_aabb[self._arm_geoms])
        self._frustum = frustum_normals(intr)  # of the pinhole render
        q = self.model.vis.quality
        #: the largest sphere outline radius [px] the tessellation keeps within tolerance
        self.sphere_radius_limit_px = TESSELLATION_TOLERANCE_PX / (
            outline_deviation_px(1.0, int(q.numslices), int(q.numstacks)))
        self._camera_option.geomgroup[VISUAL_GROUP] = 0  # never in the hand camera's image
        self._external: dict[tuple[int, int], ExternalView] = {}
        self.set_q(scene.initial_q)

    # -- state -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Arm joint angles [rad] (n,), a copy."""
        return self.data.qpos[self.qpos_adr].copy()

    @property
    def qdot(self) -> np.ndarray:
        """Arm joint velocities [rad/s] (n,), a copy."""
        return self.data.qvel[self.dof_adr].copy()

    def set_q(self, q: np.ndarray) -> None:
        """Teleport the arm to joint angles q (n,) at rest."""
        self.data.qpos[self.qpos_adr] = np.asarray(q, dtype=float)
        self.data.qvel[:] = 0.0
        self.data.ctrl[:] = 0.0
        self._mj.mj_forward(self.model, self.data)

    def reset(self, q: np.ndarray) -> None:
        """Teleport the arm to q (n,) at rest and set the simulated time to zero."""
        self.set_q(q)
        self.data.time = 0.0

    def camera_pose(self) -> np.ndarray:
        """T_world_camera (4, 4) from MuJoCo, OpenCV camera axes (x right, y down, z forward)."""
        return _camera_pose(self.data, self.camera_id)

    # -- actuation -------------------------------------------------------------------------
    @property
    def timestep(self) -> float:
        """Physics time step [s]."""
        return float(self.model.opt.timestep)

    def steps_for(self, duration: float) -> int:
        """Number of physics steps (>= 1) that best approximates ``duration`` [s]."""
        return max(1, int(round(duration / self.model.opt.timestep)))

    def step(self, qdot_cmd: np.ndarray, duration: float | None = None, *,
             nstep: int | None = None) -> None:
        """Hold the joint-velocity command qdot_cmd [rad/s] (n,) for ``duration`` seconds
        (rounded to whole physics steps, at least one) or for exactly ``nstep`` steps.

        Raises:
            ControlError: the command is not n finite numbers (nothing is sent).
        """
        cmd = np.asarray(qdot_cmd, dtype=float)
        n = len(self.qpos_adr)
        if cmd.shape != (n,) or not np.all(np.isfinite(cmd)):
            raise ControlError(f"joint velocity command must be {n} finite numbers, got {cmd}; "
                               "nothing was sent to the actuators")
        if nstep is None:
            if duration is None:
                raise TypeError("give duration or nstep")
            nstep = self.steps_for(duration)
        self.data.ctrl[self.actuator_ids] = cmd
        self._mj.mj_step(self.model, self.data, nstep=int(nstep))
        # mj_step leaves the body and camera poses of the state before its last integration:
        # bring them to the new joint angles, so the image and camera_pose() match ``q``
        self._mj.mj_kinematics(self.model, self.data)
        self._mj.mj_camlight(self.model, self.data)

    def stop(self) -> None:
        """Command zero joint velocity."""
        self.data.ctrl[self.actuator_ids] = 0.0

    # -- rendering -------------------------------------------------------------------------
    def render_camera(self) -> np.ndarray:
        """The hand camera's image, (H, W, 3) uint8 RGB, row 0 at the top (OpenCV layout):
        the pinhole render through the scene's sensor models (:mod:`vs_mujoco.perception.sensor`:
        lens
        distortion, blur, pixel noise; none by default).

        The arm's geoms are left out of the render when none of them can be in view (every
        corner of each geom's bounding box beyond one of the view's side planes, or behind
        the camera): the image is the same, pixel for pixel, at a lower cost."""
        r = self._renderer
        self._windowed.restore()
        self._camera_option.geomgroup[ARM_GROUP] = self.arm_may_be_in_view()
        r.update_scene(self.data, camera=self.camera_id, scene_option=self._camera_option)
        img = r.render()
        return self.sensor.capture(img) if self.sensor.active else img

    def capture(self, windows: Sequence[Box] | None = None) -> CameraFrame:
        """The hand camera's frame for an extraction that reads only ``windows`` (image px,
        half-open, e.g. the loop's search windows; None: the whole image): the boxes
        :func:`~vs_mujoco.sim.windowed.choose_boxes` picks, rendered alone by the scene's
        ``camera.render_window`` route (:class:`~vs_mujoco.sim.windowed.WindowRenderer`), or
        the full frame (:meth:`render_camera`) when there are no windows, when the route is
        ``"full"``, when a sensor model is on (lens distortion, blur and pixel noise need the
        whole pinhole render) or when the full frame costs no more. ``CameraFrame.full``
        renders the full frame on demand (the extraction's whole-image search)."""
        intr = self.sensor.render_intrinsics
        H, W = intr.height, intr.width
        boxes = None
        if windows is not None and not self.sensor.active and self.window_route != "full":
            self.culling.update(self.data, self.camera_pose())
            boxes = choose_boxes(windows, (H, W), self.render_cost, self.culling.count)
        if boxes is None:
            return CameraFrame(self.render_camera(), "full", H * W)
        img, n = self.render_boxes(boxes)
        return CameraFrame(img, "windows", n, tuple(boxes), self.render_camera)

    def render_boxes(self, boxes: Sequence[Box]) -> tuple[np.ndarray, int]:
        """The pinhole render's pixels inside ``boxes`` (image px, half-open, within the
        image), one render call each drawing only the targets and obstacles that can show in
        its box (:class:`~vs_mujoco.sim.culling.GeomCulling`), in an (H, W, 3) uint8 image
        that is zero elsewhere, and the number of pixels read back. No sensor model is
        applied."""
        intr = self.sensor.render_intrinsics
        self._camera_option.geomgroup[ARM_GROUP] = self.arm_may_be_in_view(union_box(boxes))
        self._renderer.update_scene(self.data, camera=self.camera_id,
                                    scene_option=self._camera_option)
        self.culling.update(self.data, self.camera_pose())
        keep = self.culling.keep(self._renderer.scene, boxes)  # the geoms each box can show
        img = np.zeros((intr.height, intr.width, 3), np.uint8)
        return img, self._windowed.render(boxes, img, keep)

    def renderer_strings(self) -> dict[str, str]:
        """The hand camera's OpenGL vendor, renderer and version strings
        (:func:`~vs_mujoco.sim.windowed.renderer_strings`), read once, and the
        ``window_route`` the loop's windows are rendered by (``camera.render_window``)."""
        if self._gl_strings is None:
            self._gl_strings = renderer_strings(self._renderer)
        return {**self._gl_strings, "window_route": self.window_route}

    def arm_may_be_in_view(self, box: Box | None = None) -> bool:
        """Whether some geom of the arm may show in the hand camera's image, or in its ``box``
        (image px, half-open) (conservative: its bounding box is not wholly outside the
        frustum, grown by 2 px)."""
        ids = self._arm_geoms
        if not len(ids):
            return False
        R = self.data.geom_xmat[ids].reshape(-1, 3, 3)
        world = self.data.geom_xpos[ids][:, None, :] + np.einsum("gij,gkj->gki", R,
                                                                  self._arm_boxes)
        T = self.camera_pose()
        cam = (world - T[:3, 3]) @ T[:3, :3]  # (G, 8, 3) OpenCV camera frame
        planes = self._frustum if box is None else frustum_normals(
            self.sensor.render_intrinsics, box=box)
        outside = np.any(np.all(cam @ planes.T < 0.0, axis=1), axis=1)  # (G,)
        return not bool(np.all(outside))

    def render_external(self, size: tuple[int, int] = EXTERNAL_RESOLUTION,
                        decorations: list[Polyline] | tuple = ()) -> np.ndarray:
        """The fixed external view of the arm (visual meshes) and targets at the current
        joints, (h, w, 3) uint8 RGB for ``size = (w, h)`` (default 640 x 480), with
        ``decorations``; one :class:`ExternalView` per size, reused."""
        view = self._external.get(size)
        if view is None:
            view = self._external[size] = self.external_view(size)
        return view.render(self.data.qpos, decorations)

    def external_view(self, size: tuple[int, int] = EXTERNAL_RESOLUTION) -> ExternalView:
        """An external-view renderer with its own model and state, for another thread (the
        video's)."""
        return ExternalView(self.scene, size)

    def close(self) -> None:
        """Free the GL contexts (of the external views made by :meth:`render_external`
        too)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        for v in self._external.values():
            v.close()
        self._external = {}

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
