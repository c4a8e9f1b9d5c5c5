"""Comparisons of strategies (studies/compare.py): the runs' labels and their refusals, the
table's text, and one compare run's rows against what each run's own result.json says (the
comparison copies, it does not recompute); a figure that fails is a warning, not the end."""

import json

import pytest
from conftest import SCENES

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.outputs.outdir import read_marker
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies import compare
from vs_mujoco.studies.compare import COLUMNS, compare_runs, format_table


def test_runs_are_labelled_by_their_folders():
    """The three by default; classical IBVS labelled ``baseline``; a user's strategy by its
    own name (examples/my_strategy.py: FeatureLine is ``feature_line``); two runs of one
    label, and an unknown strategy, refused."""
    assert compare.runs_for(None) == (("planned", "planned"), ("baseline", "ibvs"),
                                      ("straight", "straight"))
    assert compare.runs_for(["ibvs", "planned"]) == (("baseline", "ibvs"),
                                                     ("planned", "planned"))
    with pytest.raises(InvalidArgumentError, match="share a name"):
        compare.runs_for(["ibvs", "ibvs"])
    with pytest.raises(InvalidArgumentError):
        compare.runs_for(["no_such_strategy"])
    assert compare.strategy_name("ibvs") == "classical IBVS"
    assert compare.strategy_name("mine") == "mine"


def test_the_table_text():
    """One line of column names, one per row with floats to 3 significant digits and None
    as '-', each column as wide as its widest cell; then each row's message."""
    rows = [{"run": "planned", "status": "converged", "final_error_px": 0.123456,
             "min_fov_px": 12.0, "min_occlusion_gap_px": None, "time_to_converge_s": 4.5678,
             "path_length_m": 0.31415, "smoothed_path_length_m": 0.3, "max_deviation_m": 0.01,
             "message": ""},
            {"run": "baseline", "status": "target_lost", "final_error_px": None,
             "min_fov_px": -3.25, "min_occlusion_gap_px": 1.0, "time_to_converge_s": None,
             "path_length_m": 0.2, "smoothed_path_length_m": 0.19, "max_deviation_m": None,
             "message": "sphere1 cut at frame 12"}]
    lines = format_table(rows).splitlines()
    assert lines[0].split() == list(COLUMNS)
    assert lines[1].split() == ["planned", "converged", "0.123", "12", "-", "4.57", "0.314",
                                "0.3", "0.01"]
    assert lines[2].split() == ["baseline", "target_lost", "-", "-3.25", "1", "-", "0.2",
                                "0.19", "-"]
    assert lines[3] == "baseline: sphere1 cut at frame 12" and len(lines) == 4
    # columns line up: each cell starts where its header does
    starts = [lines[0].index(c) for c in COLUMNS]
    assert lines[1][starts[2]:].startswith("0.123") and lines[2][starts[5]:].startswith("-")


def test_a_compare_run_copies_each_runs_record(tmp_path, monkeypatch):
    """Classical IBVS alone on the quick scene, seed 5, no video, paths_3d.png made to fail:
    the row is the run's result.json (status, final error, margins, tracking), the folder
    is marked, compare.json holds the rows, the seed and the figure's failure as a
    warning."""
    def broken(*a, **k):
        raise ValueError("no display\nsecond line")

    monkeypatch.setattr(compare, "paths_3d", broken)
    scene = load_scene(SCENES / "quick.toml")
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    rows = compare_runs(scene, kin, views, tmp_path, seed=5, video=False, progress=False,
                        runs=(("baseline", "ibvs"),))
    (row,) = rows
    r = json.loads((tmp_path / "baseline" / "result.json").read_text())
    assert r["seed"] == 5 and r["no_plan"] is True
    assert row["run"] == "baseline" and row["strategy"] == "ibvs"
    assert row["status"] == r["status"] == "converged" and row["message"] == r["message"]
    assert row["final_error_px"] == r["final_error_px"]
    assert row["min_fov_px"] == r["min_margins"]["fov_px"]
    assert row["min_occlusion_gap_px"] == r["min_margins"]["occlusion_gap_px"]
    assert row["path_length_m"] == r["executed_path_length_m"]
    assert row["time_to_converge_s"] == r["tracking"]["time_to_converge_s"]
    assert row["smoothed_path_length_m"] == r["tracking"]["smoothed_path_length_m"]
    assert row["max_deviation_m"] == r["tracking"]["max_deviation_m"]
    assert read_marker(tmp_path / "baseline")["command"] == "run"
    c = json.loads((tmp_path / "compare.json").read_text())
    assert c["seed"] == 5 and c["scene"] == "quick" and c["rows"] == json.loads(
        json.dumps(rows))
    assert c["warnings"] == ["paths_3d.png: ValueError: no display"]
    assert (tmp_path / "compare.png").is_file() and not (tmp_path / "paths_3d.png").exists()
