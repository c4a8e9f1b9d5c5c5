"""The estimate stage (pipeline/estimate.py) on the quick scene: the measured features
against the spheres' silhouettes projected point by point and normalised with the K the
stage names, the noise's bound, the estimate against the scene file's displacement, the
simulation left as it was, and the choice of a reachable candidate with the arm's answer
known (a pose 1.5 m away is beyond the Panda's reach)."""

import dataclasses
import tomllib

import numpy as np
import pytest
from brute_force import polygon_moments, project, sphere_silhouette_rays
from conftest import SCENES

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.frames import transform_from_rotvec
from vs_mujoco.perception.estimation import Estimate, VvsRun
from vs_mujoco.pipeline.estimate import estimate_scene, measure, prefer_reachable
from vs_mujoco.scene.settings import default_layout
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views


@pytest.fixture
def quick(quick_sim):
    """The shared quick simulation, its joints put back as they were after the test."""
    sim, scene = quick_sim
    q = sim.q.copy()
    yield sim, scene
    sim.set_q(q)


def _analytic_px(scene, T_wc):
    """Each sphere's image centroid [px, true K] from 4000 tangent rays projected one by
    one (Green's theorem on the polygon)."""
    Ti = np.linalg.inv(T_wc)
    out = []
    for g in scene.targets:
        _, cx, cy, *_ = polygon_moments(project(sphere_silhouette_rays(
            Ti[:3, :3] @ g.center + Ti[:3, 3], g.radius)))
        out.append(scene.camera.intrinsics.normalised_to_pixels(np.array([cx, cy])))
    return np.array(out)


def test_measured_features_and_their_noise(quick):
    """At the desired view: the centroids (normalised with the estimated K, as the stage
    documents) back in px through that K are the rendered spheres' centroids within 0.3 px
    of the analytic ones; with noise a = 1 px every pixel length moves by at most 1 px, and
    not by zero."""
    sim, scene = quick
    views = resolve_views(scene)
    sim.set_q(views.q_desired)
    lay = default_layout(scene.targets)
    m0 = measure(sim, scene, lay, np.random.default_rng(0), noise_px=0.0)
    K = scene.camera.intrinsics_estimate
    got = np.array([K.normalised_to_pixels(m0.features[lay.target_index == i][:2])
                    for i in range(len(scene.targets))])
    np.testing.assert_allclose(got, _analytic_px(scene, views.T_world_desired), atol=0.3)
    assert m0.image.shape == (scene.camera.intrinsics.height, scene.camera.intrinsics.width, 3)
    assert [d.status for d in m0.detections] == ["ok"] * len(scene.targets)
    m1 = measure(sim, scene, lay, np.random.default_rng(1), noise_px=1.0)

    def lengths(s):
        return lay.pixel_lengths(lay.to_pixels(s, K))

    d = lengths(m1.features) - lengths(m0.features)
    assert np.all(np.abs(d) <= 1.0 + 1e-9) and np.all(d != 0)
    mt = measure(sim, scene, lay, np.random.default_rng(0), noise_px=0.0,
                 intr=scene.camera.intrinsics)
    got_t = np.array([scene.camera.intrinsics.normalised_to_pixels(
        mt.features[lay.target_index == i][:2]) for i in range(len(scene.targets))])
    np.testing.assert_allclose(got_t, got, atol=1e-9)  # the same pixels, another K


def test_the_estimate_against_the_scene_file(quick):
    """Without noise, with the true K: within 1 mm and 0.1 deg of the displacement
    quick.toml writes; T_true is that displacement; the simulation's joints are back where
    they were; the seed defaults to the scene's; the uncertainty is zero without noise."""
    sim, scene = quick
    views = resolve_views(scene)
    q0 = views.q_initial + 0.01
    sim.set_q(q0)
    rep = estimate_scene(scene, sim, views, noise_px=0.0, intrinsics="true")
    np.testing.assert_array_equal(sim.q, q0)
    d = tomllib.loads((SCENES / "quick.toml").read_text())["desired"]["displacement"]
    T_file = transform_from_rotvec(np.array(d["rotation_vector"]), np.array(d["translation"]))
    np.testing.assert_allclose(rep.T_true, T_file, atol=1e-9)
    dt, dr = rep.error
    assert dt < 1e-3 and np.degrees(dr) < 0.1
    assert np.linalg.norm(rep.estimate.T[:3, 3] - T_file[:3, 3]) == pytest.approx(dt)
    assert rep.seed == scene.camera.seed and rep.intrinsics == "true" and rep.noise_px == 0.0
    assert rep.uncertainty is not None and rep.uncertainty.sigma_t_m == 0.0
    js = rep.to_dict()
    assert js["intrinsics"] == "true" and len(js["starts"]) == len(rep.estimate.runs)
    with pytest.raises(InvalidArgumentError, match="intrinsics must be 'estimate' or 'true'"):
        estimate_scene(scene, sim, views, intrinsics="believed")


def _run(T, residual):
    return VvsRun(np.eye(4), np.array([T]), np.zeros((1, 3)), np.full((1, 3), residual),
                  "threshold", True)


def test_an_ambiguous_estimate_goes_to_the_candidate_the_arm_reaches(quick):
    """Two candidates: the better-fitting one 1.5 m beyond the true desired view (out of
    the arm's reach), the other the true one. The true one is chosen, with the reason; with
    the reachable one first, or one candidate only, the report is returned as it is."""
    sim, scene = quick
    views = resolve_views(scene)
    kin = Kinematics(scene.camera.T_hand_camera)
    rep = estimate_scene(scene, sim, views, noise_px=0.0)
    T_ok = views.T_initial_desired
    T_far = T_ok @ transform_from_rotvec(np.zeros(3), np.array([0.0, 0.0, -1.5]))
    far, ok = _run(T_far, 0.31), _run(T_ok, 0.48)
    amb = dataclasses.replace(rep, estimate=Estimate(far, [far, ok], [(T_far, 0.31),
                                                                      (T_ok, 0.48)]))
    got = prefer_reachable(amb, kin, views)
    assert got.estimate.best is ok and got.estimate.candidates[0][0] is T_ok
    assert got.choice.startswith("candidate 1 (0.48 px) chosen: the 1 before it (the VVS's "
                                 "best first, 0.31 px) need the arm beyond its joint limits")
    first = dataclasses.replace(rep, estimate=Estimate(ok, [ok, far], [(T_ok, 0.48),
                                                                       (T_far, 0.31)]))
    assert prefer_reachable(first, kin, views) is first
    assert prefer_reachable(rep, kin, views) is rep and not rep.estimate.ambiguous
