"""The two ends of a task: initial and desired joint angles and camera poses of a scene.

:func:`resolve_views` finishes the scene's validation with the robot in the loop: joint
angles inside the limits, the desired displacement reachable by inverse kinematics, and every
target in front of the camera and entirely inside the image at both ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import (
    InvalidArgumentError,
    ProjectionError,
    SceneError,
    UnreachablePoseError,
)
from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.projection import sphere_cone_gap
from vs_mujoco.geometry.targets import fov_margin_px, project_targets
from vs_mujoco.scene.settings import MAX_SEGMENTS, Scene
from vs_mujoco.sim.robot import Kinematics

__all__ = ["CONTINUATION_POSES", "Views", "check_budget", "check_targets_in_view",
           "desired_configuration", "resolve_views"]


@dataclass(frozen=True)
class Views:
    """Initial and desired configurations.

    Attributes:
        q_initial, q_desired: joint angles [rad] (n,), n the scene robot's joints.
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
                             f"{kin.robot.arm_joints[i]} = {v:.4f} rad is outside its limits "
                             f"[{lo:.4f}, {hi:.4f}]; choose an angle inside them")


def check_targets_in_view(scene: Scene, T_world_camera: np.ndarray, which: str,
                          fld: str) -> list[float]:
    """Every target in front of the camera and inside the image (true K); margins in px.

    ``fld`` is the scene field that sets this view (``robot.initial_q``, ``desired.q`` or
    ``desired.displacement``); errors are reported on the target's field and name both.

    Raises:
        SceneError: a target has no image (behind the camera, the camera inside a sphere, ...),
            is not entirely inside the image, or two sphere images overlap.
    """
    intr = scene.camera.intrinsics
    margins = []
    projs = []
    for i, t in enumerate(scene.targets):
        try:
            p = project_targets([t], T_world_camera)[0]
        except ProjectionError as e:
            raise SceneError(str(scene.path), f"targets[{i}]",
                             f"in the {which} view (set by {fld}), {e}; move the target "
                             f"(targets[{i}].center, .radius) or change {fld}") from None
        m = fov_margin_px(p, intr)
        if not np.isfinite(m) or m < 0:
            out = "is not in the image" if not np.isfinite(m) else f"is {-m:.1f} px outside it"
            raise SceneError(str(scene.path), f"targets[{i}]",
                             f"target {t.name!r} {out}: it must lie entirely inside the "
                             f"{intr.width} x {intr.height} image in the {which} view (set by "
                             f"{fld}); move the target, change {fld}, or check "
                             "camera.intrinsics and camera.resolution")
        margins.append(m)
        projs.append(p)
    spheres = [(i, t) for i, t in enumerate(scene.targets) if t.kind == "sphere"]
    T_cw = invert_transform(T_world_camera)
    for k, (i, a) in enumerate(spheres):
        for j, b in spheres[:k]:
            oa = T_cw[:3, :3] @ a.center + T_cw[:3, 3]
            ob = T_cw[:3, :3] @ b.center + T_cw[:3, 3]
            if sphere_cone_gap(oa, a.radius, ob, b.radius) <= 0:
                raise SceneError(str(scene.path), f"targets[{i}]",
                                 f"spheres {b.name!r} (targets[{j}]) and {a.name!r} overlap in "
                                 f"the {which} view (one occludes the other); move them or "
                                 f"change {fld}")
    return margins


def check_budget(scene: Scene, views: Views) -> None:
    """Reject, before any work, a scene whose path would be cut into an absurd number of
    tracked segments: the straight path alone (the shortest) gives
    ``length / planner.segment_length`` of them, at most
    :data:`~vs_mujoco.scene.settings.MAX_SEGMENTS`.

    Raises:
        SceneError: on ``planner.segment_length``, with the smallest usable value.
    """
    length = float(np.linalg.norm(views.T_initial_desired[:3, 3]))
    seg = length / scene.planner.segment_length
    if seg > MAX_SEGMENTS:
        raise SceneError(str(scene.path), "planner.segment_length",
                         f"{scene.planner.segment_length:g} m cuts the {length:.4g} m path into "
                         f"{seg:.3g} segments, more than the {MAX_SEGMENTS} allowed; use "
                         f"segment_length >= {length / MAX_SEGMENTS:.3g} m, e.g. "
                         "segment_length = 0.02")


#: poses of the straight camera path the arm follows to the desired view when the IK from the
#: initial configuration does not reach it (:func:`desired_configuration`)
CONTINUATION_POSES = 40


def desired_configuration(kin: Kinematics, T_world_initial: np.ndarray,
                          T_world_desired: np.ndarray, q_initial: np.ndarray) -> np.ndarray:
    """Joint angles (n,) [rad] placing the camera at ``T_world_desired`` (4, 4): the IK from
    ``q_initial``; where that stalls short of the pose (a 6-joint arm's Gauss-Newton from
    several radians away can end in a local minimum), the configuration the arm reaches by
    continuation along the straight camera path from ``T_world_initial``
    (:meth:`Kinematics.follow_poses`, :data:`CONTINUATION_POSES` poses).

    Raises:
        UnreachablePoseError: neither reaches the pose (the IK's error).
    """
    try:
        return kin.solve_ik(T_world_desired, q_initial)
    except UnreachablePoseError as e:
        first = e
    D = invert_transform(T_world_initial) @ T_world_desired
    poses = PolynomialPath(D, 2, 2).poses(np.linspace(0.0, 1.0, CONTINUATION_POSES))
    qs, stop, _ = kin.follow_poses(T_world_initial @ poses[1:], q_initial, limit_margin=0.05)
    if stop is not None:
        raise first
    return qs[-1]


def resolve_views(scene: Scene, kin: Kinematics | None = None) -> Views:
    """Initial and desired joint angles and camera poses, validated.

    Raises:
        SceneError: a joint angle is outside the limits, the desired displacement cannot be
            reached (the message gives the IK residual), a target is not fully in view, or the
            path would have more segments than the run has frames.
        InvalidArgumentError: ``kin`` is another robot's than the scene's.
    """
    kin = kin or Kinematics(scene.camera.T_hand_camera, scene.robot)
    if kin.robot != scene.robot:
        raise InvalidArgumentError(f"the kinematics are the {kin.robot.title}'s, the scene "
                                   f"{scene.name!r} is the {scene.robot.title}'s")
    _check_limits(scene, kin, scene.initial_q, "robot.initial_q")
    T_wi = kin.camera_pose(scene.initial_q)
    if scene.desired.q is not None:
        _check_limits(scene, kin, scene.desired.q, "desired.q")
        q_des = scene.desired.q.copy()
        fld = "desired.q"
    else:
        T_wd_goal = T_wi @ scene.desired.T_initial_desired
        try:
            q_des = desired_configuration(kin, T_wi, T_wd_goal, scene.initial_q)
        except UnreachablePoseError as e:
            raise SceneError(str(scene.path), "desired.displacement",
                             f"unreachable: {e}; use a smaller displacement or another "
                             "robot.initial_q") from None
        fld = "desired.displacement"
    T_wd = kin.camera_pose(q_des)
    check_targets_in_view(scene, T_wi, "initial", "robot.initial_q")
    check_targets_in_view(scene, T_wd, "desired", fld)
    views = Views(scene.initial_q.copy(), q_des, T_wi, T_wd)
    check_budget(scene, views)
    return views
