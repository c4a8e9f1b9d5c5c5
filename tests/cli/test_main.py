"""The ``vs-mujoco`` command's behaviours the README and the CLI guide promise, through
:func:`vs_mujoco.cli.main.main`: ``--version``, the default output folders, ``plan
--true-displacement``, ``estimate --true-intrinsics`` and its ``uncertainty`` block, ``run
--strategy ibvs``, ``sweep --family/--kind/--jobs`` and ``sweep --dask``."""

import csv
import json
import re
import tomllib

import numpy as np
import pytest
from brute_force import numeric_interaction
from conftest import ROOT, SCENES
from scipy.spatial.transform import Rotation

from vs_mujoco.cli.main import main

QUICK = SCENES / "quick.toml"


def _pose(rotation_vector, translation) -> np.ndarray:
    """(4, 4) from a rotation vector (through scipy) and a translation."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotation_vector).as_matrix()
    T[:3, 3] = translation
    return T


def _quick_displacement() -> np.ndarray:
    """The quick scene's desired displacement (4, 4) as its TOML writes it."""
    d = tomllib.loads(QUICK.read_text())["desired"]["displacement"]
    return _pose(d["rotation_vector"], d["translation"])


def test_version_is_the_released_one(capsys):
    """``--version`` prints the version CITATION.cff cites, and exits 0."""
    cited = re.search(r"^version:\s*\"?([0-9.]+)", (ROOT / "CITATION.cff").read_text(), re.M)
    assert cited is not None
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"vs-mujoco {cited.group(1)}"


def test_default_output_folders(tmp_path, monkeypatch):
    """Without --out: out/<scene>/<command> (here model), and a classical IBVS run in
    out/<scene>/no_plan with its record saying so, converged, and no plan written."""
    monkeypatch.chdir(tmp_path)
    assert main(["model", str(QUICK)]) == 0
    assert (tmp_path / "out" / "quick" / "model" / "scene.xml").is_file()
    assert main(["run", str(QUICK), "--strategy", "ibvs", "--no-video", "--quiet"]) == 0
    run = tmp_path / "out" / "quick" / "no_plan"
    rec = json.loads((run / "result.json").read_text())
    assert rec["strategy"] == "ibvs" and rec["status"] == "converged"
    assert not (run / "plan.json").exists() and (run / "trajectory.npz").is_file()
    assert sorted(p.name for p in (tmp_path / "out" / "quick").iterdir()) == ["model",
                                                                             "no_plan"]


def test_plan_to_the_true_displacement(tmp_path):
    """``plan --true-displacement``: plan.json says so, and its last segment end is the
    displacement the scene file writes."""
    out = tmp_path / "p"
    assert main(["plan", str(QUICK), "--true-displacement", "--out", str(out)]) == 0
    plan = json.loads((out / "plan.json").read_text())
    assert plan["displacement_from"] == "truth" and plan["feasible"]
    end = np.array(plan["segments"][-1]["T_initial_camera"])
    np.testing.assert_allclose(end, _quick_displacement(), atol=1e-8)
    start = np.array(plan["segments"][0]["T_initial_camera"])
    np.testing.assert_allclose(start, np.eye(4), atol=1e-12)


