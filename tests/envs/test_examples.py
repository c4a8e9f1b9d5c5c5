"""The worked examples run: a policy in the environment on a hard family, and a user's
strategy in ``vs-mujoco sweep``."""

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

from vs_mujoco.cli.main import main
from vs_mujoco.servo.records import Status

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def test_the_policy_example_prints_the_success_rate():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, str(EXAMPLES / "env_policy.py"), "--family",
                          "rotation", "--kind", "circles", "--seed", "9400", "--episodes", "2"],
                         capture_output=True, text=True, env=env, timeout=600, check=True).stdout
    episodes = re.findall(r"^seed (\d+): (\w+) after (\d+) frames$", out, re.M)
    assert [s for s, _, _ in episodes] == ["9400", "9401"]
    assert all(st in {s.value for s in Status} for _, st, _ in episodes)
    won = sum(st == "converged" for _, st, _ in episodes)
    assert f"success rate: {won}/2 ({100 * won / 2:.0f} %)" in out


def test_the_sweep_example_runs_a_user_strategy(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(EXAMPLES), str(ROOT)]))
    out = tmp_path / "sweep"
    assert main(["sweep", "--family", "rotation", "--kind", "circles", "--n", "1", "--seed",
                 "9400", "--strategy", "pbvs", "--strategy", "sweep_strategy:BriskPbvs",
                 "--jobs", "1", "--quiet", "--out", str(out)]) == 0
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["run"] for r in rows) == ["brisk_pbvs", "pbvs"]
    assert all(r["status"] in {s.value for s in Status} for r in rows)
    assert "brisk_pbvs" in (out / "summary.md").read_text()
