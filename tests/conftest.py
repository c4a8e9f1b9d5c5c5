"""Shared fixtures: scenes and simulations are built once per test session (compiling and
creating GL contexts is the slow part)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


@pytest.fixture(scope="session")
def circles_scene():
    from vs_mujoco.scene import load_scene

    return load_scene(SCENES / "two_circles.toml")


@pytest.fixture(scope="session")
def spheres_scene():
    from vs_mujoco.scene import load_scene

    return load_scene(SCENES / "three_spheres.toml")


@pytest.fixture(scope="session")
def circles_sim(circles_scene):
    from vs_mujoco.simulation import Simulation

    sim = Simulation(circles_scene)
    yield sim, circles_scene
    sim.close()


@pytest.fixture(scope="session")
def quick_sim():
    """The quick scene (320 x 240, three spheres) and a simulation of it."""
    from vs_mujoco.scene import load_scene
    from vs_mujoco.simulation import Simulation

    scene = load_scene(SCENES / "quick.toml")
    sim = Simulation(scene)
    yield sim, scene
    sim.close()


@pytest.fixture(scope="session")
def spheres_sim(spheres_scene):
    from vs_mujoco.simulation import Simulation

    sim = Simulation(spheres_scene)
    yield sim, spheres_scene
    sim.close()


def _poses_between(scene, n, seed):
    """Random joint configurations near the straight joint path between the two views that
    keep every target fully in view (>= 3 px from the border) and the spheres apart."""
    from vs_mujoco.exceptions import ProjectionError
    from vs_mujoco.robot import Kinematics
    from vs_mujoco.targets import fov_margin_px, project_targets
    from vs_mujoco.views import resolve_views

    kin = Kinematics(scene.camera.T_hand_camera)
    v = resolve_views(scene, kin)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a = rng.uniform(0, 1)
        q = (1 - a) * v.q_initial + a * v.q_desired + rng.normal(scale=0.05, size=7)
        try:
            projs = project_targets(scene.targets, kin.camera_pose(q))
        except ProjectionError:
            continue
        if min(fov_margin_px(p, scene.camera.intrinsics) for p in projs) < 3:
            continue
        if scene.targets[0].kind == "sphere" and not _spheres_apart(projs):
            continue
        out.append(q)
    return out


def _spheres_apart(projs, gap=3e-3):
    for i in range(len(projs)):
        for j in range(i):
            ei, ej = projs[i].ellipse, projs[j].ellipse
            d = np.hypot(ei.xc - ej.xc, ei.yc - ej.yc)
            if d < ei.semi_axes[0] + ej.semi_axes[0] + gap:
                return False
    return True


@pytest.fixture(scope="session")
def circle_poses(circles_scene):
    return _poses_between(circles_scene, 50, 0)


@pytest.fixture(scope="session")
def sphere_poses(spheres_scene):
    return _poses_between(spheres_scene, 50, 1)
