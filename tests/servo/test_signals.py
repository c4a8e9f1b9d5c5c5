"""SIGINT and SIGTERM during `vs-mujoco run`: status `interrupted`, the
record so far, a valid video so far, exit 130 / 143, and no temporary folder left."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import SCENES


def _slow_scene(tmp_path: Path) -> Path:
    """quick.toml with a low gain: the loop runs for many seconds of wall time."""
    text = (SCENES / "quick.toml").read_text()
    assert "gain = 3.0" in text
    text = text.replace("gain = 3.0", "gain = 0.05")
    p = tmp_path / "slow.toml"
    p.write_text(text)
    return p


def _wait_for_loop(tmp_path: Path, out: Path, proc, timeout=120.0) -> None:
    """Until the run's video has its first frames (the servo loop is running)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()
        # the video is encoded into a temporary sibling, renamed to video.mp4 at its end
        vids = list(tmp_path.glob(f".{out.name}.tmp-*/.video.mp4.*.tmp.mp4"))
        if vids and vids[0].stat().st_size > 0:
            time.sleep(1.0)  # some frames into the loop
            return
        time.sleep(0.1)
    raise AssertionError("the loop did not start")


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_run_keeps_the_record(tmp_path, sig, code):
    scene = _slow_scene(tmp_path)
    out = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "vs_mujoco.cli", "run", str(scene),
                             "--no-plan", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=tmp_path)
    try:
        _wait_for_loop(tmp_path, out, proc)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, (stdout, stderr)
    assert "Traceback" not in stderr, stderr
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "interrupted", r
    assert signal.Signals(sig).name in r["message"]
    with np.load(out / "trajectory.npz") as z:
        n = len(z["t"])
        assert n == r["frames"] > 5
        assert np.all(z["qdot_cmd"][-1] == 0)  # the arm was braked to rest
        assert z["braking"][-1] and not z["braking"][0]
    # the video is a complete file: ffmpeg reads every frame the loop wrote
    meta = iio.immeta(out / "video.mp4", plugin="FFMPEG")
    assert meta["duration"] > 0
    count = sum(1 for _ in iio.imiter(out / "video.mp4", plugin="FFMPEG"))
    assert count == n
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers


def test_a_signal_while_figures_are_drawn_skips_all_the_rest(tmp_path, quick_sim,
                                                             monkeypatch):
    """The first figure group receives SIGINT while it is drawn: it is finished, every
    later group is skipped and named in warnings, and result.json says so."""
    from vs_mujoco.outputs import run_folder as run_mod
    from vs_mujoco.pipeline.run import run_pipeline
    from vs_mujoco.servo import signals
    from vs_mujoco.sim.views import resolve_views

    sim, scene = quick_sim
    result = run_pipeline(scene, sim=sim)
    drawn = []

    def first():
        drawn.append("a")
        os.kill(os.getpid(), signal.SIGINT)  # noted: we are inside a deferred block

    groups = [("a", first), ("b", lambda: drawn.append("b")), ("c", lambda: drawn.append("c"))]
    monkeypatch.setattr(run_mod, "figure_groups", lambda *a: groups)
    with signals.handling_signals(), signals.deferred():
        res = run_mod.write_outputs(result, scene, resolve_views(scene), tmp_path)
    assert drawn == ["a"]
    assert list(res.record.warnings[-2:]) == ["b figures skipped: interrupted",
                                              "c figures skipped: interrupted"]
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["warnings"][-2:] == list(res.record.warnings[-2:])
    sim.set_q(scene.initial_q)
