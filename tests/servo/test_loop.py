"""The closed loop on rendered images: convergence, constraints on every frame, faults."""

import numpy as np
import pytest
from conftest import SCENES, accel_ratio, without_execution_check

from vs_mujoco.geometry.frames import pose_error
from vs_mujoco.perception.extraction import STATUSES
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.records import Status
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import resolve_views


def _run(sim, scene, no_plan=False, seed=0):
    """The pipeline as every caller runs it (pipeline.run_pipeline), on a shared simulation."""
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    result = run_pipeline(scene, strategy="ibvs" if no_plan else "planned", seed=seed,
                          kin=kin, views=views, sim=sim)
    assert result.loop is not None, result.record.message
    if not no_plan:
        assert result.plan.feasible
        if scene.controller.tracking == "segments":
            # the loop tracks the plan's own features (nothing re-projected)
            np.testing.assert_array_equal(result.reference.features[:-1],
                                          result.plan.features[:-1])
        else:  # the time-parametrised path: it starts on the plan and ends at the desired view
            ref = result.reference
            assert ref.t is not None and ref.rates.shape == ref.features.shape
            np.testing.assert_allclose(ref.features[0], result.plan.features[0], atol=1e-12)
    return result.loop, views, result.reference


@pytest.fixture(scope="module")
def quick():
    scene = load_scene(SCENES / "quick.toml")
    with Simulation(scene) as sim:
        yield _run(sim, scene), scene


def test_short_closed_loop_converges_on_rendered_images(quick):
    (res, views, ref), scene = quick
    assert res.status == Status.CONVERGED, res.message
    r = res.record
    # the convergence test: mean of the last frames' errors below 1 px in every feature
    k = scene.controller.converge_frames
    err = r["features_measured_px"][-k:] - r["features_desired_px"][-k:]
    assert np.abs(err[:, [0, 1, 3, 4, 6, 7]].mean(axis=0)).max() < 1.0
    dt, dr = pose_error(r["T_world_camera"][-1], views.T_world_desired)
    assert dt < 5e-3 and np.rad2deg(dr) < 1.0, (dt, np.rad2deg(dr))
    assert r["segment"][-1] == ref.num_seg
    # the record ends with the command that was sent last: zero
    assert np.all(r["qdot_cmd"][-1] == 0) and r["braking"][-1]
    assert accel_ratio(r) <= 1.0 + 1e-9


def test_record_is_complete_and_consistent(quick):
    (res, views, ref), scene = quick
    r = res.record
    n = res.frames
    assert r["q"].shape == (n, 7) and r["T_world_camera"].shape == (n, 4, 4)
    assert r["target_status"].shape == (n, len(scene.targets))
    assert np.all(np.isfinite(r["qdot_cmd"]))
    assert np.all(np.diff(r["t"]) > 0)
    # the true features are those of the logged true pose: measured ones agree within noise
    d = np.abs(r["features_measured_px"][:, :2] - r["features_true_px"][:, :2])
    assert np.nanmax(d) < 3.0
    assert np.all(r["target_status"] == STATUSES.index("ok"))


@pytest.mark.parametrize("name", ["two_circles", "three_spheres"])
def test_paper_scene_planned_keeps_every_constraint(name, circles_sim, spheres_sim):
    sim, scene = circles_sim if name == "two_circles" else spheres_sim
    res, views, ref = _run(sim, scene)
    r = res.record
    assert res.status == Status.CONVERGED, res.message
    assert np.all(r["target_status"] == STATUSES.index("ok"))
    assert np.nanmin(r["fov_margin_px"]) > 0  # measured on every rendered frame
    assert r["joint_limit_margin"].min() > 0
    if name == "three_spheres":
        assert np.nanmin(r["occlusion_gap_px"]) > 0
    # the joint velocity and acceleration limits on every frame, braking included
    assert np.all(np.abs(r["qdot_cmd"]) <= Kinematics(scene.camera.T_hand_camera).v_max
                  * (1 + 1e-9))
    assert accel_ratio(r) <= 1.0 + 1e-9


