"""The arms a scene can choose (``[robot] model``): one :class:`RobotDescription` each.

A description is plain data: where the arm's URDF lies in the installed ``example-robot-data``
package, which of its joints are the arm's (the others are locked), the flange the camera is
mounted on, the default mount, the limits the URDF does not give (acceleration, jerk), the
velocity servos' gains, a default initial configuration and the camera caps the maker publishes
(:class:`CameraLimits`, the time law's defaults). :mod:`vs_mujoco.sim.robot` builds the
Pinocchio model and :mod:`vs_mujoco.sim.model` the MuJoCo model from it; the joint position and
velocity limits and the efforts are read from the URDF. Adding an arm is adding a description
to :data:`ROBOTS` (and its tests, which run every check for each entry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vs_mujoco.scene.fields import FieldReader, toml_value

__all__ = ["DEFAULT_ROBOT", "NO_CAP", "PANDA", "ROBOTS", "UR5", "CameraLimits",
           "RobotDescription", "read_robot", "robot_named"]

#: the camera caps of an arm whose maker publishes none [m/s, rad/s, m/s^2, rad/s^2]: far
#: above anything a joint-limited arm reaches, so only the joint limits bind
NO_CAP = 1e3


@dataclass(frozen=True)
class CameraLimits:
    """An arm's published Cartesian limits at its flange, the defaults of the time law's
    camera caps (``[controller] max_camera_speed`` and the three after it).

    Attributes:
        speed: translational speed [m/s].
        rotation_speed: rotational speed [rad/s].
        acceleration: translational acceleration [m/s^2].
        angular_acceleration: rotational acceleration [rad/s^2].
    """

    speed: float
    rotation_speed: float
    acceleration: float
    angular_acceleration: float

    def controller_fields(self) -> dict[str, float]:
        """The ``[controller]`` fields (:class:`vs_mujoco.scene.settings.ControllerConfig`)
        these limits are the defaults of, by name."""
        return {"max_camera_speed": self.speed,
                "max_camera_rotation_speed": self.rotation_speed,
                "max_camera_acceleration": self.acceleration,
                "max_camera_angular_acceleration": self.angular_acceleration}


@dataclass(frozen=True)
class RobotDescription:
    """One arm (joint order: base to flange; n = len(arm_joints)).

    Attributes:
        name: the scene file's ``[robot] model`` value.
        title: a human name, for messages and documents.
        urdf: the URDF's path inside ``share/example-robot-data`` (``package://
            example-robot-data/`` in the URDF names that folder).
        root_link: the first link of the arm, attached to the world (the world frame is its
            frame: the robot base frame, z up).
        arm_joints: the n revolute joints the controller drives.
        locked_joints: joints of the URDF held at zero (the Panda's fingers, closed).
        flange: the link the camera is mounted on (``T_flange_camera`` is given in its frame).
        hand_eye_translation: default camera position [m] in ``flange`` (3,).
        hand_eye_rotvec: default camera orientation in ``flange``, a rotation vector [rad]
            (3,), OpenCV camera axes (zero: the optical axis along the flange's +z).
        acceleration_limits: per joint [rad/s^2] (n,).
        jerk_limits: per joint [rad/s^3] (n,).
        servo_kv: MuJoCo velocity-servo gains [N m s/rad] per joint (n,).
        joint_armature: reflected rotor inertia [kg m^2] added to every joint in MuJoCo.
        initial_q: default initial configuration [rad] (n,), when a scene gives none.
        end_turns: (0-based joint, turn [rad]) pairs, in order: the seeds of the other end
            configurations the planner tries (:func:`vs_mujoco.planning.arm.
            arm_end_candidates`) are the desired view's configuration with that joint
            turned. The Panda: joints 7 and 5 by one or two radians (a large camera roll holds
            them at their margins; its self-motion reaches other branches). A 6-joint arm has
            finitely many configurations per pose: a whole turn of a joint whose range spans
            more than 2 pi is another one.
        reach_m: about how far [m] the camera reaches from the base (messages only).
        config_sigma: std [rad] of the joint noise around the base configurations in the
            random scene generator.
        base_configurations: configurations [rad] (each (n,)) the random scenes' initial
            configurations are drawn around (:mod:`vs_mujoco.studies.random_scenes`).
        camera_limits: the maker's published Cartesian limits, the defaults of the scene's
            camera caps; None where the maker publishes none: the caps default to
            :data:`NO_CAP` (:meth:`camera_caps`) and only the joint limits bind.
    """

    name: str
    title: str
    urdf: str
    root_link: str
    arm_joints: tuple[str, ...]
    locked_joints: tuple[str, ...]
    flange: str
    hand_eye_translation: tuple[float, float, float]
    hand_eye_rotvec: tuple[float, float, float]
    acceleration_limits: tuple[float, ...]
    jerk_limits: tuple[float, ...]
    servo_kv: tuple[float, ...]
    joint_armature: float
    initial_q: tuple[float, ...]
    end_turns: tuple[tuple[int, float], ...]
    reach_m: float
    base_configurations: tuple[tuple[float, ...], ...]
    config_sigma: float = 0.12
    camera_limits: CameraLimits | None = None

    @property
    def dof(self) -> int:
        """The number of arm joints n."""
        return len(self.arm_joints)

    def camera_caps(self, given: dict[str, Any] | None = None) -> dict[str, Any]:
        """The default camera caps of a scene on this arm, by ``[controller]`` field name:
        :attr:`camera_limits`, or :data:`NO_CAP` for each where it is None; those named in
        ``given`` (the scene file's ``[controller]`` table) left out."""
        lim = self.camera_limits or CameraLimits(NO_CAP, NO_CAP, NO_CAP, NO_CAP)
        return {k: v for k, v in lim.controller_fields().items() if k not in (given or {})}

    def __post_init__(self) -> None:
        n = self.dof
        for what in ("acceleration_limits", "jerk_limits", "servo_kv", "initial_q"):
            if len(getattr(self, what)) != n:
                raise ValueError(f"robot {self.name!r}: {what} has "
                                 f"{len(getattr(self, what))} values for {n} joints")
        if any(len(q) != n for q in self.base_configurations) or not self.base_configurations:
            raise ValueError(f"robot {self.name!r}: base_configurations need {n} values each")
        if any(not 0 <= j < n for j, _ in self.end_turns):
            raise ValueError(f"robot {self.name!r}: end_turns' joints must lie in [0, {n})")


#: Franka Emika Panda (7 joints). Acceleration and jerk: Franka's published joint limits
#: (Franka Control Interface documentation); the camera caps: its published Cartesian limits
#: (same documentation, "Limits for Panda"; libfranka's kMaxTranslationalVelocity,
#: kMaxRotationalVelocity, kMaxTranslationalAcceleration, kMaxRotationalAcceleration):
#: 1.7 m/s, 2.5 rad/s, 13 m/s^2, 25 rad/s^2. The camera 5 cm beside the fingertips, level
#: with them, optical axis along the hand's +z (neither hand nor fingers in view).
PANDA = RobotDescription(
    name="panda", title="Franka Emika Panda",
    urdf="robots/panda_description/urdf/panda.urdf",
    root_link="panda_link0",
    arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
    flange="panda_hand",
    hand_eye_translation=(0.05, 0.0, 0.11), hand_eye_rotvec=(0.0, 0.0, 0.0),
    acceleration_limits=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    jerk_limits=(7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
    servo_kv=(400.0, 400.0, 300.0, 300.0, 100.0, 100.0, 60.0),
    joint_armature=0.1,
    initial_q=(-1.42, -0.708, 1.049, -1.325, 1.557, 1.561, -0.25),
    end_turns=((6, 1.0), (6, -1.0), (6, 2.0), (6, -2.0),
               (4, 1.0), (4, -1.0), (4, 2.0), (4, -2.0)),
    reach_m=0.85,
    base_configurations=((-1.42, -0.708, 1.049, -1.325, 1.557, 1.561, -0.25),
                         (0.334, -0.614, 0.807, -1.495, 0.545, 1.761, -0.213)),
    camera_limits=CameraLimits(speed=1.7, rotation_speed=2.5, acceleration=13.0,
                               angular_acceleration=25.0))

_TURN = 2.0 * math.pi

#: Universal Robots UR5 (6 joints, no self-motion), ``ur5_robot.urdf`` (joint ranges of
#: +-2 pi, the elbow +-pi). Universal Robots publishes no per-joint acceleration or jerk
#: limit; these are chosen within the Panda's range (the velocity limit, 3.15 rad/s, is then
#: reached in 0.2-0.3 s). No camera caps: UR's tool speed limit is a safety setting of each
#: installation (the user manual's "General Limits"), not a property of the arm, so only the
#: joint limits bind unless a scene sets caps. The camera on the tool flange (``tool0``,
#: z out of the flange), 5 cm off its axis and 3 cm out, looking along the flange's +z. The
#: configurations are those of scenes/ur5_two_circles.toml and ur5_three_spheres.toml: the
#: camera 0.6 m above the floor looking 35-50 deg down, as the Panda's in the paper scenes.
UR5 = RobotDescription(
    name="ur5", title="Universal Robots UR5",
    urdf="robots/ur_description/urdf/ur5_robot.urdf",
    root_link="base_link",
    arm_joints=("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                "wrist_2_joint", "wrist_3_joint"),
    locked_joints=(),
    flange="tool0",
    hand_eye_translation=(0.05, 0.0, 0.03), hand_eye_rotvec=(0.0, 0.0, 0.0),
    acceleration_limits=(10.0, 10.0, 10.0, 15.0, 15.0, 15.0),
    jerk_limits=(5000.0, 5000.0, 5000.0, 7500.0, 7500.0, 7500.0),
    servo_kv=(600.0, 600.0, 400.0, 100.0, 100.0, 60.0),
    joint_armature=0.1,
    initial_q=(0.958, -1.571, 1.475, -2.427, -1.477, -1.751),
    end_turns=((5, _TURN), (5, -_TURN), (3, _TURN), (3, -_TURN), (0, _TURN), (0, -_TURN)),
    reach_m=0.95,
    base_configurations=((0.958, -1.571, 1.475, -2.427, -1.477, -1.751),
                         (0.221, -1.524, 1.348, -2.021, -1.828, -2.149)))

#: every description, by its scene-file name
ROBOTS: dict[str, RobotDescription] = {r.name: r for r in (PANDA, UR5)}
DEFAULT_ROBOT = PANDA


def robot_named(name: str) -> RobotDescription:
    """The description called ``name`` (a key of :data:`ROBOTS`).

    Raises:
        KeyError: no such robot (the message lists the names).
    """
    try:
        return ROBOTS[name]
    except KeyError:
        raise KeyError(f"no robot {name!r}; the robots are {', '.join(ROBOTS)}") from None


def read_robot(ctx: FieldReader, data: dict[str, Any]) -> tuple[RobotDescription, np.ndarray]:
    """The ``[robot]`` table of a scene file: ``model`` (a name in :data:`ROBOTS`, default
    ``panda``) and ``initial_q`` (one angle per arm joint [rad], default the description's).

    Raises:
        SceneError: an unknown model, or an initial_q of the wrong length (the message names
            the robot's joints).
    """
    rob = ctx.table(data, "robot", {"model", "initial_q"}, required=True)
    name = rob.get("model", DEFAULT_ROBOT.name)
    if not isinstance(name, str) or name not in ROBOTS:
        raise ctx.err("robot.model", f"must be one of {', '.join(map(repr, ROBOTS))}, got "
                      f"{toml_value(name)}; e.g. model = \"{DEFAULT_ROBOT.name}\"")
    robot = ROBOTS[name]
    q = rob.get("initial_q", list(robot.initial_q))
    if isinstance(q, list) and len(q) != robot.dof:
        raise ctx.err("robot.initial_q", f"must be a list of {robot.dof} numbers, one per "
                      f"joint of the {robot.title} ({', '.join(robot.arm_joints)}), got a list "
                      f"of length {len(q)}")
    return robot, ctx.vector({"initial_q": q}, "initial_q", "robot", robot.dof)
