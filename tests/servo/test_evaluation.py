"""The evaluation fields computed after the loop equal the per-frame computation."""

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.perception.extraction import STATUS_OK, Detection
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.evaluation import (
    ellipse_rows,
    fov_margins_px,
    measured_margins,
    sphere_gaps_px,
)


def _detections(rows, kinds):
    return [Detection(f"t{i}", k, STATUS_OK,
                      None if np.isnan(r[0]) else Ellipse(*r, units="px"), 0, 0, 0.0, False)
            for i, (r, k) in enumerate(zip(rows, kinds, strict=True))]


def test_margins_equal_the_per_frame_computation():
    """Random ellipses (overlapping, apart, cut by the border, missing) in 200 frames."""
    scene = load_scene(SCENES / "quick.toml")
    intr = scene.camera.intrinsics
    kinds = ["sphere", "sphere", "circle", "sphere"]
    rng = np.random.default_rng(0)
    N = 200
    E = np.full((N, len(kinds), 5), np.nan)
    for k in range(N):
        for i in range(len(kinds)):
            if rng.uniform() < 0.1:
                continue  # no ellipse for this target in this frame
            e = Ellipse.from_axes(rng.uniform(-20, intr.width + 20), rng.uniform(0, intr.height),
                                  rng.uniform(5, 60), rng.uniform(3, 40), rng.uniform(0, np.pi))
            E[k, i] = (e.xc, e.yc, e.mu20, e.mu11, e.mu02)
    fov, gap = fov_margins_px(E, intr), sphere_gaps_px(E, kinds)
    overlap = 0
    for k in range(N):
        dets = _detections(E[k], kinds)
        if all(d.ellipse_px is None for d in dets):
            assert np.isnan(fov[k]) and np.isnan(gap[k])
            continue
        f, g = measured_margins(dets, intr, kinds)
        np.testing.assert_allclose(fov[k], f, rtol=0, atol=1e-9)
        np.testing.assert_allclose(gap[k], g, rtol=0, atol=1e-9)
        overlap += bool(g < 0)
    assert 0 < overlap < N  # both cases were exercised


def test_ellipse_rows_round_trip():
    e = Ellipse.from_axes(10.0, 20.0, 5.0, 3.0, 0.3)
    rows = ellipse_rows(_detections([[e.xc, e.yc, e.mu20, e.mu11, e.mu02],
                                     [np.nan] * 5], ["sphere", "circle"]))
    np.testing.assert_array_equal(rows[0], [e.xc, e.yc, e.mu20, e.mu11, e.mu02])
    assert np.all(np.isnan(rows[1]))


@pytest.mark.parametrize("frames", [0, 1])
def test_empty_and_single_frame_records(frames):
    scene = load_scene(SCENES / "quick.toml")
    E = np.full((frames, 3, 5), np.nan)
    assert fov_margins_px(E, scene.camera.intrinsics).shape == (frames,)
    assert sphere_gaps_px(E, ["sphere"] * 3).shape == (frames,)


def test_largest_semi_axis_equals_the_ellipses_own():
    from vs_mujoco.servo.evaluation import largest_semi_axis_px

    rng = np.random.default_rng(4)
    es = [Ellipse.from_axes(*rng.uniform(0, 300, 2), *sorted(rng.uniform(1, 80, 2))[::-1],
                            rng.uniform(-np.pi, np.pi)) for _ in range(12)]
    rows = np.array([[e.xc, e.yc, e.mu20, e.mu11, e.mu02] for e in es] + [[np.nan] * 5])
    np.testing.assert_allclose(largest_semi_axis_px(rows), max(e.semi_axes[0] for e in es),
                               rtol=1e-12)
    assert largest_semi_axis_px(np.full((3, 5), np.nan)) == 0.0