def test_classical_ibvs_on_spheres_loses_a_target_and_stops_the_arm(spheres_sim):
    sim, scene = spheres_sim
    res, views, ref = _run(sim, scene, no_plan=True)
    assert res.status == Status.TARGET_LOST
    assert "occluded" in res.message and f"frame {res.frame}" in res.message
    r = res.record
    assert np.any(r["target_status"][res.frame] == STATUSES.index("occluded"))
    assert np.all(r["qdot_cmd"][-1] == 0)
    # the stop brakes within the acceleration limits (no jump to zero), measured with the
    # real frame spacing, on every frame
    assert r["braking"][res.frame:].all() and not r["braking"][:res.frame].any()
    assert len(r["t"]) > res.frame + 1  # braking took frames
    assert accel_ratio(r) <= 1.0 + 1e-9
    assert set(np.round(np.diff(r["t"]), 6)) <= {0.032, 0.034}  # 16 or 17 physics steps
    sim.step(np.zeros(7), 0.3)
    assert np.abs(sim.qdot).max() < 1e-2  # the arm has stopped


def test_classical_ibvs_on_circles_is_reported_with_margins(circles_sim):
    """The paper's unplanned straight camera path leaves the image; IBVS does not follow a
    straight camera path, so the outcome is whatever the record says -- checked to be
    reported consistently either way."""
    sim, scene = circles_sim
    res, views, ref = _run(sim, scene, no_plan=True)
    r = res.record
    if res.status == Status.CONVERGED:
        assert np.nanmin(r["fov_margin_px"]) > 0
    else:
        assert res.status == Status.TARGET_LOST
        assert np.any(r["target_status"][res.frame] != STATUSES.index("ok"))


def test_time_limit_ends_the_run_with_timeout(spheres_sim):
    import dataclasses

    sim, scene = spheres_sim
    # the execution check settles the dry run within the time limit: 0.3 s is shorter than
    # the path, so it is off here (this is the loop's timeout, not the plan's)
    short = without_execution_check(dataclasses.replace(
        scene, controller=dataclasses.replace(scene.controller, time_limit=0.3)))
    res, views, ref = _run(sim, short)
    assert res.status == "timeout" and "time limit" in res.message
    assert res.record["t"][res.frame] < 0.3 + 1e-9
    assert np.all(np.isfinite(res.record["qdot_cmd"]))
    # the last recorded command is what was sent: zero, after braking
    assert np.all(res.record["qdot_cmd"][-1] == 0)
    assert accel_ratio(res.record) <= 1.0 + 1e-9


def _faulty_run(sim, scene, monkeypatch, owner, name, replacement):
    monkeypatch.setattr(owner, name, replacement)
    return _run(sim, scene)[0]


def test_nan_in_the_interaction_matrix_ends_the_run_as_diverged(quick_sim, monkeypatch):
    """Item 9: a NaN in L at frame 5 ends the run at once as diverged with the cause; the
    record up to that frame is kept, and nothing non-finite was sent."""
    import vs_mujoco.servo.decision as decision

    sim, scene = quick_sim
    real = decision.interaction_matrix
    calls = {"n": 0}

    def nan_after_5(*a, **kw):
        calls["n"] += 1
        L = real(*a, **kw)
        return L * np.nan if calls["n"] > 5 else L

    res = _faulty_run(sim, scene, monkeypatch, decision, "interaction_matrix", nan_after_5)
    assert res.status == "diverged" and "interaction matrix" in res.message, res.message
    assert res.frame == 5 and f"frame {res.frame}" in res.message
    r = res.record
    assert np.all(np.isfinite(r["qdot_cmd"])) and np.all(r["qdot_cmd"][-1] == 0)
    assert accel_ratio(r) <= 1.0 + 1e-9


