"""Scene families: each built scene has its family's property, checked by brute force (sampled
3-D silhouettes projected point by point), and is valid and deterministic."""

from pathlib import Path

import numpy as np
import pytest
from brute_force import polygon_signed_gap, project, sphere_silhouette_rays
from conftest import slow_time_law

from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.targets import targets_in_frame
from vs_mujoco.planning.execution_check import dry_run
from vs_mujoco.planning.trajectory import time_law
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.families import family_scene
from vs_mujoco.studies.family_checks import (
    FOV_IN_PX,
    FOV_OUT_PX,
    MAX_SIGMA_T_M,
    OVERLAP_PX,
    arm_follows_straight_path,
    family_check,
    scene_sigma_t,
    straight_path_margins,
)
from vs_mujoco.studies.random_scenes import default_kinematics


def _build(family, kind, seed, tmp_path):
    p = family_scene(family, kind, seed, tmp_path / "a")
    assert p.read_text() == family_scene(family, kind, seed, tmp_path / "b").read_text()
    scene = load_scene(p)
    return scene, resolve_views(scene, default_kinematics())


def _straight_dry_run(scene, views):
    """The kinematic execution of the straight camera path under the loop's joint command
    (:func:`vs_mujoco.planning.execution_check.dry_run`, the null space drawn to the arm's joint
    path by
    continuation where there is one), settling on the desired view."""
    kin = default_kinematics()
    path = PolynomialPath(views.T_initial_desired, 2, 2)
    cfg = slow_time_law(scene.controller)  # the law the families' property was checked at
    law = time_law(path, cfg, kin, views.T_world_initial, views.q_initial,
                   q_hint=views.q_desired, continuation=True)
    return dry_run(path, law, kin, views.T_world_initial, views.q_initial, cfg,
                   T_world_final=views.T_world_desired)


def _silhouettes_px(scene, views, w):
    """Per sphere, (n, 2) pixels of its sampled silhouette from the straight path at w
    (brute force: 3-D tangent rays, then the pinhole with the true K)."""
    intr = scene.camera.intrinsics
    T = PolynomialPath(views.T_initial_desired, 2, 2).pose(w)
    Tc0 = invert_transform(T)
    out = []
    for t in targets_in_frame(scene.targets, views.T_world_initial):
        c = Tc0[:3, :3] @ t.center + Tc0[:3, 3]
        rays = sphere_silhouette_rays(c, t.radius, 2000)
        if c[2] <= t.radius or np.any(rays[:, 2] <= 0):  # (partly) behind the camera
            out.append(np.full((1, 2), -1e6))
            continue
        xy = project(rays)
        out.append(np.column_stack([intr.fx * xy[:, 0] + intr.cx, intr.fy * xy[:, 1] + intr.cy]))
    return out


def _inside_px(pts, intr):
    """Smallest distance of the points to the image border (< 0: outside)."""
    return float(np.min(np.minimum.reduce([pts[:, 0] + 0.5, intr.width - 0.5 - pts[:, 0],
                                           pts[:, 1] + 0.5, intr.height - 0.5 - pts[:, 1]])))


def test_closed_form_sphere_margin_matches_brute_force_silhouettes():
    """The generators' closed-form FOV margin of a sphere equals the margin of its sampled
    3-D silhouette (tangent rays through the pinhole) to within the sampling's error, for
    random cameras and spheres; a sphere not wholly in front of the camera gives -1e3."""
    from vs_mujoco.geometry.frames import make_transform, rotvec_to_matrix
    from vs_mujoco.studies.families import sphere_fov_margin_px
    from vs_mujoco.studies.random_scenes import generated_intrinsics

    rng = np.random.default_rng(3)
    intr = generated_intrinsics((320, 240))
    checked = 0
    for _ in range(300):
        T = make_transform(rotvec_to_matrix(rng.normal(size=3)), 0.3 * rng.normal(size=3))
        o = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.1, 0.8)])
        r = rng.uniform(0.02, 0.04)
        P = T[:3, :3] @ o + T[:3, 3]
        m = sphere_fov_margin_px(P, r, T, intr)
        if o[2] <= r + 1e-9:
            assert m == -1e3
            continue
        rays = sphere_silhouette_rays(o, r, 20000)
        xy = project(rays)
        px = np.column_stack([intr.fx * xy[:, 0] + intr.cx, intr.fy * xy[:, 1] + intr.cy])
        assert m == pytest.approx(_inside_px(px, intr), abs=0.02)
        checked += 1
    assert checked > 250
    camera_inside = sphere_fov_margin_px(np.zeros(3), 0.03, np.eye(4), intr)
    assert camera_inside == -1e3


