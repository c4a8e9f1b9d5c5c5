"""The field-of-view polynomials border by border, against sampled outlines.

``test_constraints`` checks that all of a target's FOV polynomials together agree with its
margin; one border's polynomial can then be wrong where another border decides. Here each
border's pair (g5..g8 with its side condition h5..h8, eqs. 36-43) is checked on its own: on
random paths of the project's scenes and random image boxes (each border drawn where the
images are, so that every border is crossed), ``g > 0 and h > 0`` iff the target's outline,
sampled in 3-D and projected point by point (``tests/brute_force.py``), lies on the inner
side of that border.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from brute_force import circle_points, project, sphere_silhouette_rays

from vs_mujoco.geometry.path import PolynomialPath, chebyshev_w
from vs_mujoco.geometry.primitives import Circle
from vs_mujoco.geometry.targets import targets_in_frame
from vs_mujoco.planning.fov import FieldOfView
from vs_mujoco.planning.scene_planner import planning_problem
from vs_mujoco.planning.terms import path_terms
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def _outline(target, T_f0_cam):
    """The target's outline (2000, 2) in normalised image coordinates; None where it is not
    wholly in front of the camera."""
    R, t = T_f0_cam[:3, :3], T_f0_cam[:3, 3]
    c = R.T @ (target.center - t)
    if isinstance(target, Circle):
        P = circle_points(c, R.T @ target.normal, target.radius, 2000)
    elif np.linalg.norm(c) > target.radius:
        P = sphere_silhouette_rays(c, target.radius, 2000)
    else:
        return None
    return project(P) if np.min(P[:, 2]) > 1e-3 else None


@pytest.mark.parametrize("scene", ["two_circles", "three_spheres"])
def test_each_border_polynomial_holds_iff_the_outline_is_inside_that_border(scene):
    s = load_scene(SCENES / f"{scene}.toml")
    views = resolve_views(s)
    prob = planning_problem(s, tuple(targets_in_frame(s.targets, views.T_world_initial)),
                            views)
    rng = np.random.default_rng(21)
    count = {b: [0, 0] for b in ("right", "left", "bottom", "top")}
    for _ in range(25):
        path = PolynomialPath(views.T_initial_desired, 2, 2, rng.normal(0, 0.6, (1, 4)),
                              rng.normal(0, 0.15, (1, 3)))
        w = rng.uniform(0, 1, 15)
        exact = path_terms(path, prob.model, chebyshev_w())
        box = (rng.uniform(-0.5, 0.1), rng.uniform(-0.1, 0.5), rng.uniform(-0.4, 0.1),
               rng.uniform(-0.1, 0.4))
        L, R, T, B = box
        for c in (dataclasses.replace(c, box=box) for c in prob.constraints
                  if type(c) is FieldOfView):
            polys = {k.split(".", 1)[1]: p(w) for k, p in c.polynomials(exact).items()}
            for i, pose in enumerate(path.poses(w)):
                XY = _outline(c.target, pose)
                if XY is None:
                    continue
                assert polys["ellipse"][i] > 0
                # signed distance inside each border (normalised units)
                inside = {"right": R - XY[:, 0].max(), "left": XY[:, 0].min() - L,
                          "bottom": B - XY[:, 1].max(), "top": XY[:, 1].min() - T}
                for border, d in inside.items():
                    if abs(d) < 1e-6:  # on the border: rounding decides
                        continue
                    certified = polys[f"fov_{border}"][i] > 0 and polys[f"fov_{border}_side"][i] > 0
                    assert certified == (d > 0), (c.name, border, d)
                    count[border][int(d > 0)] += 1
    assert all(n_out > 5 and n_in > 5 for n_out, n_in in count.values()), count
