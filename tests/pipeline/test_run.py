"""The whole run in memory (pipeline/run.py): the loop's summary and the tracking metrics
against values worked out by hand for a camera moved along a straight line, the record a
run starts from, and the status every way a run can end gets."""

import dataclasses

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.exceptions import EstimationError, InvalidArgumentError
from vs_mujoco.geometry.frames import transform_from_rotvec
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Obstacle, Sphere
from vs_mujoco.pipeline import run as run_module
from vs_mujoco.pipeline.run import initial_record, loop_summary, run_pipeline
from vs_mujoco.pipeline.strategies import Prepared
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.loop import LoopResult
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.signals import Interrupted
from vs_mujoco.sim.views import Views

N = 31  # frames, 1 cm apart along x


def _loop(status=Status.CONVERGED, yaw=0.01):
    """A loop record of N frames: the camera at (k cm, 2 mm, 0), yawed by ``yaw`` rad about
    its optical axis, every 1/30 s; NaN margins where nothing was measured."""
    T = np.array([transform_from_rotvec(np.array([0, 0, yaw]), np.array([0.01 * k, 0.002, 0]))
                  for k in range(N)])
    err = np.linspace(5.0, 0.4, N)
    err[-2:] = np.nan
    fov = np.full(N, 20.0)
    fov[3], fov[4] = 7.5, np.nan
    rec = {"t": np.arange(N) / 30.0, "T_world_camera": T, "error_px": err,
           "fov_margin_px": fov, "occlusion_gap_px": np.full(N, np.nan),
           "joint_limit_margin": np.linspace(0.5, 0.2, N), "jacobian_smin": np.full(N, 0.1),
           "braking": np.arange(N) >= N - 3, "qdot_cmd": np.tile(np.arange(7.0), (N, 1))}
    return LoopResult(status, "", N - 4, rec, wall_time_s=2.0, stage_time_s={"render": 0.62})


@pytest.fixture(scope="module")
def scene():
    """quick.toml with one sphere 1 m ahead (radius 0.05) and one obstacle 1 m beside the
    path's start."""
    s = load_scene(SCENES / "quick.toml")
    return dataclasses.replace(
        s, targets=(Sphere("s", np.array([0.1, 0.0, 1.0]), 0.05, (1.0, 0.0, 0.0)),),
        obstacles=(Obstacle(np.array([0.0, 1.0, 0.0]), 0.1, 0.02),))


VIEWS = Views(np.zeros(7), np.zeros(7), np.eye(4),
              transform_from_rotvec(np.zeros(3), np.array([0.31, 0.0, 0.0])))


def test_the_loop_summary(scene):
    """Frames, times and the path length 0.30 m; the last finite error (frame N - 3) and
    its frame; the final pose error to the desired view (1 cm and the 0.01 rad yaw); the
    margins' minima over finite frames; the sphere's smallest depth (1 m less its radius,
    from every frame: the camera never moves in z); the obstacle's distance from the camera
    line (0.998 m, at the start); the braking frames and the last command."""
    s = loop_summary(scene, VIEWS, _loop())
    assert (s["frames"], s["simulated_time_s"]) == (N, pytest.approx(30 / 30.0))
    assert s["executed_path_length_m"] == pytest.approx(0.30)
    assert s["loop_rate_hz"] == pytest.approx(N / 2.0)
    assert s["stage_ms_per_frame"] == {"render": pytest.approx(1000 * 0.62 / N)}
    assert s["final_error_frame"] == N - 3
    assert s["final_error_px"] == pytest.approx(np.linspace(5.0, 0.4, N)[N - 3])
    pe = s["final_pose_error"]
    assert pe.translation_m == pytest.approx(np.hypot(0.01, 0.002))
    assert pe.rotation_rad == pytest.approx(0.01)
    m = s["min_margins"]
    assert (m.fov_px, m.occlusion_gap_px) == (7.5, None)
    assert m.target_depth_m == pytest.approx(0.95)
    assert m.obstacle_distance_m == pytest.approx(0.998)
    assert m.joint_limit_rad == pytest.approx(0.2) and m.jacobian_smin == pytest.approx(0.1)
    assert s["converged"] and s["end_frame"] == N - 4 and s["braking_frames"] == 3
    assert s["last_command_rad_s"] == tuple(float(x) for x in range(7))
    assert not loop_summary(scene, VIEWS, _loop(Status.TIMEOUT))["converged"]


