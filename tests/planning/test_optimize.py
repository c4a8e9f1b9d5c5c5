"""The polynomial path and the planner's constraints, against independent references."""

import dataclasses

import numpy as np
import pytest
from brute_force import circle_points, project

from vs_mujoco.exceptions import PlanInfeasibleError, ProjectionError, UnreachablePoseError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Obstacle
from vs_mujoco.geometry.projection import ellipse_gap_px
from vs_mujoco.geometry.targets import fov_margin_px, project_targets, targets_in_frame
from vs_mujoco.planning.certify import build_terms, constraint_polynomials, poly_min
from vs_mujoco.planning.optimize import evaluate_path, plan_path
from vs_mujoco.planning.plan import require_feasible
from vs_mujoco.planning.problem import Problem
from vs_mujoco.sim.views import resolve_views

INTR = Intrinsics(448.0, 453.0, 399.0, 302.0, 800, 600)


def _problem(scene, obstacles=(), **cfg):
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    return Problem(model, tuple(obstacles), scene.camera.intrinsics_estimate,
                   dataclasses.replace(scene.planner, **cfg)), views


def _random_path(T_end, rng, sigma=2, tau=2, scale=0.4):
    return PolynomialPath(T_end, sigma, tau, rng.normal(0, scale, (sigma - 1, 4)),
                          rng.normal(0, 0.1, (tau - 1, 3)))


@pytest.mark.parametrize("sigma,tau", [(2, 2), (3, 2), (2, 3), (2, 1), (1, 1)])
def test_boundary_conditions_hold_for_any_coefficients(sigma, tau, spheres_scene):
    views = resolve_views(spheres_scene)
    T_end = views.T_initial_desired
    rng = np.random.default_rng(sigma * 10 + tau)
    for _ in range(5):
        p = _random_path(T_end, rng, sigma, tau)
        np.testing.assert_allclose(p.pose(0.0), np.eye(4), atol=1e-12)
        np.testing.assert_allclose(p.pose(1.0), T_end, atol=1e-12)


def test_straight_special_cases_are_straight(spheres_scene):
    views = resolve_views(spheres_scene)
    T_end = views.T_initial_desired
    t_end = T_end[:3, 3] / np.linalg.norm(T_end[:3, 3])
    rng = np.random.default_rng(0)
    for p in (PolynomialPath(T_end, 2, 1, rng.normal(size=4)),
              PolynomialPath(T_end, 2, 2, rng.normal(size=4), np.zeros(3))):
        pts = p.poses(np.linspace(0, 1, 50))[:, :3, 3]
        assert np.abs(np.cross(pts, t_end)).max() < 1e-12
        assert np.all(np.diff(pts @ t_end) >= 0)  # monotone along the chord


@pytest.mark.parametrize("which", ["circles", "spheres"])
def test_chebyshev_polynomials_equal_direct_evaluation(which, circles_scene, spheres_scene):
    """The convolution-built polynomials (Chebyshev basis) equal the same expressions
    evaluated pointwise, for random b, d."""
    prob, views = _problem(circles_scene if which == "circles" else spheres_scene)
    rng = np.random.default_rng(1)
    w = np.linspace(0, 1, 37)
    for _ in range(3):
        path = _random_path(views.T_initial_desired, rng)
        polys = constraint_polynomials(path, prob)
        values, _ = build_terms(path, prob, w)
        for name, p in polys.items():
            v = values[name]
            assert np.abs(p(w) - v).max() <= 1e-8 * np.abs(v).max(), name


@pytest.mark.parametrize("which", ["circles", "spheres"])
def test_polynomials_are_the_true_geometry_despite_non_unit_q(which, circles_scene,
                                                              spheres_scene):
    """|q(w)| != 1 on these paths; the fixed polynomials still describe the true (normalised)
    pose: depth = Q (z - r - margin), conic = scalar multiple of the projection's conic,
    fov = g_d^3 ((zeta - Xbar)^2 - mu20)."""
    scene = circles_scene if which == "circles" else spheres_scene
    prob, views = _problem(scene)
    rng = np.random.default_rng(2)
    L, R, T_, B = prob.box()
    for _ in range(3):
        path = _random_path(views.T_initial_desired, rng, scale=0.6)
        w = np.linspace(0.05, 0.95, 7)
        values, pieces = build_terms(path, prob, w)
        Q = pieces.Q
        assert np.abs(Q - 1).max() > 0.05  # the case the fix is for
        for i, T in enumerate(path.poses(w)):
            T_cw = invert_transform(T)
            try:
                projs = project_targets(prob.model, T)
            except ProjectionError:
                continue
            for g, pr, pc in zip(prob.model, projs, pieces.targets, strict=True):
                z = (T_cw[:3, :3] @ g.center + T_cw[:3, 3])[2]
                np.testing.assert_allclose(values[f"{g.name}.depth"][i] / Q[i],
                                           z - g.radius - prob.config.depth_margin, atol=1e-12)
                k = np.array([c[i] for c in pc.k])
                ratio = k / pr.conic
                assert np.ptp(ratio) <= 1e-8 * np.abs(ratio).max()
                if g.kind == "circle":
                    assert ratio[0] > 0
                gd = pc.gd[i]
                e = pr.ellipse
                np.testing.assert_allclose(values[f"{g.name}.fov_right"][i] / gd**3,
                                           (R - e.xc) ** 2 - e.mu20, rtol=1e-7, atol=1e-12)
                np.testing.assert_allclose(values[f"{g.name}.fov_top"][i] / gd**3,
                                           (e.yc - T_) ** 2 - e.mu02, rtol=1e-7, atol=1e-12)


