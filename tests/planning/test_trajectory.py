"""Trajectory tracking (issue 14): the time law, the feed-forward, the metrics, the straight
strategy."""

import dataclasses
import json

import numpy as np
import pytest
from conftest import SCENES, accel_ratio, without_execution_check

from vs_mujoco.cli.main import main
from vs_mujoco.exceptions import SceneError
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.outputs.jsonio import json_default
from vs_mujoco.pipeline.run import SMOOTHING_FRAMES, run_pipeline
from vs_mujoco.planning.trajectory import time_law
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views


def _controller(scene, **kw):
    return dataclasses.replace(scene, controller=dataclasses.replace(scene.controller, **kw))


def test_time_law_keeps_joint_rates_within_the_limits(spheres_scene):
    """Along the three-sphere plan's straight path, the joint velocities the time law asks
    for -- finite differences of IK solutions at its grid, against its own times -- stay
    within joint_velocity_fraction of the limits; the law starts and ends at rest and is
    monotone."""
    scene = spheres_scene
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    path = PolynomialPath(views.T_initial_desired)
    cfg = scene.controller
    law = time_law(path, cfg, kin, views.T_world_initial, views.q_initial, n=200)
    assert law.wdot[0] == 0 and law.wdot[-1] == 0 and np.all(np.diff(law.t) > 0)
    idx = np.arange(0, 200, 4)
    q = views.q_initial
    qs = []
    for i in idx:
        q = kin.solve_ik(views.T_world_initial @ path.pose(law.w[i]), q, limit_margin=0.0)
        qs.append(q)
    qdot = np.diff(np.array(qs), axis=0) / np.diff(law.t[idx])[:, None]
    assert np.max(np.abs(qdot) / kin.v_max) <= cfg.joint_velocity_fraction * 1.05
    # and the camera speed limits
    p = path.poses(law.w)[:, :3, 3]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(law.t)
    assert v.max() <= cfg.max_camera_speed * 1.01


def test_time_law_chain_poses_the_camera_on_the_path_and_gives_the_postures(spheres_scene):
    """The time law's IK chain: Pinocchio's forward kinematics of each configuration is the
    planned pose there (mm, mrad), the chain starts at the arm's initial configuration and is
    continuous (no branch jump between neighbours), and the postures interpolate it."""
    scene = spheres_scene
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    path = PolynomialPath(views.T_initial_desired)
    law = time_law(path, scene.controller, kin, views.T_world_initial, views.q_initial, n=200)
    assert law.ik_w is not None and law.ik_q is not None
    assert law.ik_w[0] == 0.0 and law.ik_w[-1] == 1.0
    np.testing.assert_allclose(law.ik_q[0], views.q_initial, atol=1e-6)
    for w, q in zip(law.ik_w, law.ik_q, strict=True):
        T = views.T_world_initial @ path.pose(w)
        D = np.linalg.inv(T) @ kin.camera_pose(q)
        assert np.linalg.norm(D[:3, 3]) < 1e-3 and np.linalg.norm(D[:3, :3] - np.eye(3)) < 1e-3
    assert np.max(np.abs(np.diff(law.ik_q, axis=0))) < 0.3
    mid = 0.5 * (law.ik_w[3] + law.ik_w[4])
    np.testing.assert_allclose(law.posture(np.array([mid]))[0],
                               0.5 * (law.ik_q[3] + law.ik_q[4]), atol=1e-12)
    np.testing.assert_allclose(law.posture(law.ik_w), law.ik_q, atol=1e-12)


def test_tracker_posture_follows_the_reference_time(spheres_scene):
    """The tracker's posture is the reference's at tau, interpolated, and the last one after
    the path's end."""
    from vs_mujoco.servo.reference import Reference, Tracker

    feats = np.zeros((3, 2))
    post = np.array([np.zeros(7), np.ones(7), 3 * np.ones(7)])
    ref = Reference(feats, [[], [], []], np.array([0.0, 0.5, 1.0]), None,
                    t=np.array([0.0, 1.0, 2.0]), rates=np.zeros((3, 2)), postures=post)
    tr = Tracker(ref, dataclasses.replace(spheres_scene.controller, tracking="trajectory"))
    np.testing.assert_allclose(tr.posture(), np.zeros(7))
    tr.tau = 1.5
    np.testing.assert_allclose(tr.posture(), 2 * np.ones(7))
    tr.tau = 5.0
    np.testing.assert_allclose(tr.posture(), 3 * np.ones(7))
    segs = Tracker(ref, dataclasses.replace(spheres_scene.controller, tracking="segments"))
    assert segs.posture() is None


