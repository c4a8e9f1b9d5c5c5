"""The two ends of a task: initial and desired joint angles and camera poses of a scene.

:func:`resolve_views` finishes the scene's validation with the robot in the loop: joint
angles inside the limits, the desired displacement reachable by inverse kinematics, and every
target in front of the camera and entirely inside the image at both ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .exceptions import ProjectionError, SceneError, UnreachablePoseError
from .frames import invert_transform
from .projection import sphere_cone_gap
from .robot import Kinematics
from .scene import Scene
from .targets import fov_margin_px, project_targets


@dataclass(frozen=True)
class Views:
    """Initial and desired configurations.

    Attributes:
        q_initial, q_desired: joint angles [rad] (7,).
        T_world_initial, T_world_desired: camera poses (4, 4), OpenCV axes, world frame.
    """

    q_initial: np.ndarray
    q_desired: np.ndarray
    T_world_initial: np.ndarray
    T_world_desired: np.ndarray

    @property
    def T_initial_desired(self) -> np.ndarray:
        """The true displacement {R, t}: desired camera pose in the initial camera frame."""
        return invert_transform(self.T_world_initial) @ self.T_world_desired


def _check_limits(scene: Scene, kin: Kinematics, q: np.ndarray, fld: str) -> None:
    for i, (lo, hi, v) in enumerate(zip(kin.q_lower, kin.q_upper, q, strict=True)):
        if not lo <= v <= hi:
            raise SceneError(str(scene.path), f"{fld}[{i}]",
                             f"panda_joint{i + 1} = {v:.4f} rad is outside its limits "
                             f"[{lo:.4f}, {hi:.4f}]; choose an angle inside them")


def check_targets_in_view(scene: Scene, T_world_camera: np.ndarray, which: str,
                          fld: str) -> list[float]:
    """Every target in front of the camera and inside the image (true K); margins in px."""
    intr = scene.camera.intrinsics
    try:
        projs = project_targets(scene.targets, T_world_camera)
    except ProjectionError as e:
        raise SceneError(str(scene.path), fld, f"in the {which} view, {e}; move the target "
                         "or the camera so that it is in front of the camera") from None
    margins = []
    for t, p in zip(scene.targets, projs, strict=True):
        m = fov_margin_px(p, intr)
        if m < 0:
            raise SceneError(str(scene.path), fld,
                             f"target {t.name!r} is not entirely inside the {intr.width}x"
                             f"{intr.height} image in the {which} view ({-m:.1f} px outside); "
                             "move it or change the view")
        margins.append(m)
    spheres = [(t, p) for t, p in zip(scene.targets, projs, strict=True) if t.kind == "sphere"]
    T_cw = invert_transform(T_world_camera)
    for i, (a, _) in enumerate(spheres):
        for b, _ in spheres[:i]:
            oa = T_cw[:3, :3] @ a.center + T_cw[:3, 3]
            ob = T_cw[:3, :3] @ b.center + T_cw[:3, 3]
            if sphere_cone_gap(oa, a.radius, ob, b.radius) <= 0:
                raise SceneError(str(scene.path), fld,
                                 f"spheres {b.name!r} and {a.name!r} overlap in the {which} "
                                 "view (one occludes the other); change the view or move them")
    return margins


def resolve_views(scene: Scene, kin: Kinematics | None = None) -> Views:
    """Initial and desired joint angles and camera poses, validated.

    Raises:
        SceneError: a joint angle is outside the limits, the desired displacement cannot be
            reached (the message gives the IK residual), or a target is not fully in view.
    """
    kin = kin or Kinematics(scene.camera.T_hand_camera)
    _check_limits(scene, kin, scene.initial_q, "robot.initial_q")
    T_wi = kin.camera_pose(scene.initial_q)
    if scene.desired.q is not None:
        _check_limits(scene, kin, scene.desired.q, "desired.q")
        q_des = scene.desired.q.copy()
        fld = "desired.q"
    else:
        T_wd_goal = T_wi @ scene.desired.T_initial_desired
        try:
            q_des = kin.solve_ik(T_wd_goal, scene.initial_q)
        except UnreachablePoseError as e:
            raise SceneError(str(scene.path), "desired.displacement",
                             f"unreachable: {e}; use a smaller displacement or another "
                             "robot.initial_q") from None
        fld = "desired.displacement"
    T_wd = kin.camera_pose(q_des)
    check_targets_in_view(scene, T_wi, "initial", "robot.initial_q")
    check_targets_in_view(scene, T_wd, "desired", fld)
    return Views(scene.initial_q.copy(), q_des, T_wi, T_wd)
