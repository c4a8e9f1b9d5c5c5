"""The typed run record: result.json round trip."""

import json

import numpy as np

from vs_mujoco.servo.records import (
    EstimateSummary,
    Margins,
    PlanSummary,
    PoseError,
    RunRecord,
    Status,
    Tracking,
)


def _record(**kw):
    return RunRecord("s", "s.toml", "abc", "0.1.0", 3, "ibvs", Status.TARGET_LOST, "lost",
                     frames=10, final_pose_error=PoseError(0.01, 0.02),
                     min_margins=Margins(fov_px=-1.5), last_command_rad_s=(0.0,) * 7, **kw)


def test_result_json_round_trip_keeps_every_field():
    rec = _record(tracking=Tracking(time_to_converge_s=None))
    d = json.loads(json.dumps(rec.to_dict()))
    assert d["no_plan"] is True and d["strategy"] == "ibvs" and d["status"] == "target_lost"
    back = RunRecord.from_dict(d)
    assert back == rec
    assert back.to_dict() == d


def test_a_record_written_before_the_strategies_reads_as_its_strategy():
    d = _record().to_dict()
    del d["strategy"]
    assert RunRecord.from_dict(d).strategy == "ibvs"
    d["no_plan"] = False
    assert RunRecord.from_dict(d).strategy == "planned"


def test_tracking_writes_only_the_fields_that_apply():
    """The JSON keys as result.json has them: time_to_converge_s always, the rest where a
    frame ran and a path was tracked."""
    assert Tracking().to_dict() == {"time_to_converge_s": None}
    t = Tracking(2.5, 0.30, 0.29, 15)
    assert t.to_dict() == {"time_to_converge_s": 2.5, "executed_path_length_m": 0.30,
                           "smoothed_path_length_m": 0.29, "smoothing_frames": 15}
    assert Tracking.from_dict(t.to_dict()) == t
    rec = _record(tracking=t)
    assert RunRecord.from_dict(json.loads(json.dumps(rec.to_dict()))).tracking == t


def test_the_plan_summary_keeps_the_result_json_keys():
    p = PlanSummary(np.zeros((1, 4)), np.ones((2, 3)), 0.12, True, 0.35, 20, 1.5,
                    ("a.fov",), ("note",), (0.1,) * 7, False)
    d = json.loads(json.dumps(_record(plan=p).to_dict(), default=lambda a: a.tolist()))["plan"]
    assert list(d) == ["b", "d", "g_star", "feasible", "path_length_m", "num_seg",
                       "planning_time_s", "binding", "notes", "arm_end", "arm_continuation"]
    assert d["d"] == [[1.0] * 3] * 2 and d["binding"] == ["a.fov"] and d["arm_end"] == [0.1] * 7
    back = PlanSummary.from_dict(d)
    assert back.b.shape == (1, 4) and back.arm_end == (0.1,) * 7 and back.notes == ("note",)


def test_the_estimate_summary_keeps_the_result_json_keys_and_reads_back():
    from vs_mujoco.geometry.frames import transform_from_rotvec

    T = transform_from_rotvec(np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.0, -0.1]))
    Tt = transform_from_rotvec(np.array([0.1, -0.2, 0.31]), np.array([0.05, 0.01, -0.1]))
    e = EstimateSummary(T, Tt, 12, True, "threshold", 0.3, 0.5, 7, "estimate", True, "",
                        0.01, 0.002, ((T, 0.3), (Tt, 0.4)))
    d = json.loads(json.dumps(e.to_dict(), default=lambda a: a.tolist()))
    assert list(d) == ["estimated", "true", "difference", "iterations", "converged", "stop",
                       "final_residual_px", "noise_px", "seed", "intrinsics", "ambiguous",
                       "choice", "uncertainty", "candidates"]
    # the difference, by hand: 1 cm along y, 0.01 rad about the rotation vectors' difference
    assert abs(d["difference"]["translation_error_m"] - 0.01) < 1e-12
    assert d["uncertainty"]["sigma_t_cm"] == 1.0 and d["candidates"][1]["residual_px"] == 0.4
    back = EstimateSummary.from_dict(d)
    np.testing.assert_allclose(back.T_estimated, T, atol=1e-12)
    np.testing.assert_allclose(back.candidates[1][0], Tt, atol=1e-12)
    assert back.to_dict().keys() == e.to_dict().keys() and back.sigma_r_rad == 0.002
