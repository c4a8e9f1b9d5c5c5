"""Strategies as the public extension point: the registry, import paths on the command line,
and a user's strategy run like the built-in ones (the worked example in examples/)."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.cli.main import main
from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.pipeline.strategies import (
    BUILTIN,
    Ibvs,
    Prepared,
    get_strategy,
    register_strategy,
    registered,
    resolve_strategy,
)
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.servo.records import Status

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture
def examples_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


def test_the_builtin_names_resolve_to_the_four_strategies():
    assert registered()[:4] == ("planned", "ibvs", "straight", "pbvs")
    for name in ("planned", "ibvs", "straight", "pbvs"):
        assert resolve_strategy(name).name == name
    assert resolve_strategy("straight").stage == "planning"
    assert resolve_strategy("ibvs").stage == ""
    assert resolve_strategy("pbvs").stage == ""


@pytest.mark.parametrize("spec, words", [
    ("nope", "unknown strategy 'nope'"),
    ("no_such_module_xyz:Name", "does not import"),
    ("json:NoSuchThing", "has no attribute 'NoSuchThing'"),
    ("json:dumps", "must be made with no argument"),
    ("json:JSONDecodeError", "must be made with no argument"),
    ("os:sep", "is not a strategy"),
])
def test_a_bad_strategy_is_refused_with_what_is_wrong(spec, words):
    with pytest.raises(InvalidArgumentError, match=words):
        resolve_strategy(spec)


def test_a_user_strategy_loads_by_its_import_path(examples_on_path):
    s = resolve_strategy("my_strategy:FeatureLine")
    assert s.name == "feature_line" and s.stage == ""
    assert get_strategy(s) is s


def test_register_refuses_a_builtin_name_and_keeps_a_new_one():
    with pytest.raises(InvalidArgumentError, match="built-in"):
        register_strategy(Ibvs(name="planned"))
    mine = register_strategy(Ibvs(name="my_registered_ibvs"))
    assert resolve_strategy("my_registered_ibvs") is mine


def test_prepared_needs_a_reference_or_a_status():
    with pytest.raises(InvalidArgumentError):
        Prepared(None)
    p = Prepared(None, status=Status.INFEASIBLE_PLAN, message="no")
    assert p.status == Status.INFEASIBLE_PLAN


def test_a_strategy_object_runs_as_its_builtin_twin():
    """The same strategy under another name: the run is the built-in one's, frame for frame
    (the pipeline passes the user's object through unchanged); only the name differs."""
    scene = load_scene(SCENES / "quick.toml")
    a = run_pipeline(scene, strategy="ibvs")
    b = run_pipeline(scene, strategy=replace(BUILTIN["ibvs"], name="my_ibvs"))
    assert b.record.strategy == "my_ibvs" and a.record.strategy == "ibvs"
    assert a.status == b.status == Status.CONVERGED
    assert a.record.frames == b.record.frames
    for key in ("q", "t", "features_measured_px"):
        np.testing.assert_array_equal(a.loop.record[key], b.loop.record[key])


def test_pbvs_tracks_the_law_to_the_estimated_pose():
    """The pbvs strategy's reference is the PBVS motion to the VVS estimate's pose (its rows
    at the closed-form poses, projected), and the run converges on the quick scene; the
    camera's executed path stays near the straight line the law moves it on."""
    from vs_mujoco.geometry.targets import project_targets, stacked_features
    from vs_mujoco.servo.pbvs import pbvs_poses

    scene = load_scene(SCENES / "quick.toml")
    r = run_pipeline(scene, strategy="pbvs")
    assert r.record.strategy == "pbvs" and r.status == Status.CONVERGED, r.record.message
    ref, rep, cfg = r.reference, r.estimate, scene.controller
    poses = pbvs_poses(rep.estimate.T, ref.t, cfg.gain, cfg.max_camera_speed,
                       cfg.max_camera_rotation_speed)
    k = len(ref.t) // 2
    np.testing.assert_allclose(
        ref.features[k], stacked_features(project_targets(rep.model, poses[k]), rep.layout)[0],
        atol=1e-12)
    # the executed camera positions (world) lie near the segment between the two ends
    p = r.loop.record["T_world_camera"][:, :3, 3]
    d = p[-1] - p[0]
    off = np.linalg.norm(np.cross(p - p[0], d / np.linalg.norm(d)), axis=1)
    assert np.max(off) < 0.1 * np.linalg.norm(d)


def test_compare_and_sweep_name_pbvs_as_a_run_of_its_own():
    from vs_mujoco.outputs.figures import STRATEGY_LABELS
    from vs_mujoco.studies.compare import RUNS, runs_for, strategy_name

    assert runs_for(["pbvs", "ibvs"]) == (("pbvs", "pbvs"), ("baseline", "ibvs"))
    assert runs_for(None) == RUNS and "pbvs" not in dict(RUNS).values()  # the default: three
    assert strategy_name("pbvs") == "PBVS" and STRATEGY_LABELS["pbvs"] == "PBVS"


def test_the_worked_example_feature_line(examples_on_path):
    """The example's reference is the straight line between the end features (checked
    against its own arithmetic, row by row), and the run converges."""
    scene = load_scene(SCENES / "quick.toml")
    r = run_pipeline(scene, strategy="my_strategy:FeatureLine")
    assert r.record.strategy == "feature_line"
    f = r.reference.features
    assert f.shape[0] == 9
    np.testing.assert_allclose(f[4], 0.5 * (f[0] + f[8]), atol=1e-12)
    np.testing.assert_allclose(f[8], r.estimate.s_desired, atol=0)
    assert r.status == Status.CONVERGED, r.record.message


def test_the_cli_runs_a_user_strategy_and_refuses_a_bad_one(tmp_path, examples_on_path,
                                                            capsys):
    out = tmp_path / "run"
    code = main(["run", str(SCENES / "quick.toml"), "--strategy", "my_strategy:FeatureLine",
                 "--no-video", "--quiet", "--out", str(out)])
    assert code == 0
    rec = json.loads((out / "result.json").read_text())
    assert rec["strategy"] == "feature_line" and rec["status"] == "converged"
    bad = tmp_path / "bad"
    assert main(["run", str(SCENES / "quick.toml"), "--strategy", "my_strategy:Missing",
                 "--out", str(bad)]) == 2
    assert "has no attribute 'Missing'" in capsys.readouterr().err
    assert not bad.exists()