def test_fov_conditions_match_brute_force_points_and_need_the_sign_terms(circles_scene):
    """All of g_d, g5..g8, h5..h8 > 0 iff every sampled 3-D circle point projects inside the
    box; g5..g8 alone accept circles entirely beyond a border."""
    prob, views = _problem(circles_scene)
    L, R, T_, B = prob.box()
    rng = np.random.default_rng(3)
    agree = beyond_accepted = n = 0
    for _ in range(30):
        path = _random_path(views.T_initial_desired, rng, scale=0.8)
        w = rng.uniform(0, 1, 20)
        values, _ = build_terms(path, prob, w)
        for i, T in enumerate(path.poses(w)):
            T_cw = invert_transform(T)
            for g in prob.model:
                P = circle_points(g.center, g.normal, g.radius, 720) @ T_cw[:3, :3].T \
                    + T_cw[:3, 3]
                if P[:, 2].min() <= 0.01:
                    continue
                xy = project(P)
                inside = bool(np.all((xy[:, 0] > L) & (xy[:, 0] < R) & (xy[:, 1] > T_)
                                     & (xy[:, 1] < B)))
                sides = ("right", "left", "bottom", "top")
                g_only = all(values[f"{g.name}.fov_{s}"][i] > 0 for s in sides)
                full = g_only and values[f"{g.name}.ellipse"][i] > 0 and all(
                    values[f"{g.name}.fov_{s}_side"][i] > 0 for s in sides)
                margin = min(np.min(xy[:, 0] - L), np.min(R - xy[:, 0]),
                             np.min(xy[:, 1] - T_), np.min(B - xy[:, 1]))
                if abs(margin) < 1e-3:
                    continue  # on the border: sampling decides, not geometry
                n += 1
                agree += full == inside
                beyond_accepted += g_only and not inside
    assert n > 300
    assert agree == n
    assert beyond_accepted > 0


def test_exact_sphere_occlusion_matches_image_overlap(spheres_scene):
    """P1 P2 - s^2 > 0 iff the sphere images (sampled outlines) are disjoint."""
    prob, views = _problem(spheres_scene)
    rng = np.random.default_rng(4)
    checked = overlaps = 0
    for _ in range(20):
        path = _random_path(views.T_initial_desired, rng, scale=0.5)
        w = rng.uniform(0, 1, 10)
        values, _ = build_terms(path, prob, w)
        for i, T in enumerate(path.poses(w)):
            try:
                projs = project_targets(prob.model, T)
            except ProjectionError:
                continue
            for a in range(3):
                for b in range(a):
                    key = f"{prob.model[a].name}|{prob.model[b].name}.occlusion"
                    gap = ellipse_gap_px(projs[a].ellipse.to_pixels(INTR),
                                         projs[b].ellipse.to_pixels(INTR))
                    if abs(gap) < 0.5:
                        continue
                    checked += 1
                    overlaps += gap < 0
                    assert (values[key][i] > 0) == (gap > 0), (key, gap)
    assert checked > 200 and overlaps > 10


def test_exact_minimum_matches_dense_sampling(spheres_scene):
    prob, views = _problem(spheres_scene)
    rng = np.random.default_rng(5)
    w = np.linspace(0, 1, 20001)
    for _ in range(2):
        polys = constraint_polynomials(_random_path(views.T_initial_desired, rng), prob)
        for name, p in polys.items():
            vmin, wmin = poly_min(p)
            dense = p(w)
            scale = np.abs(dense).max()
            assert vmin <= dense.min() + 1e-12 * scale, name
            assert vmin >= dense.min() - 1e-7 * scale, name
            assert abs(p(wmin) - vmin) <= 1e-12 * scale


def _dense_check(prob, plan, n=201):
    """Smallest FOV margin [px] and sphere gap [px] on the planned path, true geometry."""
    fov, gap = np.inf, np.inf
    for T in plan.path.poses(np.linspace(0, 1, n)):
        projs = project_targets(prob.model, T)
        fov = min(fov, min(fov_margin_px(p, prob.intr) for p in projs))
        es = [p.ellipse.to_pixels(prob.intr) for p, g in zip(projs, prob.model, strict=True)
              if g.kind == "sphere"]
        for a in range(len(es)):
            for b in range(a):
                gap = min(gap, ellipse_gap_px(es[a], es[b]))
    return fov, gap


