"""Random scenes and the sweep: valid, deterministic, parallel, resumable."""

import csv
import json

import numpy as np
import pytest
from brute_force import wilson_bounds

from vs_mujoco.geometry.targets import fov_margin_px, project_targets
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.random_scenes import random_scene
from vs_mujoco.studies.sweep import run_sweep


@pytest.mark.parametrize("kind", ["spheres", "circles"])
def test_random_scenes_are_valid_and_deterministic(kind, tmp_path):
    for seed in range(3):
        p1 = random_scene(kind, seed, tmp_path / "a")
        p2 = random_scene(kind, seed, tmp_path / "b")
        assert p1.read_text() == p2.read_text()
        scene = load_scene(p1)
        views = resolve_views(scene)  # reachable, in view at both ends
        assert len(scene.targets) == 3 if kind == "spheres" else 2 <= len(scene.targets) <= 3
        for T in (views.T_world_initial, views.T_world_desired):
            projs = project_targets(scene.targets, T)
            assert min(fov_margin_px(p, scene.camera.intrinsics) for p in projs) > 0
        angle = np.linalg.norm(scene.desired.rotation_vector)
        assert angle <= np.deg2rad(60) + 1e-9 and np.linalg.norm(scene.desired.translation) <= 0.4
    assert random_scene(kind, 0, tmp_path / "c").read_text() != \
        random_scene(kind, 1, tmp_path / "c").read_text()


def test_sweep_runs_in_parallel_and_resumes(tmp_path):
    out = tmp_path / "sw"
    s = run_sweep("spheres", 3, 0, out, jobs=2, resolution=(160, 120), time_limit=8.0,
                  progress=False)
    assert s["skipped_finished"] == 0
    assert s["runs"]["planned"]["scenes"] == s["runs"]["baseline"]["scenes"] == 3
    assert s["runs"]["straight"]["scenes"] == 3
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 9
    # the summary's rates and intervals from the rows, with the Wilson interval written out
    table = list(csv.DictReader(rows))
    for label, r in s["runs"].items():
        k = sum(row["success"] == "True" for row in table if row["run"] == label)
        assert r["success"] == k and r["success_rate"] == k / 3
        np.testing.assert_allclose(r["success_interval_95"], wilson_bounds(k, 3), rtol=1e-6)
    assert _png_size(out / "success.png")[0] > 0
    # without figures (the default): every run's records, no figures
    for run in out.glob("runs/*/*/"):
        assert (run / "result.json").is_file() and (run / "estimate.json").is_file()
        assert not (run / "figures").exists()
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/row.json")}
    assert len(stamps) == 3
    s2 = run_sweep("spheres", 3, 0, out, jobs=2, resolution=(160, 120), time_limit=8.0,
                   progress=False)
    assert s2["skipped_finished"] == 3
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/row.json")} == stamps
    assert json.loads((out / "summary.json").read_text())["runs"] == s["runs"]
    assert "| planned |" in (out / "summary.md").read_text()


def test_sweep_on_a_dask_cluster(tmp_path):
    """The optional Dask path (``pip install -e .[cluster]``), on a local cluster."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True) as c:
        s = run_sweep("spheres", 1, 0, tmp_path / "d", resolution=(160, 120), time_limit=8.0,
                      dask_address=c.scheduler_address, progress=False)
    assert s["runs"]["planned"]["scenes"] == 1
    assert (tmp_path / "d" / "runs" / "spheres_00000" / "row.json").is_file()



def _png_size(path):
    """(width, height) from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_wilson_interval_textbook_values():
    """Against published values (Newcombe 1998, Table I: 81/263 -> 0.2553-0.3662; and
    8/10 -> 0.4902-0.9433), the edges in closed form (0 of n: hi = z^2 / (n + z^2); n of n:
    lo = n / (n + z^2)), and no trials."""
    from vs_mujoco.studies.sweep import wilson_interval

    z2 = 1.959964**2
    np.testing.assert_allclose(wilson_interval(81, 263), (0.2553, 0.3662), atol=1e-4)
    np.testing.assert_allclose(wilson_interval(8, 10), (0.4902, 0.9433), atol=1e-4)
    np.testing.assert_allclose(wilson_interval(0, 10), (0.0, z2 / (10 + z2)), atol=1e-12)
    np.testing.assert_allclose(wilson_interval(10, 10), (10 / (10 + z2), 1.0), atol=1e-12)
    np.testing.assert_allclose(wilson_interval(0, 2), (0.0, z2 / (2 + z2)), atol=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_sweep_refuses_a_kind_the_family_does_not_build(tmp_path):
    from vs_mujoco.exceptions import InvalidArgumentError

    with pytest.raises(InvalidArgumentError, match="fov family builds spheres"):
        run_sweep("circles", 1, 0, tmp_path / "x", family="fov", progress=False)
    assert not (tmp_path / "x").exists()


def test_scene_errors_survive_pickling():
    """Raised in the sweep's worker processes, they must reach the parent intact."""
    import pickle

    from vs_mujoco.exceptions import SceneError, UnreachablePoseError

    e = pickle.loads(pickle.dumps(SceneError("a.toml", "targets", "no room")))
    assert (e.path, e.field, str(e)) == ("a.toml", "targets", "a.toml: [targets] no room")
    u = pickle.loads(pickle.dumps(UnreachablePoseError("far", 0.01, 0.002)))
    assert str(u) == str(UnreachablePoseError("far", 0.01, 0.002))


def test_a_seed_without_a_scene_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    import vs_mujoco.studies.families as families
    from vs_mujoco.exceptions import SceneError

    real = families.family_scene

    def flaky(family, kind, seed, *a, **kw):
        if seed == 1:
            raise SceneError(f"{kind}_{seed}.toml", "random", "no valid scene in 200 draws")
        return real(family, kind, seed, *a, **kw)

    monkeypatch.setattr(families, "family_scene", flaky)
    s = run_sweep("spheres", 2, 0, tmp_path / "sw", resolution=(160, 120), time_limit=4.0,
                  progress=False)
    assert s["generation_failed"] == [1]
    assert s["runs"]["planned"]["scenes"] == 1
    err = json.loads((tmp_path / "sw" / "runs" / "spheres_00001" / "generation_error.json")
                     .read_text())
    assert "no valid scene" in err["error"]


def test_stopping_early_cancels_the_tasks_not_yet_started(tmp_path):
    """A caller that stops after the first result (as Ctrl-C does) leaves the queued tasks
    unrun: only those already handed to the two workers finish."""
    import os

    from vs_mujoco.studies.sweep import map_tasks

    tasks = [f"sleep 0.3 && touch {tmp_path / str(i)}" for i in range(20)]
    it = map_tasks(os.system, tasks, 2)
    next(it)
    it.close()
    done = len(list(tmp_path.iterdir()))
    assert 1 <= done <= 8
