"""Each constraint module's certificate against its own sampled margin.

Every constraint object of :mod:`vs_mujoco.planning` gives both its polynomial(s) and its
geometric margin. Here, on random paths of the project's scenes, at sampled w: all of a
constraint's exact polynomials (Chebyshev, built on ``chebyshev_w``) are positive iff its
sampled margin is positive. The pairing is the object's own; no names are matched. The
sampled-only constraints (eq. 47) have no polynomial; their margin is checked against the true
image gap instead (eq. 47 is necessary for disjoint images).
"""

import dataclasses
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.geometry.path import PolynomialPath, chebyshev_w
from vs_mujoco.geometry.projection import ellipse_gap_px
from vs_mujoco.geometry.targets import project_targets, targets_in_frame
from vs_mujoco.planning.certify import evaluate
from vs_mujoco.planning.constraint import Constraint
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

#: (constraint class, scene, planner settings): each polynomial constraint where it has both
#: signs on random paths (depth: a margin as large as the targets' typical depth).
POLYNOMIAL_CASES = [
    (Depth, "three_spheres", {"depth_margin": 0.25}),
    (Depth, "two_circles", {"depth_margin": 0.3}),
    (FieldOfView, "two_circles", {}),
    (FieldOfView, "three_spheres", {}),
    (ObstacleClearance, "obstacle", {}),
    (SphereOcclusion, "three_spheres", {"occlusion_margin_px": 0.0}),
    # the arm's reach, its radius set where random paths cross it
    (ArmReach, "three_spheres", {"reach_radius": 0.6}),
]
#: (class, scene, settings, shift [m] of the second target along x of F0: the two rings of
#: two_circles intersect in space, so unshifted their images always overlap).
SAMPLED_CASES = [
    (Eq47Separation, "three_spheres", {"occlusion": "paper", "occlusion_margin_px": 0.0}, 0.0),
    (CircleSeparation, "two_circles", {"circle_separation": True, "occlusion_margin_px": 0.0},
     0.1),
]


@cache
def _scene(name):
    scene = load_scene(SCENES / f"{name}.toml")
    return scene, resolve_views(scene)


def _problem(name, shift=0.0, reach_radius=None, **cfg):
    """The pipeline's planning problem of a scene (obstacles included), settings changed;
    with ``reach_radius`` [m], the arm's reach (arm.arm_reach) at that radius."""
    from vs_mujoco.planning.arm import arm_reach
    from vs_mujoco.sim.robot import Kinematics

    scene, views = _scene(name)
    model = list(targets_in_frame(scene.targets, views.T_world_initial))
    if shift:
        model[1] = dataclasses.replace(model[1], center=model[1].center + [shift, 0.0, 0.0])
    reach = None
    if reach_radius is not None:
        r = arm_reach(Kinematics(scene.camera.T_hand_camera), views, views.T_initial_desired)
        reach = Reach(r.shoulder, r.wrist_in_camera, reach_radius)
    prob = planning_problem(scene, tuple(model), views, reach)
    return (dataclasses.replace(prob, model=tuple(model),
                                config=dataclasses.replace(prob.config, **cfg)),
            views.T_initial_desired)


def _random_path(T_end, rng, scale=0.5):
    return PolynomialPath(T_end, 2, 2, rng.normal(0, scale, (1, 4)), rng.normal(0, 0.1, (1, 3)))


def _samples(prob, T_end, seed, n_paths, n_w):
    """Random paths and samples: (path, w (n_w,), exact terms, sampled terms) for each."""
    rng = np.random.default_rng(seed)
    for _ in range(n_paths):
        path = _random_path(T_end, rng)
        w = rng.uniform(0, 1, n_w)
        yield (path, w, path_terms(path, prob.model, chebyshev_w()),
               path_terms(path, prob.model, w))


def _values(p, w):
    """A constraint polynomial (or a constant) at w (N,)."""
    return p(w) if callable(p) else np.full_like(w, p)


def _concrete(cls):
    subs = [s for c in cls.__subclasses__() for s in [c, *_concrete(c)]]
    return {s for s in subs if not getattr(s, "__abstractmethods__", None)}


def test_every_constraint_kind_is_checked():
    checked = {c for c, *_ in POLYNOMIAL_CASES + SAMPLED_CASES}
    assert _concrete(Constraint) <= checked


@pytest.mark.parametrize("kind,scene,cfg", POLYNOMIAL_CASES,
                         ids=[f"{k.__name__}-{s}" for k, s, _ in POLYNOMIAL_CASES])
def test_polynomials_and_margin_agree_in_sign(kind, scene, cfg):
    prob, T_end = _problem(scene, **cfg)
    cons = [c for c in prob.constraints if type(c) is kind]
    assert cons
    n_pos = n_neg = 0
    for _, w, exact, sampled in _samples(prob, T_end, 11, 15, 20):
        for c in cons:
            polys = c.polynomials(exact)
            assert polys, c.name
            certified = np.all([_values(p, w) > 0 for p in polys.values()], axis=0)
            m = c.margin(sampled)
            assert m.shape == w.shape
            keep = np.abs(m) > 1e-6  # on the border: rounding decides, not geometry
            np.testing.assert_array_equal(certified[keep], m[keep] > 0, err_msg=c.name)
            n_pos += int(np.sum(m[keep] > 0))
            n_neg += int(np.sum(m[keep] < 0))
    assert n_pos > 20 and n_neg > 20, (n_pos, n_neg)


@pytest.mark.parametrize("kind,scene,cfg,shift", SAMPLED_CASES,
                         ids=[f"{k.__name__}-{s}" for k, s, *_ in SAMPLED_CASES])
def test_sampled_only_margin_is_necessary_for_disjoint_images(kind, scene, cfg, shift):
    prob, T_end = _problem(scene, shift, **cfg)
    cons = [c for c in prob.constraints if type(c) is kind]
    assert cons
    apart = overlap = 0
    for path, w, exact, sampled in _samples(prob, T_end, 12, 10, 10):
        for c in cons:
            assert c.polynomials(exact) == {}
            m = c.margin(sampled)
            for i, T in enumerate(path.poses(w)):
                try:
                    projs = project_targets(prob.model, T)
                except ProjectionError:
                    continue
                gap = ellipse_gap_px(projs[c.ia].ellipse.to_pixels(prob.intr),
                                     projs[c.ib].ellipse.to_pixels(prob.intr))
                if abs(gap) < 0.5:
                    continue
                if gap > 0:
                    apart += 1
                    assert m[i] > 0, (c.name, gap, m[i])
                else:
                    overlap += 1
    assert apart > 10 and overlap > 10, (apart, overlap)


def test_each_polynomial_result_carries_its_own_constraints_margin():
    """In :func:`evaluate`, a polynomial's result has the margin of the constraint it came
    from."""
    prob, T_end = _problem("obstacle", circle_separation=True)
    path = _random_path(T_end, np.random.default_rng(13))
    _, results = evaluate(path, prob)
    by_name = {r.name: r for r in results}
    exact = path_terms(path, prob.model, chebyshev_w())
    n = 0
    for c in prob.constraints:
        for name in c.polynomials(exact):
            r, own = by_name[f"{name} (polynomial)"], by_name[c.name]
            assert (r.unit, r.margin_min, r.w_margin) == (own.unit, own.margin_min, own.w_margin)
            n += 1
    assert n == sum(r.poly_min is not None for r in results) > 0