def test_fov_scene_loses_a_target_on_the_straight_path_only(tmp_path):
    scene, views = _build("fov", "spheres", 1, tmp_path)
    intr = scene.camera.intrinsics
    m = straight_path_margins(scene, views)
    w_worst = np.linspace(0, 1, len(m["fov_px"]))[np.argmin(m["fov_px"])]
    for w in (0.0, 1.0):
        assert min(_inside_px(s, intr) for s in _silhouettes_px(scene, views, w)) >= FOV_IN_PX
    assert min(_inside_px(s, intr) for s in _silhouettes_px(scene, views, w_worst)) \
        <= -FOV_OUT_PX


def test_the_fov_sphere_is_placed_above_the_floor(tmp_path):
    """fov, seed 8606 (the sweep of seeds 8600-8699): the placed sphere used to sink 3 cm
    into the floor (z = 0), whose plane cut its image to a sliver, and no VVS start
    converged. It is now placed clear of the floor, and the scene keeps its property."""
    scene, views = _build("fov", "spheres", 8606, tmp_path)
    for t in scene.targets:
        assert t.center[2] - t.radius >= 0.01 - 1e-6, (t.name, t.center, t.radius)
    intr = scene.camera.intrinsics
    fov = [min(_inside_px(s, intr) for s in _silhouettes_px(scene, views, w))
           for w in np.linspace(0.0, 1.0, 41)]
    assert min(fov[0], fov[-1]) >= FOV_IN_PX and min(fov) <= -FOV_OUT_PX


def test_occlusion_scene_overlaps_on_the_straight_path_only(tmp_path):
    """Brute force: the sampled silhouettes' hulls are apart at both ends, and at the straight
    path's worst sample one must move at least OVERLAP_PX to clear another (the signed gap of
    the hulls, from their Minkowski difference)."""
    scene, views = _build("occlusion", "spheres", 1, tmp_path)
    m = straight_path_margins(scene, views)
    w_worst = np.linspace(0, 1, len(m["gap_px"]))[np.argmin(m["gap_px"])]

    def smallest_gap(w):
        s = [p[::5] for p in _silhouettes_px(scene, views, w)]  # 400 points each
        return min(polygon_signed_gap(s[i], s[j]) for i in range(3) for j in range(i))

    assert smallest_gap(0.0) > 0 and smallest_gap(1.0) > 0
    assert smallest_gap(w_worst) <= -OVERLAP_PX + 0.01  # inscribed polygons: under 1e-3 px


@pytest.mark.parametrize("kind", ["spheres", "circles"])
def test_rotation_scene_rolls_about_the_optical_axis(kind, tmp_path):
    scene, views = _build("rotation", kind, 0, tmp_path)
    T = views.T_initial_desired
    rv = matrix_to_rotvec(T[:3, :3])
    angle = np.linalg.norm(rv)
    assert np.deg2rad(90) - 1e-6 <= angle <= np.deg2rad(170) + 1e-6
    assert abs(rv[2]) / angle > 0.999  # about the optical axis
    assert np.linalg.norm(T[:3, 3]) <= 0.08 + 1e-9


def test_a_ring_half_hidden_at_an_end_is_refused(tmp_path):
    """rotation_circles_08229 as first built: circle1 seen through circle2's hole, 45 % of its
    outline hidden at the initial view (extracted, but within 0.15 of the limit; the run lost
    it at frame 1). The render check refuses it; a scene built now keeps every ring's hidden
    share within half the limit at both ends."""
    from pathlib import Path

    from vs_mujoco.perception.extraction import MAX_OCCLUDED_FRACTION, detect_targets
    from vs_mujoco.sim.simulation import Simulation
    from vs_mujoco.studies.random_scenes import END_OCCLUDED_SHARE, extraction_failures

    scene = load_scene(Path(__file__).parents[1] / "data" / "overlapping_rings.toml")
    views = resolve_views(scene, default_kinematics())
    bad = extraction_failures(scene, views)
    assert any(b.startswith("circle1") and "hidden by another target in the initial image" in b
               for b in bad), bad
    limit = END_OCCLUDED_SHARE * MAX_OCCLUDED_FRACTION["circle"]
    for seed in (8229, 8237):
        built = load_scene(family_scene("rotation", "circles", seed, tmp_path))
        v = resolve_views(built, default_kinematics())
        with Simulation(built) as sim:
            for q in (v.q_initial, v.q_desired):
                sim.set_q(q)
                dets = detect_targets(sim.render_camera(), built.targets,
                                      options=sim.extraction_options)
                assert all(d.ok and d.occluded_fraction <= limit for d in dets)


@pytest.mark.parametrize(("family", "kind", "seed"), [("fov", "spheres", 8810),
                                                      ("occlusion", "spheres", 1),
                                                      ("rotation", "circles", 0)])