def test_non_finite_joint_command_ends_the_run_as_diverged(quick_sim, monkeypatch):
    """A non-finite command is not zeroed (which would idle the arm until the timeout): the
    run ends at once as diverged."""
    sim, scene = quick_sim
    # (the planner's execution check runs the same joint command: it would refuse the plan)
    scene = without_execution_check(scene)
    from vs_mujoco.servo.control import JointCommand

    res = _faulty_run(sim, scene, monkeypatch, JointCommand, "parts",
                      lambda self, J, twist, q, locked=None: (np.full(7, np.nan),
                                                              np.zeros(7)))
    assert res.status == "diverged" and "non-finite" in res.message, res.message
    assert res.frame == 0
    assert np.all(res.record["qdot_cmd"] == 0)


def test_exception_inside_a_frame_ends_the_run_with_error_and_the_record(quick_sim,
                                                                        monkeypatch):
    """An unexpected exception at frame 3 ends the run with status error and its message;
    the frames so far are kept and the arm is braked to rest."""
    import vs_mujoco.servo.loop as loop

    sim, scene = quick_sim
    monkeypatch.setattr(loop, "control_frame", _raise_at(loop.control_frame, 3))
    res = _run(sim, scene)[0]
    assert res.status == "error" and "ZeroDivisionError: injected" in res.message
    assert res.frame == 3 and len(res.record["t"]) > 3
    assert np.all(res.record["qdot_cmd"][-1] == 0)


def _raise_at(fn, frame):
    """``fn`` (the loop's phase ``fn(ctx, state, ...)``), raising at ``frame``."""
    def wrapped(ctx, st, *a, **kw):
        if st.frame == frame:
            raise ZeroDivisionError("injected")
        return fn(ctx, st, *a, **kw)

    return wrapped


def test_windowed_extraction_matches_the_whole_image_on_every_frame():
    """The loop searches each frame in a window predicted from the previous one, rendered by
    the exact route; without feature noise, the measured features of every frame equal a
    whole-image extraction of the same frame re-rendered from the recorded joints."""
    import dataclasses

    from vs_mujoco.perception.extraction import detect_targets, measured_features
    from vs_mujoco.scene.settings import default_layout

    scene = load_scene(SCENES / "quick.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(
        scene.camera, feature_noise_px=0.0, render_window="exact"))  # every pixel the same
    with Simulation(scene) as sim:
        (res, _, _) = _run(sim, scene)
        assert res.status == Status.CONVERGED, res.message
        layout = default_layout(scene.targets)
        intr = scene.camera.intrinsics_estimate
        r = res.record
        for q, s_px in zip(r["q"], r["features_measured_px"], strict=True):
            sim.set_q(q)
            s = measured_features(detect_targets(sim.render_camera(), scene.targets), layout,
                                  intr)
            np.testing.assert_allclose(layout.to_pixels(s, intr), s_px, rtol=0, atol=1e-9)
    assert len(r["q"]) > 20


@pytest.mark.parametrize("strategy, tracking, exact", [
    ("planned", "trajectory", True), ("straight", "trajectory", True),
    ("ibvs", "trajectory", False), ("planned", "segments", False)])
def test_the_exact_null_space_projector_is_used_in_trajectory_tracking_only(
        quick_sim, monkeypatch, strategy, tracking, exact):
    """The loop's joint command takes the exact null-space projector when it tracks a timed
    trajectory (the planned and straight strategies), the damped inverse's in classical IBVS
    and the paper's segments mode (control.JointCommand.exact_null_space): every command of
    the run comes from a joint command built so (a spy on its construction)."""
    import dataclasses

    from vs_mujoco.servo import loop_state

    sim, scene = quick_sim
    scene = without_execution_check(dataclasses.replace(scene, controller=dataclasses.replace(
        scene.controller, tracking=tracking, time_limit=0.5)))  # no time to settle: no check
    built = []
    original = loop_state.JointCommand

    def spy(*a, **k):
        cmd = original(*a, **k)
        built.append(cmd.exact_null_space)
        return cmd

    monkeypatch.setattr(loop_state, "JointCommand", spy)
    res = run_pipeline(scene, strategy=strategy, sim=sim)
    assert res.loop is not None, res.record.message
    assert built == [exact]
