"""The typed run record: result.json round trip."""

import json

from vs_mujoco.servo.records import Margins, PoseError, RunRecord, Status


def _record(**kw):
    return RunRecord("s", "s.toml", "abc", "0.1.0", 3, "ibvs", Status.TARGET_LOST, "lost",
                     frames=10, final_pose_error=PoseError(0.01, 0.02),
                     min_margins=Margins(fov_px=-1.5), last_command_rad_s=(0.0,) * 7, **kw)


def test_result_json_round_trip_keeps_every_field():
    rec = _record(tracking={"time_to_converge_s": None})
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
