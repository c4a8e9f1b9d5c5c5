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


#: `vs-mujoco ARGS...` with the video's frame callback held at frame 10 until a signal arrives
#: (written to the file in argv[1] when frame 10 is in the video): the signal reaches the
#: servo loop at the same frame however fast or slow the machine is.
LAUNCHER = """
import pathlib, sys, time
from vs_mujoco.cli.main import main
from vs_mujoco.outputs.run_folder import RunVideoObserver
from vs_mujoco.servo import signals

marker, frame = pathlib.Path(sys.argv[1]), RunVideoObserver.frame

def held(self, k, *args):
    frame(self, k, *args)
    if k == 10:
        marker.write_text("10")
        t0 = time.monotonic()
        while signals.received() is None and time.monotonic() - t0 < 120:
            time.sleep(0.01)

RunVideoObserver.frame = held
sys.exit(main(sys.argv[2:]))
"""


def _wait_for(marker: Path, proc, timeout=240.0) -> None:
    """Until the launched run has written frame 10 (its loop is held there)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()
        if marker.exists():
            return
        time.sleep(0.05)
    raise AssertionError("the loop did not reach frame 10")


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_run_keeps_the_record(tmp_path, sig, code):
    """A signal at frame 10 of the servo loop (the loop waits there for it)."""
    scene = _slow_scene(tmp_path)
    out = tmp_path / "run"
    marker = tmp_path / "frame10"
    launcher = tmp_path / "launch.py"
    launcher.write_text(LAUNCHER)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, str(launcher), str(marker), "run", str(scene),
                             "--no-plan", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=tmp_path)
    try:
        _wait_for(marker, proc)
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
        assert n == r["frames"] and 11 <= n <= 13  # frame 10, then the frame that polls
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
