"""Each constraint's sampled margin, in its unit, against the geometry it stands for.

``test_constraints`` checks that a margin has the sign of its polynomials; here the value
itself is checked, pose by pose on random paths of the project's scenes, against a reference
that does not use the planner's terms: the camera poses of ``PolynomialPath.poses``, the
targets moved into the camera frame with numpy, their outlines sampled in 3-D and projected
point by point (``tests/brute_force.py``), distances and angles by brute force over the
samples. Every margin setting is non-zero, so that a margin dropped or added with the wrong
sign shows.
"""

import dataclasses
import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from brute_force import circle_points, project, sphere_silhouette_rays

from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Circle
from vs_mujoco.geometry.targets import targets_in_frame
from vs_mujoco.planning.constraint import (
    INVALID_PX,
    M_SCALE,
    PX_SCALE,
    Constraint,
    pairs,
    unit_scale,
)
from vs_mujoco.planning.depth import Depth
from vs_mujoco.planning.fov import FieldOfView
from vs_mujoco.planning.obstacle import ObstacleClearance
from vs_mujoco.planning.occlusion import Eq47Separation, SphereOcclusion
from vs_mujoco.planning.reach import ArmReach, Reach
from vs_mujoco.planning.scene_planner import planning_problem
from vs_mujoco.planning.separation import CircleSeparation
from vs_mujoco.planning.terms import path_terms
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views

SCENES = Path(__file__).resolve().parents[2] / "scenes"
#: an arm reach in F0 crossed by the random paths (shoulder, wrist point in the camera frame)
REACH = Reach(np.array([0.05, -0.1, -0.2]), np.array([0.02, -0.04, -0.12]), 0.2)
N_OUTLINE = 4000  # outline samples: the polygon's error is far below the tolerances


@cache
def _problem(name, **cfg):
    """The scene's planning problem in F0 (with ``REACH``), planner settings changed; and
    the end pose of its paths."""
    scene = load_scene(SCENES / f"{name}.toml")
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    prob = planning_problem(scene, tuple(model), views, REACH)
    return (dataclasses.replace(prob, config=dataclasses.replace(prob.config, **cfg)),
            views.T_initial_desired)


def _poses_and_margins(kind, scene, seed=5, n_paths=6, n_w=12, **cfg):
    """(constraint, camera poses (N, 4, 4) in F0, its margins (N,)) for every constraint of
    ``kind`` on random paths, and the problem."""
    prob, T_end = _problem(scene, **cfg)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_paths):
        path = PolynomialPath(T_end, 2, 2, rng.normal(0, 0.5, (1, 4)),
                              rng.normal(0, 0.1, (1, 3)))
        w = rng.uniform(0, 1, n_w)
        terms = path_terms(path, prob.model, w)
        out += [(c, path.poses(w), c.margin(terms)) for c in prob.constraints
                if type(c) is kind]
    assert out, kind
    return out, prob


def _in_camera(T_f0_cam, p):
    """A point of F0 (3,) in the camera frame of pose ``T_f0_cam``."""
    R, t = T_f0_cam[:3, :3], T_f0_cam[:3, 3]
    return R.T @ (np.asarray(p) - t)


def _outline_px(target, T_f0_cam, intr):
    """The target's image outline (N_OUTLINE, 2) in px, sampled in 3-D; None where part of it
    is not in front of the camera (no elliptical image)."""
    c = _in_camera(T_f0_cam, target.center)
    if isinstance(target, Circle):
        n = T_f0_cam[:3, :3].T @ target.normal
        P = circle_points(c, n, target.radius, N_OUTLINE)
    else:
        if np.linalg.norm(c) <= target.radius:
            return None
        P = sphere_silhouette_rays(c, target.radius, N_OUTLINE)
    if np.min(P[:, 2]) <= 1e-3 * np.linalg.norm(c):
        return None
    XY = project(P)
    return np.column_stack([intr.fx * XY[:, 0] + intr.cx, intr.fy * XY[:, 1] + intr.cy])


def test_depth_margin_is_the_targets_depth_beyond_radius_and_margin():
    cases, prob = _poses_and_margins(Depth, "three_spheres", depth_margin=0.07)
    for c, poses, m in cases:
        z = np.array([_in_camera(T, c.target.center)[2] for T in poses])
        np.testing.assert_allclose(m, z - c.target.radius - 0.07, atol=1e-9, err_msg=c.name)


def test_obstacle_margin_is_the_camera_centres_distance_beyond_the_safe_distance():
    cases, prob = _poses_and_margins(ObstacleClearance, "obstacle")
    for c, poses, m in cases:
        o = prob.obstacles[c.index]
        d = np.linalg.norm(poses[:, :3, 3] - o.center, axis=1)
        np.testing.assert_allclose(m, d - o.safe_distance, atol=1e-9, err_msg=c.name)