def test_tracker_feed_forwards_follow_the_reference_time(spheres_scene):
    """The planned twist is the reference's at tau, interpolated, times the rate at which tau
    advances; the posture rate is the derivative of the posture in tau (central differences)
    times that rate; both are zero after the path's end and absent without a timed
    reference."""
    from vs_mujoco.servo.reference import Reference, Tracker

    post = np.array([np.zeros(7), np.arange(7.0), 3 * np.ones(7)])
    tw = np.array([np.zeros(6), np.ones(6), np.zeros(6)])
    ref = Reference(np.zeros((3, 2)), [[], [], []], np.array([0.0, 0.5, 1.0]), None,
                    t=np.array([0.0, 1.0, 3.0]), rates=np.zeros((3, 2)), postures=post,
                    twists=tw)
    tr = Tracker(ref, dataclasses.replace(spheres_scene.controller, tracking="trajectory"))
    for tau, rate in ((0.4, 1.0), (1.7, 1.0), (2.2, 0.5)):
        tr.tau, tr.rate = tau, rate
        h = 1e-6
        tr.tau = tau + h
        p1 = tr.posture()
        tr.tau = tau - h
        p0 = tr.posture()
        tr.tau = tau
        np.testing.assert_allclose(tr.posture_rate(), rate * (p1 - p0) / (2 * h), atol=1e-6)
        expected = np.interp(tau, ref.t, [0.0, 1.0, 0.0]) * rate * np.ones(6)
        np.testing.assert_allclose(tr.planned_twist(), expected, atol=1e-12)
    tr.tau = 3.5
    assert not np.any(tr.posture_rate()) and not np.any(tr.planned_twist())
    segs = Tracker(ref, dataclasses.replace(spheres_scene.controller, tracking="segments"))
    assert segs.posture_rate() is None and segs.planned_twist() is None


def test_reference_twists_integrate_to_the_planned_poses(spheres_scene):
    """The timed reference's camera twists (camera frame, OpenCV axes), integrated over the
    reference's times from the first pose (p' = R v, R' = R [omega]x, midpoint steps on a
    20x finer grid of linear interpolation), give the path's poses at the rows: within 1 mm
    and 1 mrad along the whole three-sphere path, which moves tens of cm."""
    from vs_mujoco.geometry.frames import rotvec_to_matrix
    from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
    from vs_mujoco.planning.trajectory import timed_reference
    from vs_mujoco.scene.settings import default_layout

    scene = spheres_scene
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    # a curved path: the translation's free coefficient bends it sideways
    path = PolynomialPath(views.T_initial_desired, 2, 2, d=np.array([[0.05, -0.03, 0.02]]))
    law = time_law(path, scene.controller, kin, views.T_world_initial, views.q_initial, n=200)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    layout = default_layout(model)
    ref0 = path.poses(law.w)
    s_end = stacked_features(project_targets(model, ref0[-1]), layout)[0]
    ref = timed_reference(path, law, model, layout, s_end)
    assert ref.twists is not None and ref.twists.shape == (len(law.t), 6)
    assert not np.any(ref.twists[0]) and not np.any(ref.twists[-1])
    p, R = ref0[0][:3, 3].copy(), ref0[0][:3, :3].copy()
    sub = 20
    for i in range(len(law.t) - 1):
        dt = (law.t[i + 1] - law.t[i]) / sub
        for k in range(sub):
            a = (k + 0.5) / sub
            xi = (1 - a) * ref.twists[i] + a * ref.twists[i + 1]
            p = p + R @ xi[:3] * dt
            R = R @ rotvec_to_matrix(xi[3:] * dt)
        D = np.linalg.inv(ref0[i + 1][:3, :3]) @ R
        assert np.linalg.norm(p - ref0[i + 1][:3, 3]) < 1e-3, i
        assert np.linalg.norm(D - np.eye(3)) < 1e-3, i
    assert np.linalg.norm(ref0[-1][:3, 3] - ref0[0][:3, 3]) > 0.1


def test_feed_forward_alone_moves_the_features_along_the_reference(quick_sim):
    """With (almost) no feedback and no noise, the features measured on the rendered images
    follow s*(t): the feed-forward term alone carries the camera along the planned path.
    (The execution check is off: with no feedback the arm cannot close the gap between the
    planned end and the desired view, and the check rightly refuses the plan.)"""
    sim, scene = quick_sim
    # the camera capped at 0.1 m/s and 0.5 rad/s: at the arm's own limits the path takes
    # about 0.4 s, too few frames to compare the features with the reference
    scene = without_execution_check(_controller(
        scene, gain=1e-6, time_limit=3.0, max_camera_speed=0.1, max_camera_rotation_speed=0.5,
        max_camera_acceleration=0.2, max_camera_angular_acceleration=1.0))
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera,
                                                                  feature_noise_px=0.0))
    result = run_pipeline(scene, sim=sim)
    r = result.loop.record
    ref = result.reference
    moving = (r["reference_time"] > 0) & (r["reference_time"] < ref.t[-1]) & ~r["braking"]
    assert moving.sum() > 20
    err = np.abs(r["features_measured_px"] - r["features_desired_px"])[moving]
    # the centroids (columns 0, 1 of each sphere's [x, y, 1/m00])
    cols = [0, 1, 3, 4, 6, 7]
    moved = np.abs(r["features_desired_px"][moving][-1] - r["features_desired_px"][moving][0])
    assert moved[cols].max() > 15  # the reference itself moved far more than the tolerance
    assert err[:, cols].max() < 3.0, err[:, cols].max()


