"""Bad input through the CLI (issue 12, items 6-8, 14, 15): each case gives its exit status, a
message with the words it must contain (the field, the expected range, the value as written,
a pasteable fix), no traceback, and writes nothing."""

import os
import re
import tomllib

import pytest
from conftest import SCENES

from vs_mujoco.cli.main import main

QUICK = (SCENES / "quick.toml").read_text()
CIRCLES = (SCENES / "two_circles.toml").read_text()


def _edit(base: str, old: str, new: str) -> str:
    assert re.search(old, base, flags=re.M), old
    return re.sub(old, new, base, count=1, flags=re.M)


def _add(base: str, table: str, line: str) -> str:
    """Add ``line`` to ``[table]`` (created at the end if missing)."""
    if re.search(rf"^\[{table}\]", base, flags=re.M):
        return _edit(base, rf"^\[{table}\]$", f"[{table}]\n{line}")
    return base + f"\n[{table}]\n{line}\n"


def _targets(n: int, colours: bool) -> str:
    """A quick scene with n sphere targets (colours given or left to the defaults)."""
    head = QUICK.split("[[targets]]")[0]
    tail = QUICK.split("[robot]")[1]
    cols = ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1], [1, 1, 1])
    ts = "".join(f'[[targets]]\nkind = "sphere"\nname = "s{i}"\ncenter = [0.5, {0.05 * i}, 0.3]\n'
                 f"radius = 0.01\n" + (f"color = {list(cols[i % 6])}\n" if colours else "")
                 for i in range(n))
    return head + ts + "[robot]" + tail


K = r"^intrinsics = \[\[164, 0, 163.6\], \[0, 155.2, 118.8\], \[0, 0, 1\]\]"

# (label, scene text, extra CLI args, exit status, words the message must contain)
CASES = [
    ("seed -1", QUICK, ["--seed", "-1"], 2, ["--seed", "must be an integer >= 0, got -1"]),
    ("noise -5", QUICK, ["--noise", "-5"], 2, ["--noise", ">= 0, got -5"]),
    ("focal 1e-300", _edit(QUICK, K, "intrinsics = [[1e-300, 0, 163.6], [0, 155.2, 118.8], "
                           "[0, 0, 1]]"), [], 2,
     ["[camera.intrinsics]", "fx = 1e-300 px", "[16, 32000] px", "e.g. fx ="]),
    ("segment_length 1e-9", _edit(QUICK, r"^segment_length = .*$", "segment_length = 1e-9"), [], 2,
     ["[planner.segment_length]", "in [0.0001, 1] m, got 1e-09", "e.g. segment_length = 0.02"]),
    ("segment_threshold 0", _add(QUICK, "controller", "segment_threshold_px = 0"), [], 2,
     ["[controller.segment_threshold_px]", "(0, 1000] px, got 0"]),
    ("segment_threshold below threshold", _add(QUICK, "controller",
                                               "segment_threshold_px = 0.5"), [], 2,
     ["[controller.segment_threshold_px]", "below threshold_px", "segment_threshold_px = 3"]),
    ("converge_frames 0", _add(QUICK, "controller", "converge_frames = 0"), [], 2,
     ["[controller.converge_frames]", "in [1, 10000], got 0", "converge_frames = 5"]),
    ("camera_rate 1e6", _add(QUICK, "controller", "camera_rate_hz = 1e6"), [], 2,
     ["[controller.camera_rate_hz]", "in [1, 500] Hz, got 1000000"]),
    ("time_limit -5", _edit(QUICK, r"^time_limit = .*$", "time_limit = -5"), [], 2,
     ["[controller.time_limit]", "in (0, 3600] s, got -5", "time_limit = 60"]),
    ("time_limit 0", _edit(QUICK, r"^time_limit = .*$", "time_limit = 0"), [], 2,
     ["[controller.time_limit]", "in (0, 3600] s, got 0"]),
    ("gain 0", _edit(QUICK, r"^gain = 3.0", "gain = 0"), [], 2,
     ["[controller.gain]", "in (0, 100] 1/s, got 0"]),
    ("too many frames", _add(_edit(QUICK, r"^time_limit = .*$", "time_limit = 3600"),
                             "controller", "camera_rate_hz = 500"), [], 2,
     ["[controller.time_limit]", "frames", "time_limit <= 200"]),
    ("principal point outside", _edit(QUICK, K, "intrinsics = [[164, 0, 5000], [0, 155.2, -3000],"
                                      " [0, 0, 1]]"), [], 2,
     ["[camera.intrinsics]", "principal point (cx, cy) = (5000, -3000)", "outside the 320 x 240"]),
    ("K of another resolution", _edit(CIRCLES, r"^resolution = \[800, 600\]",
                                      "resolution = [320, 240]"), [], 2,
     ["[camera.intrinsics]", "(401, 299)", "scale"]),
    ("radius 1e300", _edit(QUICK, r"^radius = ([0-9.]+)", "radius = 1e300"), [], 2,
     ["[targets[0].radius]", "(0, 10] m, got 1e+300"]),
    ("camera inside a sphere", _edit(_edit(QUICK, r"^radius = ([0-9.]+)", "radius = 9.0"),
                                     r"^center = \[(.*), 0.284967\]", r"center = [\1, 9.0]"),
     [], 2,
     ["[targets[0]]", "camera is inside the sphere", "robot.initial_q"]),
    ("non-unit normal", _edit(CIRCLES, r"^normal = \[0.655935, -0.753046, -0.0516835\]",
                              "normal = [1.2, -1.4, -0.1]"), [], 2,
     ["[targets[0].normal]", "use normal = ["]),
    ("too many targets", _targets(25, colours=False), [], 2,
     ["[targets]", "25 targets given", "at most 24", "remove 1"]),
    ("near-identical colours", _edit(QUICK, r"^color = \[0, 1, 0\]", "color = [0.98, 0, 0]"),
     [], 2, ["[targets[1].color]", "[0.98, 0, 0]", "too close to [1, 0, 0]", "targets[0]",
             "'far'", "e.g. color = ["]),
    ("grey colour", _edit(QUICK, r"^color = \[0, 1, 0\]", "color = [0.6, 0.6, 0.55]"), [], 2,
     ["[targets[1].color]", "grey of the scene", "e.g. color = [1, 0.5, 0]"]),
    ("colour out of range", _edit(QUICK, r"^color = \[0, 1, 0\]", "color = [0, 255, 0]"), [], 2,
     ["[targets[1].color]", "[0, 1]"]),
    ("default colour taken", _edit(QUICK, r"^color = \[0, 1, 0\]", "color = [1, 0, 0]"), [], 2,
     ["[targets[1].color]", "already used by targets[0]", "e.g. color = ["]),
    ("unknown window route", _add(QUICK, "camera", 'render_window = "fast"'), [], 2,
     ["[camera.render_window]", '"exact", "frustum", "full"', 'got "fast"']),
    ("unit in a number field", _edit(QUICK, r"^fov_margin_px = .*$", 'fov_margin_px = "10 px"'),
     [], 2, ["[planner.fov_margin_px]", 'got "10 px"', "fov_margin_px = 10"]),
]