def test_reach_margin_is_the_wrist_points_distance_inside_the_radius():
    cases, _ = _poses_and_margins(ArmReach, "three_spheres")
    n_in = n_out = 0
    for _, poses, m in cases:
        wrist = poses[:, :3, :3] @ REACH.wrist_in_camera + poses[:, :3, 3]
        expected = REACH.radius - np.linalg.norm(wrist - REACH.shoulder, axis=1)
        np.testing.assert_allclose(m, expected, atol=1e-9)
        np.testing.assert_allclose([REACH.distance(T) for T in poses],
                                   REACH.radius - expected, atol=1e-12)
        n_in, n_out = n_in + int(np.sum(m > 0)), n_out + int(np.sum(m < 0))
    assert n_in > 5 and n_out > 5, (n_in, n_out)


@pytest.mark.parametrize("scene", ["two_circles", "three_spheres"])
def test_fov_margin_is_the_outlines_distance_to_the_shrunk_image_border(scene):
    """The margin [px] is the smallest distance from the sampled outline's extent to the
    image borders (u, v in [-0.5, size - 0.5]) shrunk by ``fov_margin_px``."""
    cases, prob = _poses_and_margins(FieldOfView, scene, fov_margin_px=7.0)
    intr = prob.intr
    n_in = n_out = 0
    for c, poses, m in cases:
        for T, mi in zip(poses, m, strict=True):
            uv = _outline_px(c.target, T, intr)
            if uv is None:
                continue
            lo, hi = -0.5 + 7.0, np.array([intr.width, intr.height]) - 0.5 - 7.0
            expected = min(np.min(uv[:, 0]) - lo, hi[0] - np.max(uv[:, 0]),
                           np.min(uv[:, 1]) - lo, hi[1] - np.max(uv[:, 1]))
            np.testing.assert_allclose(mi, expected, atol=1e-3, err_msg=c.name)
            n_in, n_out = n_in + (mi > 0), n_out + (mi < 0)
    assert n_in > 5 and n_out > 5, (n_in, n_out)


def _wild_path(T_end):
    """A path that turns the camera away from the targets on the way."""
    return PolynomialPath(T_end, 2, 2, np.array([[3.0, -2.0, 1.5, 0.5]]),
                          np.array([[2.0, -1.0, 0.5]]))


def test_fov_margin_is_invalid_or_negative_where_a_sphere_is_not_in_front():
    """A sphere cut by the camera's plane z = 0 has no elliptical image: INVALID_PX; one
    wholly behind the camera images as an ellipse of the mirrored cone: a negative margin."""
    prob, T_end = _problem("three_spheres")
    path = _wild_path(T_end)
    w = np.linspace(0, 1, 101)
    terms = path_terms(path, prob.model, w)
    n_cut = n_behind = 0
    for c in prob.constraints:
        if type(c) is FieldOfView:
            m = c.margin(terms)
            z = np.array([_in_camera(T, c.target.center)[2] for T in path.poses(w)])
            cut, behind = np.abs(z) < c.target.radius, z < -c.target.radius
            np.testing.assert_array_equal(m[cut], INVALID_PX)
            assert np.all(m[behind] < 0) and np.all(m[~cut] != INVALID_PX)
            n_cut, n_behind = n_cut + int(np.sum(cut)), n_behind + int(np.sum(behind))
    assert n_cut > 5 and n_behind > 5, (n_cut, n_behind)


def _ray_reach(uv, centre, u):
    """Distance from ``centre`` along the unit direction ``u`` to the closed polygon ``uv``
    (n, 2) that contains it: the ray's crossing with the polygon's edges."""
    a, b = uv, np.roll(uv, -1, axis=0)
    e, d = b - a, a - centre
    den = u[0] * e[:, 1] - u[1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]) / den  # along the ray
        lam = (d[:, 0] * u[1] - d[:, 1] * u[0]) / den  # along the edge
    hit = (lam >= 0) & (lam <= 1) & (s > 0)
    return float(np.min(s[hit]))


@pytest.mark.parametrize("kind,scene,cfg", [
    (Eq47Separation, "three_spheres", {"occlusion": "paper"}),
    (CircleSeparation, "two_circles", {"circle_separation": True}),
])
def test_eq47_margin_is_centre_distance_minus_the_outlines_reach_along_it(kind, scene, cfg):
    """Eq. (47) on the sampled outlines: the centroid distance [px] minus each outline's
    distance from its centroid along the centre line, minus ``occlusion_margin_px``."""
    cases, prob = _poses_and_margins(kind, scene, occlusion_margin_px=4.0, **cfg)
    n = 0
    for c, poses, m in cases:
        for T, mi in zip(poses, m, strict=True):
            uv_a, uv_b = (_outline_px(g, T, prob.intr) for g in (c.a, c.b))
            if uv_a is None or uv_b is None:
                continue
            ca, cb = _polygon_centroid(uv_a), _polygon_centroid(uv_b)
            u = (cb - ca) / np.linalg.norm(cb - ca)
            expected = (np.linalg.norm(cb - ca) - _ray_reach(uv_a, ca, u)
                        - _ray_reach(uv_b, cb, -u) - 4.0)
            np.testing.assert_allclose(mi, expected, atol=2e-3, err_msg=c.name)
            n += 1
    assert n > 20, n