def test_the_tracking_metrics():
    """Against the straight path from F0 to x = 0.30 m (T_world_initial = I): every frame
    2 mm off it (the nearest of 2001 samples: between 2 mm and sqrt(2^2 + (h/2)^2) mm, h the
    longest chord between the samples), yawed by 0.01 rad from it; the path's end 1 cm from
    the true desired view; its length 0.30 m. The 15-frame moving average with its ends
    held shortens the 0.30 m line by 2 x 28/15 cm (the first average: seven copies of the
    start and frames 0-7)."""
    path = PolynomialPath(transform_from_rotvec(np.zeros(3), np.array([0.30, 0, 0])))
    loop = _loop()
    tr = run_module.tracking_metrics(VIEWS, loop, path)
    assert tr.time_to_converge_s == pytest.approx((N - 4) / 30.0)
    assert tr.executed_path_length_m == pytest.approx(0.30)
    assert tr.smoothed_path_length_m == pytest.approx(0.30 - 2 * 0.28 / 15)
    assert tr.smoothing_frames == 15
    P = path.poses(np.linspace(0, 1, 2001))[:, :3, 3]
    h = np.max(np.linalg.norm(np.diff(P, axis=0), axis=1))
    assert h < 0.3 / 1000
    assert 0.002 <= tr.max_deviation_m <= np.hypot(0.002, h / 2) + 1e-12
    assert 0.002 <= tr.rms_deviation_m <= tr.max_deviation_m
    assert tr.max_deviation_rad == pytest.approx(0.01)
    assert tr.estimate_end_error_m == pytest.approx(0.01)
    assert tr.path_length_m == pytest.approx(0.30, rel=1e-6)
    bare = run_module.tracking_metrics(VIEWS, _loop(Status.TIMEOUT), None)
    assert bare.time_to_converge_s is None and bare.max_deviation_m is None
    assert bare.executed_path_length_m == pytest.approx(0.30)


def test_the_record_a_run_starts_from():
    """Status error until the run ends; the scene's seed by default; its name, file and
    hash; a negative or non-integer seed and an unknown strategy refused."""
    s = load_scene(SCENES / "quick.toml")
    r = initial_record(s, "ibvs")
    assert (r.status, r.seed, r.strategy, r.scene) == (Status.ERROR, s.camera.seed, "ibvs",
                                                       "quick")
    assert r.scene_file == str(s.path) and r.scene_sha256 == s.sha256 and len(s.sha256) == 64
    assert initial_record(s, seed=7).seed == 7
    for bad in (-1, 1.5, "3"):
        with pytest.raises(InvalidArgumentError, match="seed must be an integer >= 0"):
            initial_record(s, seed=bad)
    with pytest.raises(InvalidArgumentError):
        initial_record(s, "no_such_strategy")


class _Strategy:
    """A strategy whose ``prepare`` does what it is told."""

    name, stage = "probe", "probing"

    def __init__(self, act):
        self.act = act

    def prepare(self, task):
        return self.act(task)


def _raise(e):
    def act(task):
        raise e
    return act


def test_every_way_a_run_ends_has_a_status(quick_sim, monkeypatch):
    """A strategy that gives no reference: its status and message, the estimate kept; one
    that raises: ``error`` naming the exception and the stage; a signal: ``interrupted``
    naming the stage; an estimate that fails: ``estimation_failed`` with its message and
    no estimate."""
    sim, scene = quick_sim
    r = run_pipeline(scene, strategy=_Strategy(lambda t: Prepared(
        None, status=Status.INFEASIBLE_PLAN, message="no path")), sim=sim)
    assert (r.status, r.record.message, r.record.stage) == (Status.INFEASIBLE_PLAN, "no path",
                                                            "probing")
    assert r.estimate is not None and r.record.estimate is not None and r.loop is None
    assert r.record.frames is None and r.record.wall_time_s > 0
    r = run_pipeline(scene, strategy=_Strategy(_raise(RuntimeError("boom"))), sim=sim)
    assert r.status == Status.ERROR
    assert r.record.message == "RuntimeError during probing: boom"
    r = run_pipeline(scene, strategy=_Strategy(_raise(Interrupted(15))), sim=sim)
    assert r.status == Status.INTERRUPTED
    assert r.record.message == "interrupted by SIGTERM during probing"

    def fail(*a, **k):
        raise EstimationError("VVS diverged from every start")

    monkeypatch.setattr(run_module, "estimate_scene", fail)
    r = run_pipeline(scene, strategy="ibvs", sim=sim)
    assert (r.status, r.record.message) == (Status.ESTIMATION_FAILED,
                                            "VVS diverged from every start")
    assert r.estimate is None and r.record.stage == "estimation"
