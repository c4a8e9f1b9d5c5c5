"""The [robot] table and the robot descriptions (vs_mujoco.scene.robots): the model chosen by
name, its defaults (initial configuration, camera mount), and the errors naming the field."""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from vs_mujoco.exceptions import SceneError
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.robots import PANDA, ROBOTS, UR5, robot_named

SCENES = Path(__file__).resolve().parents[2] / "scenes"
BASE = (SCENES / "two_circles.toml").read_text()
PANDA_Q = "initial_q = [-1.42, -0.708, 1.049, -1.325, 1.557, 1.561, -0.25]"


def _scene(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_scene(p)


def test_a_scene_without_model_is_the_pandas():
    s = load_scene(SCENES / "two_circles.toml")
    assert s.robot is PANDA and s.initial_q.shape == (7,)


def test_the_ur5_scenes_are_the_ur5s():
    for name in ("ur5_two_circles", "ur5_three_spheres"):
        s = load_scene(SCENES / f"{name}.toml")
        assert s.robot is UR5 and s.initial_q.shape == (6,)


def test_model_defaults_its_initial_configuration_and_camera_mount(tmp_path):
    """model = "ur5" alone: the UR5's default initial configuration and its mount on tool0
    (translation (0.05, 0, 0.03) m, no rotation)."""
    s = _scene(tmp_path, BASE.replace(PANDA_Q, 'model = "ur5"'))
    assert s.robot is UR5
    np.testing.assert_array_equal(s.initial_q, UR5.initial_q)
    np.testing.assert_array_equal(s.camera.T_hand_camera[:3, 3], [0.05, 0.0, 0.03])
    np.testing.assert_array_equal(s.camera.T_hand_camera[:3, :3], np.eye(3))
    # the Panda's mount is another
    p = load_scene(SCENES / "two_circles.toml")
    np.testing.assert_array_equal(p.camera.T_hand_camera[:3, 3], [0.05, 0.0, 0.11])


def test_the_mount_is_overridden_by_hand_eye(tmp_path):
    text = BASE.replace(PANDA_Q, 'model = "ur5"').replace(
        "seed = 0", "seed = 0\nhand_eye = { translation = [0.0, 0.06, 0.02] }")
    s = _scene(tmp_path, text)
    np.testing.assert_array_equal(s.camera.T_hand_camera[:3, 3], [0.0, 0.06, 0.02])


@pytest.mark.parametrize("text, field, words", [
    (BASE.replace(PANDA_Q, 'model = "ur10"'), "robot.model", "'panda', 'ur5'"),
    (BASE.replace(PANDA_Q, "model = 5"), "robot.model", "got 5"),
    (BASE.replace(PANDA_Q, 'model = "ur5"\n' + PANDA_Q), "robot.initial_q",
     "6 numbers, one per joint of the Universal Robots UR5 (shoulder_pan_joint"),
    (BASE.replace(PANDA_Q, "initial_q = [0, 0, 0, 0, 0, 0]"), "robot.initial_q",
     "7 numbers, one per joint of the Franka Emika Panda"),
    (BASE.replace(PANDA_Q, 'model = "ur5"\nrobot = 1'), "robot.robot", "unknown key"),
    (re.sub(r"displacement = .*", "q = [0, 0, 0, -1, 0, 1, 0]",
            BASE.replace(PANDA_Q, 'model = "ur5"')), "desired.q", "list of 6"),
])
def test_robot_errors_name_the_field(tmp_path, text, field, words):
    with pytest.raises(SceneError) as e:
        _scene(tmp_path, text)
    assert e.value.field == field and words in str(e.value), str(e.value)


def test_a_joint_outside_the_limits_is_named_by_its_urdf_name(tmp_path):
    from vs_mujoco.sim.views import resolve_views

    s = _scene(tmp_path, BASE.replace(PANDA_Q, 'model = "ur5"\n'
                                      "initial_q = [0.9, -1.5, 3.5, -2.4, -1.5, -1.7]"))
    with pytest.raises(SceneError, match=r"elbow_joint = 3\.5000 rad is outside its limits"):
        resolve_views(s)


def test_descriptions_refuse_lists_of_the_wrong_length():
    with pytest.raises(ValueError, match="jerk_limits has 5 values for 6 joints"):
        dataclasses.replace(UR5, jerk_limits=UR5.jerk_limits[:5])
    with pytest.raises(ValueError, match="end_turns' joints"):
        dataclasses.replace(UR5, end_turns=((6, 1.0),))


def test_robot_named_lists_the_robots():
    assert robot_named("ur5") is UR5
    with pytest.raises(KeyError, match="panda, ur5"):
        robot_named("kuka")
    assert list(ROBOTS) == ["panda", "ur5"]


def test_the_camera_caps_are_the_robots_unless_the_scene_sets_them(tmp_path):
    """A Panda scene: Franka's published Cartesian limits (the ControllerConfig defaults, so
    nothing changes for it); a UR5 scene: no caps (NO_CAP on all four); a cap the scene sets
    is kept on either arm, the others stay the robot's."""
    from vs_mujoco.scene.robots import NO_CAP
    from vs_mujoco.scene.settings import ControllerConfig

    caps = ("max_camera_speed", "max_camera_rotation_speed", "max_camera_acceleration",
            "max_camera_angular_acceleration")
    datasheet = (1.7, 2.5, 13.0, 25.0)  # m/s, rad/s, m/s^2, rad/s^2
    assert tuple(getattr(ControllerConfig(), k) for k in caps) == datasheet
    p = load_scene(SCENES / "two_circles.toml")
    assert tuple(getattr(p.controller, k) for k in caps) == datasheet
    assert PANDA.camera_caps() == dict(zip(caps, datasheet, strict=True))
    u = _scene(tmp_path, BASE.replace(PANDA_Q, 'model = "ur5"'))
    assert UR5.camera_limits is None
    assert tuple(getattr(u.controller, k) for k in caps) == (NO_CAP,) * 4
    for robot, text in (("panda", BASE), ("ur5", BASE.replace(PANDA_Q, 'model = "ur5"'))):
        set_one = (text.replace("[controller]", "[controller]\nmax_camera_speed = 0.3")
                   if "[controller]" in text else text + "\n[controller]\nmax_camera_speed = 0.3\n")
        s = _scene(tmp_path, set_one)
        assert s.controller.max_camera_speed == 0.3, robot
        expect = 2.5 if robot == "panda" else NO_CAP
        assert s.controller.max_camera_rotation_speed == expect, robot