def test_two_circles_straight_line_plan(circles_scene):
    prob, views = _problem(circles_scene)
    T = views.T_initial_desired
    straight = evaluate_path(PolynomialPath(T, 2, 1), prob)
    assert not straight.feasible and straight.g_star < 0
    plan = plan_path(T, prob)
    assert plan.feasible and plan.g_star > 0
    fov, _ = _dense_check(prob, plan)
    assert fov >= prob.config.fov_margin_px - 0.01
    pts = plan.path.poses(np.linspace(0, 1, 50))[:, :3, 3]
    assert np.abs(np.cross(pts, T[:3, 3] / np.linalg.norm(T[:3, 3]))).max() < 1e-12
    assert plan.num_seg == round(plan.length_m / prob.config.segment_length)


def test_three_spheres_plan_removes_the_occlusion(spheres_scene):
    prob, views = _problem(spheres_scene)
    T = views.T_initial_desired
    straight = evaluate_path(PolynomialPath(T, 2, 2), prob)
    assert not straight.feasible
    assert any("occlusion" in c.name for c in straight.binding)
    _, gap0 = _dense_check(prob, straight)
    assert gap0 < 0
    plan = plan_path(T, prob)
    assert plan.feasible
    fov, gap = _dense_check(prob, plan)
    assert fov >= prob.config.fov_margin_px - 0.01
    assert gap >= prob.config.occlusion_margin_px - 0.05
    # the planned features at the segment ends are those of the (normalised) poses
    np.testing.assert_allclose(plan.poses[-1], T, atol=1e-12)


def test_obstacle_on_the_straight_line_is_dodged(spheres_scene):
    prob0, views = _problem(spheres_scene)
    T = views.T_initial_desired
    obstacle = Obstacle(0.5 * T[:3, 3], 0.04, 0.01)
    prob, _ = _problem(spheres_scene, [obstacle])
    plan = plan_path(T, prob)
    assert plan.feasible
    d = np.linalg.norm(plan.path.poses(np.linspace(0, 1, 2001))[:, :3, 3] - obstacle.center,
                       axis=1)
    assert d.min() >= obstacle.safe_distance


def test_infeasible_scene_reports_binding_constraints(spheres_scene):
    _, views = _problem(spheres_scene)
    T = views.T_initial_desired
    # the safe sphere swallows the desired camera position: no path can exist
    prob, _ = _problem(spheres_scene, [Obstacle(0.9 * T[:3, 3], 0.3, 0.01)], max_restarts=2)
    plan = plan_path(T, prob)
    assert not plan.feasible
    assert "obstacle0" in [c.name for c in plan.binding]
    with pytest.raises(PlanInfeasibleError, match="obstacle0"):
        require_feasible(plan)


def test_arm_reach_margin_and_polynomial_match_the_wrist_point_by_forward_kinematics(
        spheres_scene):
    """The reach constraint on random paths: its margin is radius minus the distance from
    the shoulder of the wrist point placed by Pinocchio's forward kinematics (the IK's
    configuration at the pose, panda_link7's origin); its Chebyshev polynomial is
    Q^2 (radius^2 - d^2) there, so has the margin's sign."""
    import pinocchio as pin

    from vs_mujoco.geometry.path import chebyshev_w
    from vs_mujoco.planning.reach import ArmReach, Reach
    from vs_mujoco.planning.terms import path_terms
    from vs_mujoco.sim.robot import Kinematics

    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    prob, views = _problem(spheres_scene)
    T0 = invert_transform(views.T_world_initial)
    reach = Reach(T0[:3, :3] @ kin.shoulder() + T0[:3, 3], kin.wrist_in_camera(), 0.6)
    c = ArmReach(reach)
    fid = kin.model.getFrameId("panda_link7")
    rng = np.random.default_rng(11)
    signs = set()
    for _ in range(5):
        path = _random_path(views.T_initial_desired, rng, scale=0.5)
        w = np.linspace(0.0, 1.0, 7)
        m = c.margin(path_terms(path, prob.model, w))
        poly = c.polynomials(path_terms(path, prob.model, chebyshev_w()))["arm.reach"]
        q = views.q_initial
        for wi, mi, T in zip(w, m, path.poses(w), strict=True):
            Tw = views.T_world_initial @ T
            # the wrist point by forward kinematics where the camera is at Tw (if reachable)
            try:
                q = kin.solve_ik(Tw, q, limit_margin=0.0)
            except UnreachablePoseError:
                continue
            pin.framesForwardKinematics(kin.model, kin.data, q)
            d = np.linalg.norm(kin.data.oMf[fid].translation - kin.shoulder())
            # to the IK's tolerance (1e-5 m and 1e-5 rad, the wrist 0.22 m from the camera)
            assert mi == pytest.approx(0.6 - d, abs=2e-5)
            Q = float(sum(qi[0] ** 2 for qi in path.q(np.array([wi]))))
            signs.add(mi > 0)
            assert np.sign(poly(wi)) == np.sign(mi)
            assert poly(wi) == pytest.approx(Q * Q * (0.6**2 - d**2), abs=Q * Q * 4e-5)
    assert signs == {True, False}