def test_the_arm_carries_the_camera_along_the_straight_path(family, kind, seed, tmp_path):
    """Every hard-family scene's straight path is one the arm can execute: checked by the
    kinematic execution under the loop's joint command (joint clamping, limits), not by the
    generator's IK continuation. fov seed 8810 used to be a scene it could not execute."""
    scene, views = _build(family, kind, seed, tmp_path)
    run = _straight_dry_run(scene, views)
    assert run.reached, run.reason()
    assert not run.limit_joints and run.end_error_m <= 2e-3


def test_a_scene_whose_straight_path_the_arm_cannot_execute_is_refused():
    """fov_spheres_08810 as built before the check: a 177 degree turn of the camera; the
    generator's check says where the arm stops following, and executed under the joint
    command the arm stops short of the desired view with joints held at their margins."""
    scene = load_scene(Path(__file__).parents[1] / "data" / "fov_spheres_08810.toml")
    views = resolve_views(scene, default_kinematics())
    why = arm_follows_straight_path(default_kinematics(), views)
    assert len(why) == 1 and "cannot follow the straight camera path" in why[0], why
    run = _straight_dry_run(scene, views)
    assert not run.reached and run.end_error_m > 0.01 and run.limit_joints, run.reason()


def _vvs_spread_m(scene, views, draws=120):
    """The spread of VVS fits to noisy desired features: the largest standard deviation [m]
    of the fitted camera centre (over its principal axes), from ``draws`` draws of the scene's
    uniform feature noise added to the analytic desired features (true model and K), each fit
    from the true pose (the least squares VVS converges to)."""
    import dataclasses

    from vs_mujoco.geometry.features import add_uniform_noise
    from vs_mujoco.geometry.targets import project_targets, stacked_features
    from vs_mujoco.perception.estimation import servo
    from vs_mujoco.scene.settings import layout_for

    model = targets_in_frame(scene.targets, views.T_world_initial)
    lay = layout_for(model, scene.features)
    T, intr = views.T_initial_desired, scene.camera.intrinsics
    s_true, _ = stacked_features(project_targets(model, T), lay)
    cfg = dataclasses.replace(scene.estimation, restarts=0, threshold_px=1e-9)
    rng = np.random.default_rng(11)
    centres = np.array([servo(model, add_uniform_noise(s_true, lay, intr,
                                                       scene.camera.feature_noise_px, rng),
                              lay, intr, cfg, T).T[:3, 3] for _ in range(draws)])
    return float(np.sqrt(np.linalg.eigvalsh(np.cov(centres.T))[-1]))


@pytest.mark.parametrize(("family", "kind", "seed"), [("fov", "spheres", 8959),
                                                      ("occlusion", "spheres", 1),
                                                      ("rotation", "spheres", 8958),
                                                      ("rotation", "circles", 8909)])
def test_the_desired_view_fixes_its_pose(family, kind, seed, tmp_path):
    """Each hard-family scene's desired image pins down the camera pose under the scene's
    feature noise: the spread of noisy VVS fits, not the generator's linearised number, is
    within MAX_SIGMA_T_M (with 20 % for the sampling of 120 draws). Before the check, the
    fov and rotation seeds' scenes were ill-posed: VVS ended 37 cm (fov_spheres_08959), 10 cm
    (rotation_spheres_08958) and 12 cm (rotation_circles_08909) from the true pose."""
    scene, views = _build(family, kind, seed, tmp_path)
    assert _vvs_spread_m(scene, views) <= 1.2 * MAX_SIGMA_T_M


def test_a_scene_whose_desired_view_does_not_fix_its_pose_is_refused():
    """fov_spheres_08959 as built before the check (seeds 8900-8999): the desired view's
    three spheres leave the camera centre uncertain by tens of cm under 0.5 px of feature
    noise; VVS on the rendered desired image ends 37 cm from the true pose, and the planned
    run was refused. The family's check refuses the scene, and noisy VVS fits spread as
    widely."""
    from vs_mujoco.pipeline.estimate import estimate_scene
    from vs_mujoco.sim.simulation import Simulation

    scene = load_scene(Path(__file__).parents[1] / "data" / "fov_spheres_08959.toml")
    views = resolve_views(scene, default_kinematics())
    assert _vvs_spread_m(scene, views) > 3 * MAX_SIGMA_T_M
    assert scene_sigma_t(scene, views) > 3 * MAX_SIGMA_T_M
    why = family_check("fov")(scene, views)
    assert len(why) == 1 and "does not fix its pose" in why[0], why
    with Simulation(scene) as sim:
        rep = estimate_scene(scene, sim, views)
    assert rep.error[0] > 0.1
