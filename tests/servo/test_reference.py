"""What the servo loop tracks (servo/reference.py): the reference's rows against the
spheres' silhouettes projected point by point, the tracker's interpolation and time law
against values worked out by hand, and the alpha-beta filter's recursion written out."""

from collections import deque
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from brute_force import polygon_moments, project, sphere_silhouette_rays

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import transform_from_rotvec
from vs_mujoco.geometry.primitives import Sphere
from vs_mujoco.scene.settings import ControllerConfig, default_layout
from vs_mujoco.servo.reference import AlphaBetaFilter, Reference, Tracker, make_reference

MODEL = (Sphere("a", np.array([0.05, 0.02, 0.5]), 0.02, (1, 0, 0)),
         Sphere("b", np.array([-0.06, -0.01, 0.55]), 0.025, (0, 1, 0)))
LAYOUT = default_layout(MODEL)
INTR = Intrinsics(400.0, 400.0, 159.5, 119.5, 320, 240)


def _centroids(T):
    """Each sphere's image centroid seen from a camera at T (4, 4) in F0, from 4000
    tangent rays projected one by one (Green's theorem on the polygon)."""
    Ti = np.linalg.inv(T)
    out = []
    for g in MODEL:
        c = Ti[:3, :3] @ g.center + Ti[:3, 3]
        _, cx, cy, *_ = polygon_moments(project(sphere_silhouette_rays(c, g.radius)))
        out.append((cx, cy))
    return np.array(out)


def test_rows_are_the_projections_at_the_poses_and_the_last_is_measured():
    """make_reference's row k holds each sphere's centroid seen from pose k (against the
    brute-force silhouette), but the last row is the measured desired features as given;
    ellipses and centroid tracks in px are fx X + cx, fy Y + cy of those rows' images."""
    T1 = transform_from_rotvec(np.array([0.0, 0.05, 0.02]), np.array([0.02, 0.0, 0.03]))
    T2 = transform_from_rotvec(np.array([0.02, 0.1, 0.0]), np.array([0.04, 0.01, 0.06]))
    s_meas = np.arange(LAYOUT.size) * 1e-3
    ref = make_reference(np.array([np.eye(4), T1, T2]), np.array([0, 0.4, 1.0]), MODEL, LAYOUT,
                         s_meas)
    assert ref.num_seg == 2 and ref.layout is LAYOUT and ref.t is None
    for k, T in enumerate((np.eye(4), T1)):
        for i, (cx, cy) in enumerate(_centroids(T)):
            np.testing.assert_allclose(ref.features[k][LAYOUT.target_index == i][:2], (cx, cy),
                                       atol=1e-7)
    np.testing.assert_array_equal(ref.features[2], s_meas)
    tracks = ref.centroid_tracks_px(INTR)
    for i in range(2):
        XY = np.array([_centroids(T)[i] for T in (np.eye(4), T1, T2)])
        np.testing.assert_allclose(tracks[i], XY * 400.0 + [159.5, 119.5], atol=1e-4)
    straight = Reference.straight(T2, MODEL, LAYOUT, s_meas)
    np.testing.assert_array_equal(straight.w, [0.0, 1.0])
    np.testing.assert_array_equal(straight.features, ref.features[[0, 2]])


def test_a_plan_is_tracked_as_planned_or_refused():
    """from_plan keeps the plan's rows but the last (the measured desired view), and
    refuses a plan with a segment end without an image or a desired vector of another
    size."""
    feats = np.arange(3 * LAYOUT.size, dtype=float).reshape(3, -1)
    projs = [["p0"], ["p1"], ["p2"]]
    plan = SimpleNamespace(w=np.array([0.0, 0.5, 1.0]), features=feats, layout=LAYOUT,
                           projections=projs)
    s = -np.ones(LAYOUT.size)
    ref = Reference.from_plan(plan, s)
    np.testing.assert_array_equal(ref.features[:2], feats[:2])
    np.testing.assert_array_equal(ref.features[2], s)
    assert ref.projections == projs and feats[2, 0] == 2 * LAYOUT.size  # the plan unchanged
    with pytest.raises(InvalidArgumentError, match="no image"):
        Reference.from_plan(SimpleNamespace(**{**vars(plan),
                                               "projections": [["p0"], None, ["p2"]]}), s)
    with pytest.raises(InvalidArgumentError, match=r"shape \(5,\)"):
        Reference.from_plan(plan, np.zeros(5))


def _timed():
    """Rows at t = 0, 1, 3 s with features 0, 10, 30 (per row, every feature), rates 10,
    10, 0, postures 0, 1, 5 rad and twists 1, 2, 4."""
    f = np.array([[0.0, 0.0], [10.0, 20.0], [30.0, 60.0]])
    return Reference(f, [[], [], []], np.array([0, 0.5, 1]), None, t=np.array([0.0, 1.0, 3.0]),
                     rates=np.array([[10.0, 20.0], [10.0, 20.0], [0.0, 0.0]]),
                     postures=np.array([[0.0] * 7, [1.0] * 7, [5.0] * 7]),
                     twists=np.array([[1.0] * 6, [2.0] * 6, [4.0] * 6]))


