"""`vs-mujoco run|compare|estimate|plan`: outputs, their schema and agreement, exit status."""

import json

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.cli.main import main
from vs_mujoco.outputs.video import STRIP_HEIGHT, VIDEO_HEIGHT

RESULT_KEYS = {"scene", "status", "message", "final_error_px", "final_pose_error", "estimate",
               "plan", "min_margins", "frames", "simulated_time_s", "wall_time_s",
               "loop_rate_hz", "version", "scene_sha256"}
NPZ_KEYS = {"t", "q", "qdot_cmd", "T_world_camera", "features_measured_px", "features_true_px",
            "features_desired_px", "segment", "target_status", "feature_names",
            "target_names", "status_codes"}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "quick"
    code = main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet"])
    return code, out


def test_run_writes_every_output(quick_run):
    code, out = quick_run
    assert code == 0
    for f in ("result.json", "trajectory.npz", "plan.json", "estimate.json", "video.mp4"):
        assert (out / f).is_file(), f
    figs = {p.name for p in (out / "figures").iterdir()}
    assert {"vvs_pose.png", "vvs_path_3d.png", "vvs_image.png", "plan_path_3d.png",
            "plan_image.png", "plan_pose.png", "servo_pose.png", "servo_image.png"} <= figs


def test_result_and_trajectory_follow_the_schema_and_agree(quick_run):
    """Read back with numpy and json only; the last frame of trajectory.npz is result.json's."""
    code, out = quick_run
    r = json.loads((out / "result.json").read_text())
    assert set(r) >= RESULT_KEYS
    assert r["status"] == "converged"
    # the renderer that drew the run and the route its windows took (quick.toml: the default)
    assert set(r["renderer"]) == {"vendor", "renderer", "version", "window_route"}
    assert r["renderer"]["window_route"] == "exact"
    with np.load(out / "trajectory.npz") as z:
        assert set(z.files) >= NPZ_KEYS
        n = len(z["t"])
        F = len(z["feature_names"])
        assert n == r["frames"]
        assert z["q"].shape == (n, 7) and z["T_world_camera"].shape == (n, 4, 4)
        assert z["features_measured_px"].shape == (n, F)
        assert z["target_status"].shape == (n, len(z["target_names"]))
        assert z["t"][-1] == pytest.approx(r["simulated_time_s"])
        k = r["final_error_frame"]
        assert z["error_px"][k] == pytest.approx(r["final_error_px"])
        assert np.all(np.isnan(z["error_px"][k + 1:]))
        assert r["last_command_rad_s"] == [0.0] * 7 and r["braking_frames"] >= 1
        assert np.nanmin(z["fov_margin_px"]) == pytest.approx(r["min_margins"]["fov_px"])
        assert list(z["status_codes"]).index("ok") == 0
    p = json.loads((out / "plan.json").read_text())
    assert p["num_seg"] == r["plan"]["num_seg"] == len(p["segments"]) - 1
    assert np.allclose(p["segments"][0]["T_initial_camera"], np.eye(4))


def test_video_decodes(quick_run):
    import imageio.v3 as iio

    code, out = quick_run
    r = json.loads((out / "result.json").read_text())
    frames = iio.imread(out / "video.mp4")
    assert frames.shape[0] == r["frames"]
    assert frames.shape[1] == VIDEO_HEIGHT + STRIP_HEIGHT
    assert frames.shape[2] % 8 == 0 and frames.shape[3] == 3


def test_infeasible_scene_exits_1_with_a_report(tmp_path):
    out = tmp_path / "inf"
    assert main(["run", str(SCENES / "infeasible.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 1
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "infeasible_plan" and "obstacle0" in r["message"]
    assert (out / "plan.json").is_file() and not (out / "trajectory.npz").exists()


def test_exception_in_a_stage_leaves_a_status_and_exit_1(tmp_path, monkeypatch):
    """Every exception inside a run ends in result.json with a status and a message."""
    import vs_mujoco.pipeline.strategies as strategies

    def broken(*a, **kw):
        raise ZeroDivisionError("injected in planning")

    monkeypatch.setattr(strategies, "plan_scene", broken)
    out = tmp_path / "o"
    assert main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 1
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "error" and r["stage"] == "planning"
    assert "ZeroDivisionError" in r["message"] and "injected" in r["message"]
    assert (out / "estimate.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["o"]


def test_run_failing_part_way_keeps_its_record(tmp_path):
    """Classical IBVS on the three spheres loses a target: exit 1, record and video kept;
    item 13: the final error is that of a stated frame."""
    out = tmp_path / "base"
    assert main(["run", str(SCENES / "three_spheres.toml"), "--no-plan", "--out", str(out),
                 "--quiet"]) == 1
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "target_lost"
    with np.load(out / "trajectory.npz") as z:
        k = r["final_error_frame"]
        assert k is not None and k < r["end_frame"]  # lost at end_frame: measured before
        assert z["error_px"][k] == pytest.approx(r["final_error_px"])
        assert np.all(np.isnan(z["error_px"][k + 1:]))
    with np.load(out / "trajectory.npz") as z:
        assert len(z["t"]) == r["frames"] > 0
    assert (out / "video.mp4").stat().st_size > 0


def test_broken_scene_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENES / "quick.toml").read_text().replace("gain = 3.0", "gain = -1"))
    out = tmp_path / "o"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert "controller.gain" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_run_into_scene_folder_keeps_other_outputs(tmp_path):
    """Another command's output folder inside the run's folder is kept as it was."""
    out = tmp_path / "scene"
    assert main(["model", str(SCENES / "infeasible.toml"), "--out", str(out / "model")]) == 0
    xml = (out / "model" / "scene.xml").read_text()
    assert main(["run", str(SCENES / "infeasible.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 1
    assert (out / "model" / "scene.xml").read_text() == xml
    assert (out / "result.json").is_file()


def test_estimate_and_plan_commands(tmp_path, capsys):
    assert main(["estimate", str(SCENES / "quick.toml"), "--out", str(tmp_path / "e")]) == 0
    e = json.loads((tmp_path / "e" / "estimate.json").read_text())
    assert e["converged"] and e["difference"]["translation_error_m"] < 0.01
    assert main(["plan", str(SCENES / "obstacle.toml"), "--out", str(tmp_path / "p")]) == 0
    p = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert p["feasible"] and not p["straight"]["feasible"]
    assert "obstacle0" in [c["name"] for c in p["straight"]["binding"]]
    assert "INFEASIBLE" in capsys.readouterr().out  # the straight path is reported so


def test_compare_writes_table_and_figure(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["compare", str(SCENES / "quick.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 0
    c = json.loads((out / "compare.json").read_text())
    assert [r["run"] for r in c["rows"]] == ["planned", "baseline", "straight"]
    assert [r["strategy"] for r in c["rows"]] == ["planned", "ibvs", "straight"]
    assert (out / "compare.png").is_file()
    assert (out / "planned" / "result.json").is_file()
    assert "min_fov_px" in capsys.readouterr().out
