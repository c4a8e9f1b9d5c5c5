"""The command line: outputs, JSON schema, exit status 2 on bad input with nothing written."""

import json
from pathlib import Path

import numpy as np

from vs_mujoco.cli.main import main

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def test_render_writes_images_and_views(tmp_path):
    """render: initial/desired/external PNGs and views.json with OpenCV-axis poses."""
    import imageio.v3 as iio

    out = tmp_path / "r"
    assert main(["render", str(SCENES / "three_spheres.toml"), "--out", str(out)]) == 0
    for f in ("initial.png", "desired.png", "external.png"):
        assert (out / f).is_file()
    assert iio.imread(out / "initial.png").shape == (600, 800, 3)
    v = json.loads((out / "views.json").read_text())
    assert v["resolution"] == [800, 600]
    T = np.array(v["initial"]["T_world_camera"])
    assert T.shape == (4, 4) and np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
    assert len(v["desired"]["q"]) == 7


def test_features_writes_table_and_json(tmp_path):
    """features: per view, per target status, fitted ellipse and features vs analytic."""
    out = tmp_path / "f"
    assert main(["features", str(SCENES / "two_circles.toml"), "--out", str(out)]) == 0
    f = json.loads((out / "features.json").read_text())
    for view in ("initial", "desired"):
        for t in f["views"][view]["targets"]:
            assert t["status"] == "ok"
            assert np.abs(t["error_px"]).max() < 0.5
    assert (out / "initial_features.png").is_file()


def test_bad_scene_exits_2_and_keeps_existing_output(tmp_path, capsys):
    """A broken scene: exit 2, a message naming file and field, an existing DIR untouched."""
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENES / "two_circles.toml").read_text().replace("radius = 0.0716",
                                                                        "radius = 0"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert main(["render", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "targets[0].radius" in err
    assert (out / "keep.txt").read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "out"]