def _polygon_centroid(uv):
    """Area centroid of a closed polygon (n, 2) (Green's theorem)."""
    x, y = uv[:, 0], uv[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    area = cr.sum() / 2
    return np.array([((x + x1) * cr).sum(), ((y + y1) * cr).sum()]) / (6 * area)


def test_sphere_occlusion_margin_is_the_angular_gap_of_the_sampled_cones():
    """Where the images are apart, the margin [px] is sqrt(fx fy) times the smallest angle
    between a silhouette ray of one sphere and one of the other, minus
    ``occlusion_margin_px``; where they overlap it is below -``occlusion_margin_px``."""
    cases, prob = _poses_and_margins(SphereOcclusion, "three_spheres", occlusion_margin_px=3.0)
    f = np.sqrt(prob.intr.fx * prob.intr.fy)
    apart = overlap = 0
    for c, poses, m in cases:
        for T, mi in zip(poses, m, strict=True):
            oa, ob = _in_camera(T, c.a.center), _in_camera(T, c.b.center)
            if min(oa[2], ob[2]) <= 0:
                continue
            ra = sphere_silhouette_rays(oa, c.a.radius, 360)
            rb = sphere_silhouette_rays(ob, c.b.radius, 360)
            ra, rb = (r / np.linalg.norm(r, axis=1, keepdims=True) for r in (ra, rb))
            axis_a, axis_b = oa / np.linalg.norm(oa), ob / np.linalg.norm(ob)
            # disjoint cones: no silhouette ray of either inside the other cone
            inside = (np.max(ra @ axis_b) > rb[0] @ axis_b
                      or np.max(rb @ axis_a) > ra[0] @ axis_a)
            if inside:
                overlap += 1
                assert mi < -3.0, (c.name, mi)
                continue
            gap = np.arccos(np.clip(np.max(ra @ rb.T), -1, 1))
            np.testing.assert_allclose(mi, f * gap - 3.0, atol=0.05, err_msg=c.name)
            apart += 1
    assert apart > 10 and overlap > 3, (apart, overlap)


def test_margins_are_scaled_by_their_units_scale_in_g_star():
    """A margin in px is divided by ``PX_SCALE``, one in m by ``M_SCALE`` (not the same)."""
    assert unit_scale("px") == PX_SCALE and unit_scale("m") == M_SCALE
    assert PX_SCALE != M_SCALE
    units = {type(c).__name__: (c.unit, c.scale) for scene in ("obstacle", "two_circles")
             for c in _problem(scene, circle_separation=True)[0].constraints}
    assert units["Depth"] == ("m", M_SCALE) and units["FieldOfView"] == ("px", PX_SCALE)
    assert units["ObstacleClearance"] == ("m", M_SCALE)
    assert units["ArmReach"] == ("m", M_SCALE)
    assert units["CircleSeparation"] == ("px", PX_SCALE)


def test_pairs_are_every_unordered_pair_of_a_kind_later_index_first():
    prob, _ = _problem("three_spheres")
    model = prob.model
    got = [(i, a.name, j, b.name) for (i, a), (j, b) in pairs(model, "sphere")]
    idx = [i for i, g in enumerate(model) if g.kind == "sphere"]
    assert len(idx) == 3
    expected = [(idx[u], model[idx[u]].name, idx[v], model[idx[v]].name)
                for u in range(3) for v in range(3) if v < u]
    assert got == expected
    assert pairs(model, "circle") == []


@pytest.mark.parametrize("scene,cfg", [("three_spheres", {"occlusion": "paper"}),
                                       ("three_spheres", {}), ("obstacle", {})])
def test_margins_warn_about_nothing_where_an_image_is_not_an_ellipse(scene, cfg):
    """Poses with targets behind the camera give INVALID_PX or a negative margin, silently:
    no floating-point warning escapes :meth:`Constraint.margin`."""
    prob, T_end = _problem(scene, **cfg)
    terms = path_terms(_wild_path(T_end), prob.model, np.linspace(0, 1, 101))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        margins = [Constraint.margin(c, terms) for c in prob.constraints]
    assert any(np.any(mi == INVALID_PX) for mi in margins)


def test_eq47_margin_is_invalid_where_either_sphere_is_cut_by_the_camera_plane():
    """Eq. (47) needs both images: a pair with one sphere cut by the plane z = 0 (no
    elliptical image) gets INVALID_PX (less the margin, as every eq. 47 value), whatever
    the other's image."""
    prob, T_end = _problem("three_spheres", occlusion="paper", occlusion_margin_px=2.0)
    path = _wild_path(T_end)
    w = np.linspace(0, 1, 101)
    terms = path_terms(path, prob.model, w)
    n_one = 0
    for c in prob.constraints:
        if type(c) is Eq47Separation:
            z = [np.array([_in_camera(T, g.center)[2] for T in path.poses(w)]) for g in (c.a, c.b)]
            cut = [np.abs(zi) < g.radius for zi, g in zip(z, (c.a, c.b), strict=True)]
            m = c.margin(terms)
            np.testing.assert_array_equal(m[cut[0] | cut[1]], INVALID_PX - 2.0)
            n_one += int(np.sum(cut[0] ^ cut[1]))
    assert n_one > 5, n_one