def test_estimate_with_the_true_intrinsics_and_its_uncertainty(tmp_path):
    """``estimate --true-intrinsics``: estimate.json names the true K, its ``true`` block is
    the scene file's displacement, and without feature noise the estimate is within 1 mm and
    0.1 deg of it. The ``uncertainty`` block: 0 without noise; at 0.3 px and 0.6 px it is the
    first-order covariance var (J^T J)^-1 (var = a^2 / 3, the uniform noise's variance), J
    the features' pixel lengths differentiated by central differences of the camera's
    motion (tests/brute_force.py) at the estimated pose: its worst directions' standard
    deviations to 1e-6, and in cm and degrees as in m and rad."""
    from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.scene.settings import layout_for
    from vs_mujoco.sim.views import resolve_views

    def estimate(noise):
        out = tmp_path / f"e{noise}"
        assert main(["estimate", str(QUICK), "--true-intrinsics", "--noise", str(noise),
                     "--out", str(out)]) == 0
        return json.loads((out / "estimate.json").read_text())

    clean = estimate(0)
    assert clean["intrinsics"] == "true" and clean["converged"]
    T_true = _quick_displacement()
    np.testing.assert_allclose(clean["true"]["rotation_vector"],
                               Rotation.from_matrix(T_true[:3, :3]).as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(clean["true"]["translation_m"], T_true[:3, 3], atol=1e-9)
    assert clean["difference"]["translation_error_m"] < 1e-3
    assert clean["difference"]["rotation_error_deg"] < 0.1
    assert clean["uncertainty"]["sigma_t_m"] == 0 and clean["uncertainty"]["sigma_r_rad"] == 0

    scene = load_scene(QUICK)
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    layout = layout_for(model, scene.features)
    intr = scene.camera.intrinsics
    for a in (0.3, 0.6):
        rec = estimate(a)
        u, e = rec["uncertainty"], rec["estimated"]
        T = _pose(e["rotation_vector"], e["translation_m"])

        def lengths(R, t, T=T):
            s = stacked_features(project_targets(model, T @ _pose(
                Rotation.from_matrix(R).as_rotvec(), t)), layout)[0]
            return layout.pixel_lengths(layout.to_pixels(s, intr))

        J = numeric_interaction(lengths)
        cov = a * a / 3 * np.linalg.inv(J.T @ J)
        sig_t = np.sqrt(np.linalg.eigvalsh(cov[:3, :3])[-1])
        sig_r = np.sqrt(np.linalg.eigvalsh(cov[3:, 3:])[-1])
        assert u["sigma_t_m"] == pytest.approx(sig_t, rel=1e-6)
        assert u["sigma_r_rad"] == pytest.approx(sig_r, rel=1e-6)
        assert u["sigma_t_cm"] == pytest.approx(100 * u["sigma_t_m"], rel=1e-12)
        assert u["sigma_r_deg"] == pytest.approx(np.degrees(u["sigma_r_rad"]), rel=1e-12)


def test_sweep_of_a_family_in_two_processes(tmp_path, monkeypatch):
    """``sweep --family rotation --kind circles --n 2 --jobs 2`` without --out: the folder
    out/sweep_rotation_circles, one row per scene (seeds 0 and 1) of that family and kind,
    and the scene files it kept: circles only, the desired view rolled by 90-170 degrees
    about the optical axis (the family's definition) with at most 8 cm of translation."""
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "--family", "rotation", "--kind", "circles", "--n", "2", "--jobs",
                 "2", "--resolution", "160x120", "--time-limit", "8", "--strategy", "ibvs",
                 "--quiet"]) == 0
    sw = tmp_path / "out" / "sweep_rotation_circles"
    with open(sw / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["family"], r["kind"], r["seed"], r["run"]) for r in rows) == [
        ("rotation", "circles", "0", "baseline"), ("rotation", "circles", "1", "baseline")]
    files = sorted((sw / "scenes").glob("*.toml"))
    assert len(files) == 2
    for f in files:
        scene = tomllib.loads(f.read_text())
        assert {t["kind"] for t in scene["targets"]} == {"circle"}
        d = scene["desired"]["displacement"]
        rv = np.array(d["rotation_vector"])
        assert np.allclose(rv[:2], 0) and 90 <= np.degrees(abs(rv[2])) <= 170
        assert np.linalg.norm(d["translation"]) <= 0.08


def test_sweep_on_a_local_dask_cluster(tmp_path):
    """``sweep --dask ADDRESS`` on a local cluster (one worker process): its scheduler ran
    the scene's task, the sweep has the same row as the same scene swept in this process
    (every column but the two wall-clock times), and the worker wrote the scene's run
    folder."""
    distributed = pytest.importorskip("dask.distributed")
    args = ["sweep", "--n", "1", "--seed", "2", "--resolution", "160x120", "--time-limit", "8",
            "--strategy", "ibvs", "--quiet"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
        assert main([*args, "--dask", c.scheduler_address, "--out", str(tmp_path / "d")]) == 0
        # the scheduler computed the scene's task (one task of run_task)
        prefix = c.scheduler.task_prefixes.get("run_task")
        assert prefix is not None and prefix.state_counts["memory"] == 1
    assert main([*args, "--out", str(tmp_path / "l")]) == 0

    def rows(folder):
        with open(folder / "sweep.csv") as f:
            return [{k: v for k, v in r.items() if k not in ("loop_wall_s", "planning_time_s")}
                    for r in csv.DictReader(f)]

    got, ref = rows(tmp_path / "d"), rows(tmp_path / "l")
    assert len(got) == 1 and got == ref, (got, ref)
    assert got[0]["seed"] == "2" and got[0]["run"] == "baseline"
    assert (tmp_path / "d" / "runs" / "spheres_00002" / "row.json").is_file()


def test_require_margin_refuses_a_thin_plan_before_moving(tmp_path):
    """quick.toml with a tracking allowance of the whole image diagonal (beyond any margin):
    without ``--require-margin`` the run goes on and its plan carries the ``thin_margin``
    note; with it the run is refused as ``infeasible_plan`` before frame 0 (exit 1)."""
    text = (SCENES / "quick.toml").read_text().replace(
        "[planner]\n", "[planner]\ntracking_allowance = 1.0\n", 1)
    scene = tmp_path / "quick_thin.toml"
    scene.write_text(text)
    assert tomllib.loads(text)["planner"]["tracking_allowance"] == 1.0
    loose = json.loads((_run_quiet(scene, tmp_path / "loose") / "result.json").read_text())
    assert loose["status"] == "converged"
    assert any(n.startswith("thin_margin") for n in loose["plan"]["notes"])
    out = tmp_path / "strict"
    assert main(["run", str(scene), "--require-margin", "--out", str(out), "--quiet",
                 "--no-video"]) == 1
    strict = json.loads((out / "result.json").read_text())
    assert strict["status"] == "infeasible_plan"
    assert strict["message"].startswith("thin_margin") and "require_margin" in strict["message"]
    assert strict["frames"] in (0, None)


def _run_quiet(scene, out):
    """``vs-mujoco run SCENE --out OUT --quiet --no-video``, which must converge; OUT."""
    assert main(["run", str(scene), "--out", str(out), "--quiet", "--no-video"]) == 0
    return out
