"""The execution allowance (:mod:`vs_mujoco.planning.allowance`): the estimate's effect on
the features against finite differences of projected features, the adjoint against a
transformed twist, and the thin-margin decision."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import expm

from vs_mujoco.geometry.frames import invert_transform, skew
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
from vs_mujoco.planning.allowance import (
    ExecutionAllowance,
    adjoint,
    image_effect_px,
    predicted_margins,
    thin_margin_note,
)
from vs_mujoco.planning.plan import ConstraintResult
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.settings import PlannerConfig, layout_for
from vs_mujoco.sim.views import resolve_views

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def _hat(xi: np.ndarray) -> np.ndarray:
    """The 4x4 matrix of a twist [v, omega]."""
    X = np.zeros((4, 4))
    X[:3, :3] = skew(xi[3:])
    X[:3, 3] = xi[:3]
    return X


def test_adjoint_moves_a_twist_between_frames():
    """Ad(T) xi is the twist whose exponential is T exp(xi) T^-1 (matrix exponentials)."""
    rng = np.random.default_rng(3)
    T = expm(_hat(rng.normal(size=6)))
    xi = 1e-3 * rng.normal(size=6)
    want = T @ expm(_hat(xi)) @ invert_transform(T)
    np.testing.assert_allclose(expm(_hat(adjoint(T) @ xi)), want, atol=1e-12)


@pytest.mark.parametrize("scene_name", ["three_spheres", "two_circles"])
def test_image_effect_is_the_finite_difference_of_the_features(scene_name):
    """For a covariance of rank one (the estimate off along one twist delta only), the effect
    at 1 sigma is the largest |px change| of any feature over the path when every pose T(w)
    moves by the rigid motion T(1) exp(w delta) T(1)^-1, by central differences of the
    projected features (no interaction matrix)."""
    scene = load_scene(SCENES / f"{scene_name}.toml")
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    layout = layout_for(model, scene.features)
    intr = scene.camera.intrinsics_estimate
    path = PolynomialPath(views.T_initial_desired)
    delta = np.array([0.004, -0.002, 0.003, 0.01, -0.02, 0.015])
    effect = image_effect_px(path, model, layout, intr, np.outer(delta, delta), 1.0, n=11)
    T_end, h, worst = path.pose(1.0), 1e-4, 0.0
    for w in np.linspace(0.0, 1.0, 11)[1:]:
        T = path.pose(float(w))
        moved = [T_end @ expm(_hat(sgn * h * w * delta)) @ invert_transform(T_end) @ T
                 for sgn in (1.0, -1.0)]
        sp, sm = (stacked_features(project_targets(model, M), layout)[0] for M in moved)
        worst = max(worst, float(np.max(np.abs(layout.pixel_error(sp, sm, intr)) / (2 * h))))
    assert effect == pytest.approx(worst, rel=1e-3)
    # and it scales with the confidence
    assert image_effect_px(path, model, layout, intr, np.outer(delta, delta), 2.0,
                           n=11) == pytest.approx(2 * effect)


def _plan(*results: ConstraintResult) -> SimpleNamespace:
    return SimpleNamespace(constraints=list(results))


def test_margins_kept_add_the_configured_margin_and_lose_the_allowance():
    """A FOV margin of 2 px beyond the 10 px of fov_margin_px keeps 12 px; an occlusion
    margin of 1 px beyond the 2 px gap keeps 3 px; a margin in m, or a polynomial's sampled
    values (certify's "(polynomial)" rows, in px), is not an image margin kept."""
    cfg = PlannerConfig()
    plan = _plan(ConstraintResult("a.fov", "px", 2.0, 0.5),
                 ConstraintResult("a|b.occlusion", "px", 1.0, 0.7),
                 ConstraintResult("a.depth", "m", 0.001, 0.1),
                 ConstraintResult("a.ellipse (polynomial)", "px", -50.0, 0.2))
    allow = ExecutionAllowance(1.5, 2.0, 2.0)
    got = predicted_margins(plan, cfg, allow)
    assert [m.name for m in got] == ["a|b.occlusion", "a.fov"]
    assert [m.kept_px for m in got] == [3.0, 12.0]
    assert [m.predicted_px for m in got] == [-0.5, 8.5]
    note = thin_margin_note(plan, cfg, allow)
    assert note is not None and note.startswith("thin_margin: a|b.occlusion keeps 3.0 px")
    assert "3.5 px" in note
    assert thin_margin_note(plan, cfg, ExecutionAllowance(0.5, 2.0, 2.0)) is None
    # an unknown estimate uncertainty counts the tracking part alone, and says so
    note = thin_margin_note(plan, cfg, ExecutionAllowance(None, 3.5, 2.0))
    assert note is not None and "unknown" in note


def test_a_run_notes_or_refuses_a_plan_thinner_than_the_allowance():
    """three_spheres with a tracking allowance of the whole image diagonal (400 px, beyond any
    margin of a 320 x 240 image): the run refuses the plan before moving when
    planner.require_margin is set, the plan summary carrying the thin_margin note."""
    import dataclasses

    from vs_mujoco.pipeline.run import run_pipeline

    scene = load_scene(SCENES / "three_spheres.toml")
    strict = dataclasses.replace(scene, planner=dataclasses.replace(
        scene.planner, tracking_allowance=1.0, require_margin=True))
    rec = run_pipeline(strict, strategy="planned", seed=0).record
    assert str(rec.status) == "infeasible_plan", rec.message
    assert rec.message.startswith("thin_margin: ") and "require_margin" in rec.message
    assert rec.plan is not None and any(n.startswith("thin_margin") for n in rec.plan.notes)
    assert rec.frames in (0, None)
