"""The scene generators for every robot (``vs-mujoco sweep --robot``): each family's scenes
are the robot's, load and resolve with its kinematics, and the Panda's files are written as
before (no model line)."""

import numpy as np
import pytest

from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.robots import PANDA, UR5
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.families import family_scene


@pytest.mark.parametrize("family, kind", [("easy", "spheres"), ("fov", "spheres"),
                                          ("rotation", "circles")])
def test_ur5_family_scenes_are_the_ur5s_and_reachable(tmp_path, family, kind):
    """A UR5 scene of each family: model = "ur5" in the file, six initial joint angles
    inside the limits, the desired view reached by the UR5's IK, both views away from its
    singular configurations."""
    from vs_mujoco.servo.control import SINGULAR_REGION
    from vs_mujoco.sim.robot import Kinematics

    p = family_scene(family, kind, 9400, tmp_path, robot=UR5)
    assert 'model = "ur5"' in p.read_text()
    s = load_scene(p)
    assert s.robot is UR5 and s.initial_q.shape == (6,)
    kin = Kinematics(s.camera.T_hand_camera, UR5)
    v = resolve_views(s, kin)
    for q in (v.q_initial, v.q_desired):
        assert kin.limit_margin(q) > 0 and kin.jacobian_smin(q) >= SINGULAR_REGION


def test_panda_scenes_have_no_model_line(tmp_path):
    p = family_scene("easy", "spheres", 9400, tmp_path)
    assert "model" not in p.read_text()
    s = load_scene(p)
    assert s.robot is PANDA and np.asarray(s.initial_q).shape == (7,)


def test_an_unknown_robot_is_refused_before_any_work(tmp_path):
    from vs_mujoco.exceptions import InvalidArgumentError
    from vs_mujoco.studies.sweep import run_sweep

    with pytest.raises(InvalidArgumentError, match="robot must be one of panda, ur5"):
        run_sweep("spheres", 1, 0, tmp_path / "s", robot="kuka", progress=False)
    assert not (tmp_path / "s").exists()