@pytest.fixture(scope="module")
def quick_trajectory_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("traj") / "q"
    code = main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet", "--no-video"])
    return code, out


def test_trajectory_mode_converges_with_metrics_consistent_with_the_record(
        quick_trajectory_run):
    """result.json's tracking metrics against references computed another way from
    trajectory.npz and plan.json: the smoothed length with scipy's uniform filter (15 frames,
    ends held); the planned length as the integral of |dt/dw| by adaptive quadrature (the
    record's 2001-point chord sum under-estimates it by O(1/2000^2) of the length); the
    deviation as each frame's distance to the continuous path, minimised over w (the record's
    nearest of 2001 samples lies between that distance d and sqrt(d^2 + (h/2)^2), h the
    longest chord between samples, up to the minimiser's 10 nm)."""
    from scipy.integrate import quad
    from scipy.ndimage import uniform_filter1d
    from scipy.optimize import minimize_scalar

    code, out = quick_trajectory_run
    assert code == 0
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "converged" and r["strategy"] == "planned"
    tr = r["tracking"]
    plan = json.loads((out / "plan.json").read_text())
    with np.load(out / "trajectory.npz") as z:
        T = z["T_world_camera"]
        t = z["t"]
    p = T[:, :3, 3]
    assert tr["executed_path_length_m"] == pytest.approx(
        np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    ps = uniform_filter1d(p, SMOOTHING_FRAMES, axis=0, mode="nearest")
    assert tr["smoothed_path_length_m"] == pytest.approx(
        np.sum(np.linalg.norm(np.diff(ps, axis=0), axis=1)), rel=1e-9)
    assert tr["time_to_converge_s"] == pytest.approx(t[r["end_frame"]])
    path = PolynomialPath(np.array(plan["segments"][-1]["T_initial_camera"]), plan["sigma"],
                          plan["tau"], np.array(plan["b"]), np.array(plan["d"]))

    def at(w):  # the camera centre in the world at abscissa w
        return (T[0] @ path.poses(np.array([w]))[0])[:3, 3]

    def speed(w, h=1e-6):
        return np.linalg.norm(at(min(w + h, 1.0)) - at(max(w - h, 0.0))) / (
            min(w + h, 1.0) - max(w - h, 0.0))

    length = quad(speed, 0.0, 1.0, limit=200, epsabs=1e-10)[0]
    assert tr["path_length_m"] == pytest.approx(length, rel=1e-5)
    assert plan["path_length_m"] == pytest.approx(length, rel=1e-5)
    ws = np.linspace(0, 1, 2001)
    P = (T[0] @ path.poses(ws))[:, :3, 3]
    h = np.max(np.linalg.norm(np.diff(P, axis=0), axis=1))
    dev = []
    for x in p:
        j = int(np.argmin(np.linalg.norm(P - x, axis=1)))
        lo, hi = ws[max(j - 2, 0)], ws[min(j + 2, len(ws) - 1)]
        dev.append(minimize_scalar(lambda w, x=x: np.linalg.norm(at(w) - x), bounds=(lo, hi),
                                   method="bounded", options={"xatol": 1e-10}).fun)
    d = max(dev)
    # 10 nm: the bounded minimiser's precision
    assert d - 1e-8 <= tr["max_deviation_m"] <= np.sqrt(d * d + h * h / 4) + 1e-8
    assert tr["max_deviation_m"] < 0.01


def test_trajectory_commands_keep_the_limits_with_the_real_frame_spacing(quick_sim):
    sim, scene = quick_sim
    result = run_pipeline(scene, sim=sim)
    r = result.loop.record
    assert result.record.status == "converged"
    assert accel_ratio(r) <= 1.0 + 1e-9
    kin = Kinematics(scene.camera.T_hand_camera)
    assert np.all(np.abs(r["qdot_cmd"]) <= kin.v_max * (1 + 1e-9))
    # the time law never asked for more than the limits: no command was scaled down
    tracking = ~r["braking"]
    assert np.min(r["command_scale"][tracking]) == pytest.approx(1.0)


def test_segments_mode_is_kept_for_the_reproduction(quick_sim):
    sim, scene = quick_sim
    result = run_pipeline(_controller(scene, tracking="segments"), sim=sim)
    assert result.record.status == "converged"
    assert result.reference.t is None
    np.testing.assert_array_equal(result.reference.features[:-1], result.plan.features[:-1])


def test_straight_strategy_on_two_circles_leaves_the_image(tmp_path):
    """The paper's Fig. 5b executed: the unplanned straight camera path cuts a circle by the
    image border; the run ends target_lost and keeps its record."""
    out = tmp_path / "s"
    assert main(["run", str(SCENES / "two_circles.toml"), "--strategy", "straight", "--out",
                 str(out), "--quiet", "--no-video"]) == 1
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "target_lost" and "cut_by_border" in r["message"]
    assert r["strategy"] == "straight"
    with np.load(out / "trajectory.npz") as z:
        assert len(z["t"]) == r["frames"] > 5
        codes = list(z["status_codes"])
        assert codes.index("cut_by_border") in z["target_status"][r["end_frame"]]


def test_no_plan_contradicting_strategy_is_refused(tmp_path, capsys):
    assert main(["run", str(SCENES / "quick.toml"), "--no-plan", "--strategy", "straight",
                 "--out", str(tmp_path / "o")]) == 2
    assert "contradicts" in capsys.readouterr().err


def test_tracking_choice_is_validated(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text((SCENES / "quick.toml").read_text().replace(
        "gain = 3.0", 'gain = 3.0\ntracking = "smooth"'))
    with pytest.raises(SceneError, match='one of "trajectory", "segments"') as e:
        load_scene(p)
    assert e.value.field == "controller.tracking" and e.value.path == str(p)


def test_alpha_beta_filter_tracks_a_ramp_and_reduces_noise():
    """A constant-velocity signal is tracked with no steady-state lag; white noise on it is
    reduced by the steady-state ratio of the alpha-beta filter (Kalata 1984): filtered /
    measured variance = (2 alpha^2 + 2 beta - 3 alpha beta) / (alpha (4 - 2 alpha - beta)),
    a standard-deviation ratio of 0.6159 for alpha 0.5, beta 0.1. Over 20000 samples the
    measured ratio spreads by 0.0016 (10 seeds); the tolerance 0.01 is six of those, and a
    filter of alpha 0.6 (ratio 0.68) or 0.4 (0.55) fails it."""
    from vs_mujoco.servo.reference import AlphaBetaFilter

    rng = np.random.default_rng(0)
    dt, n = 1 / 30, 20000
    t = np.arange(n) * dt
    truth = np.stack([0.1 * t, -0.05 * t + 0.2], 1)
    f = AlphaBetaFilter(0.5, 0.1)
    clean = np.array([f(s, dt) for s in truth])
    assert np.max(np.abs(clean[-100:] - truth[-100:])) < 1e-9
    f = AlphaBetaFilter(0.5, 0.1)
    noisy = truth + rng.uniform(-1e-3, 1e-3, truth.shape)
    out = np.array([f(s, dt) for s in noisy])
    raw_err = np.std(noisy[100:] - truth[100:])
    filt_err = np.std(out[100:] - truth[100:])
    a, b = 0.5, 0.1
    ratio = np.sqrt((2 * a * a + 2 * b - 3 * a * b) / (a * (4 - 2 * a - b)))
    assert filt_err / raw_err == pytest.approx(ratio, abs=0.01), (filt_err, raw_err, ratio)


def test_written_result_keeps_every_part_of_the_run(quick_sim, tmp_path):
    """write_outputs returns the run with the writers' warnings, nothing else changed (it
    once dropped the tracked path)."""
    from vs_mujoco.outputs.run_folder import write_outputs

    sim, scene = quick_sim
    views = resolve_views(scene)
    result = run_pipeline(scene, sim=sim, views=views)
    (tmp_path / "figures").mkdir()
    written = write_outputs(result, scene, views, tmp_path)
    assert written.tracked_path is result.tracked_path is not None
    assert written.loop is result.loop and written.plan is result.plan
    # the record unchanged but for the warnings, and what the loop measured
    a, b = written.record.to_dict(), result.record.to_dict()
    assert a.pop("warnings")[:len(b["warnings"])] == b.pop("warnings")
    assert json.dumps(a, sort_keys=True, default=json_default) == json.dumps(
        b, sort_keys=True, default=json_default)
    T = result.loop.record["T_world_camera"]
    assert written.record.frames == len(result.loop.record["t"]) == len(T)
    assert written.record.executed_path_length_m == pytest.approx(
        np.sum(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)))


def test_no_plan_contradicting_strategy_without_out_writes_nothing(tmp_path, monkeypatch,
                                                                    capsys):
    """The same conflict with the default --out: exit 2, no traceback, no out/ folder."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(SCENES / "quick.toml"), "--no-plan", "--strategy", "straight"]) == 2
    err = capsys.readouterr().err
    assert "contradicts" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