def test_the_trajectory_tracker_interpolates_in_time():
    """At tau = 2 s (half way from row 1 to row 2): s* = 20 (and 40), ds*/dt = 5 (10),
    the posture 3 rad, its rate (5 - 1) / 2 = 2 rad/s, the twist 3; the nearest row is 2 at
    a = 0.5, and row 1 just before. Past the end: the last row, zero rates."""
    cfg = ControllerConfig(hold_error_px=10.0)
    tr = Tracker(_timed(), cfg)
    assert tr.timed and not tr.final
    tr.advance(2.0, 0.0)
    s, r, k = tr.desired()
    np.testing.assert_allclose(s, [20.0, 40.0])
    np.testing.assert_allclose(r, [5.0, 10.0])
    assert k == 2
    np.testing.assert_allclose(tr.posture(), 3.0)
    np.testing.assert_allclose(tr.posture_rate(), 2.0)
    np.testing.assert_allclose(tr.planned_twist(), 3.0)
    tr.tau = 1.9
    assert tr.desired()[2] == 1
    np.testing.assert_allclose(tr.desired()[0], [19.0, 38.0])
    tr.advance(1.1, 0.0)
    assert tr.final
    s, r, k = tr.desired()
    np.testing.assert_array_equal(s, [30.0, 60.0])
    np.testing.assert_array_equal(r, [0.0, 0.0])
    assert k == 2
    np.testing.assert_array_equal(tr.posture(), 5.0)
    np.testing.assert_array_equal(tr.posture_rate(), 0.0)
    np.testing.assert_array_equal(tr.planned_twist(), 0.0)


@pytest.mark.parametrize("emax,rate", [(0.0, 1.0), (10.0, 1.0), (15.0, 0.5), (19.0, 0.1),
                                       (20.0, 0.0), (35.0, 0.0), (np.inf, 0.0),
                                       (np.nan, 0.0)])
def test_the_time_law_slows_above_the_hold_error_and_holds_at_twice_it(emax, rate):
    """rate = clip(2 - e / hold_error_px, 0, 1), tau += rate dt; the feed-forward (the
    posture rate, the planned twist) is scaled by it; a non-finite error holds."""
    tr = Tracker(_timed(), ControllerConfig(hold_error_px=10.0))
    tr.advance(0.5, emax)
    assert tr.rate == pytest.approx(rate) and tr.tau == pytest.approx(0.5 * rate)
    np.testing.assert_allclose(tr.posture_rate(), rate * 1.0)  # (1 - 0) / (1 - 0)
    np.testing.assert_allclose(tr.planned_twist(), rate * (1 + tr.tau))


def test_segments_are_passed_below_the_segment_threshold():
    """Segments mode (or a reference without times): s_i* in turn, each passed while the
    error to it is below segment_threshold_px, the convergence window cleared at each; the
    time does not move."""
    ref = _timed()
    cfg = ControllerConfig(tracking="segments", segment_threshold_px=3.0)
    tr = Tracker(ref, cfg)
    assert not tr.timed and tr.seg == 1
    np.testing.assert_array_equal(tr.desired()[0], ref.features[1])
    assert tr.desired()[1] is None and tr.posture() is None and tr.planned_twist() is None
    lay = SimpleNamespace(pixel_error=lambda s, r, intr: s - r)
    window = deque([np.zeros(2)])
    err = tr.pass_segments(np.array([12.0, 21.0]), np.array([2.0, 2.9]), lay, INTR, window)
    assert tr.seg == 2 and tr.final and len(window) == 0  # passed row 1, at the last
    np.testing.assert_array_equal(err, [12.0 - 30.0, 21.0 - 60.0])
    tr2 = Tracker(ref, cfg)
    window = deque([np.zeros(2)])
    tr2.pass_segments(np.zeros(2), np.array([2.0, 3.0]), lay, INTR, window)
    assert tr2.seg == 1 and len(window) == 1  # 3.0 px is not below 3.0
    tr2.advance(1.0, 0.0)
    assert tr2.tau == 0.0
    untimed = Tracker(replace(ref, t=None), ControllerConfig())
    assert not untimed.timed


def test_the_alpha_beta_filter_recursion():
    """Written out for alpha 0.5, beta 0.1, dt 0.1: the first measurement passes through
    (velocity 0); then predict s + v dt, correct by alpha r and v by beta r / dt. On a ramp
    the filter's lag decays to zero (a constant-velocity model has no steady-state error on
    a ramp)."""
    f = AlphaBetaFilter(0.5, 0.1)
    np.testing.assert_array_equal(f(np.array([1.0, 2.0]), 0.1), [1.0, 2.0])
    out = f(np.array([2.0, 2.0]), 0.1)  # r = (1, 0): s = 1.5, v = 1.0
    np.testing.assert_allclose(out, [1.5, 2.0])
    np.testing.assert_allclose(f.v, [1.0, 0.0])
    out = f(np.array([3.0, 2.0]), 0.1)  # pred 1.6, r 1.4: s 2.3, v 1 + 1.4 = 2.4
    np.testing.assert_allclose(out, [2.3, 2.0])
    np.testing.assert_allclose(f.v, [2.4, 0.0])
    g = AlphaBetaFilter(0.5, 0.1)
    t = np.arange(400) * 0.01
    ys = [g(np.array([3.0 * x]), 0.01)[0] for x in t]
    assert abs(ys[-1] - 3.0 * t[-1]) < 1e-6 and g.v[0] == pytest.approx(3.0, abs=1e-5)
    h = AlphaBetaFilter(0.5, 0.1)  # a non-finite state restarts the filter
    h(np.array([np.nan]), 0.1)
    np.testing.assert_array_equal(h(np.array([4.0]), 0.1), [4.0])