@pytest.mark.parametrize("label,text,args,code,words", CASES, ids=[c[0] for c in CASES])
def test_bad_input_table(tmp_path, capsys, label, text, args, code, words):
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    argv = (["estimate", str(scene), "--out", str(out), *args] if "--noise" in args
            else ["run", str(scene), "--out", str(out), "--quiet", *args])
    try:
        got = main(argv)
    except SystemExit as e:  # argparse rejects bad options with exit status 2
        got = e.code
    err = capsys.readouterr().err
    assert got == code, err
    for w in words:
        assert w in err, f"{w!r} not in: {err}"
    assert "Traceback" not in err and "np.float64" not in err and "nan" not in err.lower()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_the_suggested_normal_can_be_pasted(tmp_path, capsys):
    """The fix the message suggests is a TOML line that loads and is a unit vector."""
    scene = tmp_path / "bad.toml"
    scene.write_text(CASES[[c[0] for c in CASES].index("non-unit normal")][1])
    assert main(["model", str(scene), "--out", str(tmp_path / "o")]) == 2
    line = re.search(r"use (normal = \[[^\]]*\])", capsys.readouterr().err).group(1)
    n = tomllib.loads(line)["normal"]
    assert abs(sum(x * x for x in n) - 1) < 1e-5


def test_a_normal_off_unit_by_rounding_is_normalised(tmp_path):
    """A normal of norm 0.9998 (rounded components) is accepted and normalised, with a
    warning naming the file and the field; one off by 2e-3 is rejected."""
    from vs_mujoco.exceptions import SceneError
    from vs_mujoco.scene.loader import load_scene

    scene = tmp_path / "s.toml"
    scene.write_text(_edit(CIRCLES, r"^normal = \[0.655935, -0.753046, -0.0516835\]",
                           "normal = [0.6558, -0.7529, -0.0517]"))
    with pytest.warns(UserWarning, match=r"s\.toml: targets\[0\]\.normal has norm 0\.9998"):
        n = load_scene(scene).targets[0].normal
    assert abs(float(n @ n) - 1) < 1e-12
    scene.write_text(_edit(CIRCLES, r"^normal = \[0.655935, -0.753046, -0.0516835\]",
                           "normal = [0.657, -0.7545, -0.0518]"))
    with pytest.raises(SceneError, match="within 0.001 of 1"):
        load_scene(scene)


def test_utf8_bom_is_read(tmp_path):
    from vs_mujoco.scene.loader import load_scene

    scene = tmp_path / "bom.toml"
    scene.write_bytes(b"\xef\xbb\xbf" + QUICK.encode())
    assert load_scene(scene).name == "quick"


def test_a_fifo_as_scene_file_is_refused_without_blocking(tmp_path, capsys):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    assert main(["model", str(fifo), "--out", str(tmp_path / "o")]) == 2
    assert "not a regular file" in capsys.readouterr().err


def test_a_folder_as_scene_file_is_refused(tmp_path, capsys):
    assert main(["model", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "is a folder" in capsys.readouterr().err
