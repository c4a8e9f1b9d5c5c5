"""Shared fixtures: scenes and simulations are built once per test session (compiling and
creating GL contexts is the slow part)."""

import os
import re
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

# the converted visual meshes (vs_mujoco.sim.meshes) go to a cache of this test session, not the
# user's (set before any test imports vs_mujoco.sim.meshes; inherited by worker processes)
if "VS_MUJOCO_CACHE" not in os.environ:
    import atexit
    import shutil

    _cache = tempfile.mkdtemp(prefix="vs_mujoco_test_cache_")
    os.environ["VS_MUJOCO_CACHE"] = _cache
    atexit.register(shutil.rmtree, _cache, True)

from vs_mujoco.scene.robots import PANDA
from vs_mujoco.studies.straight_path import poses_between

sys.path.insert(0, str(Path(__file__).parent))

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


def without_execution_check(scene):
    """The scene with ``planner.check_execution`` off: for the tests of how the controller
    executes a plan, on plans the check would refuse or with a joint command it would
    refuse too (its kinematic run uses the loop's)."""
    from dataclasses import replace

    return replace(scene, planner=replace(scene.planner, check_execution=False))


def slow_time_law(cfg):
    """Controller settings ``cfg`` with the slow time law of the project's earlier defaults
    (camera 0.1 m/s, 0.5 rad/s, 0.2 m/s^2, 1 rad/s^2; joint fractions 0.5 and 0.3): for the
    tests of executions measured under it. At the arm's own limits the arm lags a path's end
    by a few mm, can reach a fast roll's end with a joint at its margin, and its planned branch
    moves faster than the posture rate's cap, so those cases are not the ones described."""
    from dataclasses import replace

    return replace(cfg, max_camera_speed=0.1, max_camera_rotation_speed=0.5,
                   max_camera_acceleration=0.2, max_camera_angular_acceleration=1.0,
                   joint_velocity_fraction=0.5, joint_acceleration_fraction=0.3)


@pytest.fixture(scope="session")
def circles_scene():
    from vs_mujoco.scene.loader import load_scene

    return load_scene(SCENES / "two_circles.toml")


@pytest.fixture(scope="session")
def spheres_scene():
    from vs_mujoco.scene.loader import load_scene

    return load_scene(SCENES / "three_spheres.toml")


@pytest.fixture(scope="session")
def circles_sim(circles_scene):
    from vs_mujoco.sim.simulation import Simulation

    sim = Simulation(circles_scene)
    yield sim, circles_scene
    sim.close()


@pytest.fixture(scope="session")
def quick_sim():
    """The quick scene (320 x 240, three spheres) and a simulation of it."""
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.simulation import Simulation

    scene = load_scene(SCENES / "quick.toml")
    sim = Simulation(scene)
    yield sim, scene
    sim.close()


@pytest.fixture(scope="session")
def spheres_sim(spheres_scene):
    from vs_mujoco.sim.simulation import Simulation

    sim = Simulation(spheres_scene)
    yield sim, spheres_scene
    sim.close()


@pytest.fixture(scope="session")
def circle_poses(circles_scene):
    return poses_between(circles_scene, 50, 0)


@pytest.fixture(scope="session")
def sphere_poses(spheres_scene):
    return poses_between(spheres_scene, 50, 1)


def accel_ratio(record) -> float:
    """Largest |change of the joint command| / (real time between the two commands) over
    the acceleration limit, on every frame (the first: from rest, over its own interval)."""
    v, t = record["qdot_cmd"], record["t"]
    dv = np.diff(np.vstack([np.zeros(7), v]), axis=0)
    dt = np.diff(t)
    dt = np.concatenate([[dt[0]], dt]) if len(dt) else np.array([1.0 / 30])
    return float(np.max(np.abs(dv) / dt[:, None] / np.array(PANDA.acceleration_limits)))


@pytest.fixture
def saved_figures(monkeypatch):
    """The matplotlib figures saved during a test, by file name (``{"success.png": fig}``),
    kept open for their artists to be read back; each is saved as it would be."""
    from matplotlib.figure import Figure

    saved: dict = {}
    save = Figure.savefig

    def record(self, fname, *args, **kwargs):
        # a figure is saved to a temporary sibling (.NAME.XXXXXXXX.tmp) and renamed to NAME
        name = Path(fname).name
        m = re.fullmatch(r"\.(.+)\.[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?", name)
        saved[m.group(1) if m else name] = self
        return save(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return saved


def render_external_view(scene, qpos, size=(160, 120)):
    """One frame of a fresh external view of ``scene`` at ``qpos``: (the closed view, the
    image, the messages of every warning raised while it was made and drawn)."""
    import warnings

    from vs_mujoco.sim.simulation import ExternalView

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        view = ExternalView(scene, size)
        img = view.render(qpos)
        view.close()
    return view, img, [str(x.message) for x in w]


def marker_centroid_errors(sim, color, depths, n=12, seed=0):
    """Move the scene's static ``target_marker`` geom (a 4 mm sphere of RGB ``color``) to
    ``n`` random points in front of ``sim``'s hand camera (image-plane spread +-0.6 x +-0.45,
    depth uniform in ``depths`` [m]) and return, per point, the distance [px] between the
    centroid of its rendered pixels and its analytic image through the scene's K (the brute
    check of the camera model: render vs projection)."""
    import cv2
    import mujoco

    from vs_mujoco.geometry.frames import invert_transform
    from vs_mujoco.geometry.projection import project_sphere
    from vs_mujoco.scene.colours import pixel_box

    intr = sim.scene.camera.intrinsics
    T_wc = sim.camera_pose()
    rng = np.random.default_rng(seed)
    gid = sim.model.geom("target_marker").id
    errs = []
    for _ in range(n):
        p_cam = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.45, 0.45), 1.0]) * \
            rng.uniform(*depths)
        p_world = (T_wc @ np.r_[p_cam, 1.0])[:3]
        # a static world geom: MuJoCo computes its world position at compile time only
        sim.model.geom_pos[gid] = p_world
        mujoco.mj_forward(sim.model, sim.data)
        sim.data.geom_xpos[gid] = p_world
        ys, xs = np.nonzero(cv2.inRange(sim.render_camera(), *pixel_box(color)) > 0)
        assert len(xs) > 20
        e = project_sphere((invert_transform(T_wc) @ np.r_[p_world, 1])[:3],
                           0.004).ellipse.to_pixels(intr)
        errs.append(float(np.hypot(xs.mean() - e.xc, ys.mean() - e.yc)))
    return errs
