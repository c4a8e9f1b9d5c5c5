"""A scene's planning task (planning/scene_planner.py): the problem in the initial camera
frame F0, the plan's path checked against the targets' silhouettes projected point by point
along it, and the choices the arm's check makes (straight path, re-plans, refusal) with the
arm's answer fixed here."""

import numpy as np
import pytest
from brute_force import project, sphere_silhouette_rays
from conftest import SCENES

from vs_mujoco.geometry.targets import targets_in_frame
from vs_mujoco.planning import scene_planner
from vs_mujoco.planning.scene_planner import IK_REPLANS, plan_scene, planning_problem
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views


@pytest.fixture(scope="module")
def quick():
    scene = load_scene(SCENES / "quick.toml")
    views = resolve_views(scene)
    return scene, views, targets_in_frame(scene.targets, views.T_world_initial)


def test_the_problem_is_posed_in_the_initial_camera_frame():
    """The obstacle moved into F0 keeps its distance to the initial camera (the origin of
    F0) and its direction in the camera's axes; the planner sees the estimated K."""
    scene = load_scene(SCENES / "obstacle.toml")
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    prob = planning_problem(scene, model, views)
    assert len(prob.obstacles) == len(scene.obstacles) >= 1
    Tw = views.T_world_initial
    for o_w, o in zip(scene.obstacles, prob.obstacles, strict=True):
        d = o_w.center - Tw[:3, 3]
        np.testing.assert_allclose(o.center, Tw[:3, :3].T @ d, atol=1e-12)
        assert np.linalg.norm(o.center) == pytest.approx(np.linalg.norm(d), rel=1e-12)
        assert (o.safe_distance, o.radius) == (o_w.safe_distance, o_w.radius)
    assert prob.intr == scene.camera.intrinsics_estimate and prob.reach is None
    assert prob.model == tuple(model) and prob.config == scene.planner
    assert prob.features == scene.features


def _fov_margin_px(model, T, intr):
    """The smallest distance [px] of any sphere's silhouette (4000 tangent rays, each
    projected) from the image border, the camera at T in F0."""
    Ti = np.linalg.inv(T)
    m = np.inf
    for g in model:
        uv = intr.normalised_to_pixels(project(sphere_silhouette_rays(
            Ti[:3, :3] @ g.center + Ti[:3, 3], g.radius)))
        m = min(m, np.min(uv + 0.5), np.min([intr.width - 0.5, intr.height - 0.5] - uv))
    return m


def test_the_plan_ends_at_the_estimate_and_keeps_the_targets_in_view(quick):
    """Without the arm's check: the straight evaluation is the b = d = 0 path, the plan is
    feasible, both paths run from F0's origin to T_estimate, and along the plan (201
    abscissae) every sphere's sampled silhouette stays at least planner.fov_margin_px
    (less 0.05 px: the 4000-ray polygon is inscribed) inside the image."""
    scene, views, model = quick
    T_est = views.T_initial_desired
    straight, plan = plan_scene(scene, model, views, T_est, kin=None,
                                rng=np.random.default_rng(0))
    assert plan.feasible and plan.g_star > scene.planner.g_star_margin
    assert not np.any(straight.path.b) and not np.any(straight.path.d)
    for p in (straight, plan):
        ends = p.path.poses(np.array([0.0, 1.0]))
        np.testing.assert_allclose(ends[0], np.eye(4), atol=1e-12)
        np.testing.assert_allclose(ends[1], T_est, atol=1e-9)
    intr = scene.camera.intrinsics_estimate
    margins = [_fov_margin_px(model, T, intr) for T in plan.path.poses(np.linspace(0, 1, 201))]
    assert min(margins) >= scene.planner.fov_margin_px - 0.05, min(margins)


def _arm_answers(monkeypatch, answer):
    """The arm's check fixed: ``answer(plan)`` -> (ok, why); counts the calls."""
    calls = []

    def follows(plan, kin, views, cfg, execution, ends):
        calls.append(plan)
        ok, why = answer(plan)
        return ok, why, None

    monkeypatch.setattr(scene_planner, "arm_follows", follows)
    monkeypatch.setattr(scene_planner, "arm_reach", lambda kin, views, T: None)
    return calls


def test_a_plan_the_arm_cannot_follow_falls_back_to_the_straight_path(quick, monkeypatch):
    """The optimised path refused, the straight one (feasible on the quick scene) followed:
    the straight path is taken, feasible, with a note giving the first path's reason."""
    scene, views, model = quick
    calls = _arm_answers(monkeypatch, lambda p: (len(calls) > 1, "joint 4 at its limit"))
    kin = Kinematics(scene.camera.T_hand_camera)
    straight, plan = plan_scene(scene, model, views, views.T_initial_desired, kin=kin,
                                rng=np.random.default_rng(0))
    assert straight.feasible and len(calls) == 2
    assert plan.feasible and not np.any(plan.path.b) and not np.any(plan.path.d)
    assert "the straight path (b = d = 0) is taken" in plan.notes[-1]
    assert "(joint 4 at its limit)" in plan.notes[-1]


def test_a_plan_the_arm_never_follows_is_refused_after_the_replans(quick, monkeypatch):
    """Every path refused: the straight one tried, then IK_REPLANS other feasible paths,
    and the plan is marked infeasible naming the reason and the re-plans."""
    scene, views, model = quick
    calls = _arm_answers(monkeypatch, lambda p: (False, "singular at w = 0.4"))
    kin = Kinematics(scene.camera.T_hand_camera)
    _, plan = plan_scene(scene, model, views, views.T_initial_desired, kin=kin,
                         rng=np.random.default_rng(0))
    assert not plan.feasible
    assert plan.notes[-1] == (f"unreachable by the arm: singular at w = 0.4 (and {IK_REPLANS} "
                              "re-planned paths)")
    assert 2 <= len(calls) <= 2 + IK_REPLANS
