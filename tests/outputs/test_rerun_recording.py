"""The rerun recording of a run: written after the run, read back with the SDK (no viewer)."""

import collections
import json

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.cli.main import main

rr = pytest.importorskip("rerun")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rerun")
    rrd = tmp / "quick.rrd"
    # the exact window route: every pixel the loop extracts is the full frame's
    scene = tmp / "quick.toml"
    scene.write_text((SCENES / "quick.toml").read_text().replace(
        "[camera]\n", '[camera]\nrender_window = "exact"\n', 1))
    code = main(["run", str(scene), "--out", str(tmp / "run"), "--no-video",
                 "--quiet", "--rerun", str(rrd)])
    return code, tmp / "run", rrd


def _chunks(rrd):
    from rerun.chunk import RrdReader

    return list(RrdReader(str(rrd)).stream())


def test_recording_has_the_entities_of_every_frame(recorded):
    code, out, rrd = recorded
    assert code == 0 and rrd.is_file()
    frames = json.loads((out / "result.json").read_text())["frames"]
    rows = collections.Counter()
    for ch in _chunks(rrd):
        rows[str(ch.entity_path)] += ch.num_rows
    for e in ("/world/camera/image", "/world/camera/image/measured",
              "/world/camera/image/desired", "/world/executed_path", "/plots/error_px",
              "/plots/fov_margin_px", "/plots/command_scale",
              "/plots/joint_velocity/panda_joint7"):
        assert rows[e] == frames, e
    for e in ("/world/planned_path", "/world/camera/image/planned", "/world/targets/far",
              "/world/targets/near", "/world/targets/middle"):
        assert rows[e] >= 1, e
    arm = [e for e in rows if e.startswith("/world/arm/")]
    assert len(arm) >= 10 and all(rows[e] == frames + 1 for e in arm)  # mesh + a pose each
    assert rows["/world/camera"] == frames + 1  # pinhole + a pose each
    assert rrd.stat().st_size < 20e6


def test_recorded_images_are_the_loops(recorded):
    """Each recorded image (JPEG) is the hand camera's view at that frame's joints, and the
    image rendered there again gives the very ellipses the loop measured."""
    import cv2

    from vs_mujoco.perception.extraction import detect_targets
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.simulation import Simulation

    code, out, rrd = recorded
    tr = np.load(out / "trajectory.npz")
    scene = load_scene(out.parent / "quick.toml")
    assert scene.camera.render_window == "exact"
    blobs = {}
    for ch in _chunks(rrd):
        if str(ch.entity_path) == "/world/camera/image":
            rb = ch.to_record_batch()
            for k, b in zip(rb.column("frame").to_pylist(),
                            rb.column("EncodedImage:blob").to_pylist(), strict=True):
                blobs[k] = np.array(b[0], dtype=np.uint8)
    n = len(tr["t"])
    assert sorted(blobs) == list(range(n))
    ell = tr["ellipses_px"].reshape(n, len(scene.targets), 5)
    with Simulation(scene) as sim:
        for k in (0, n // 2, n - 1):
            sim.set_q(tr["q"][k])
            img = sim.render_camera()
            dets = detect_targets(img, scene.targets)
            got = np.array([[d.ellipse_px.xc, d.ellipse_px.yc, d.ellipse_px.mu20,
                             d.ellipse_px.mu11, d.ellipse_px.mu02] for d in dets])
            np.testing.assert_allclose(got, ell[k], rtol=1e-9, atol=1e-9)
            jpeg = cv2.cvtColor(cv2.imdecode(blobs[k], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            assert np.mean(np.abs(jpeg.astype(float) - img)) < 3.0


def test_an_existing_file_is_never_overwritten(tmp_path, capsys):
    rrd = tmp_path / "mine.rrd"
    rrd.write_text("not ours")
    code = main(["run", str(SCENES / "quick.toml"), "--out", str(tmp_path / "o"),
                 "--no-video", "--quiet", "--rerun", str(rrd)])
    assert code == 2
    assert rrd.read_text() == "not ours" and not (tmp_path / "o").exists()
    assert "--rerun" in capsys.readouterr().err
