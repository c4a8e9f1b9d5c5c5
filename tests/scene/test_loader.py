"""Scene validation: every kind of bad input gives a SceneError naming the file and field."""

import re
from pathlib import Path

import pytest

from vs_mujoco.exceptions import SceneError
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views

SCENES = Path(__file__).resolve().parents[2] / "scenes"
BASE = (SCENES / "two_circles.toml").read_text()


def _edit(old, new):
    assert re.search(old, BASE, flags=re.M), old
    return re.sub(old, new, BASE, count=1, flags=re.M)


CASES = [
    ("unknown key", _edit(r"^seed = 0", "seed = 0\nfocal = 3"), "camera.focal", "unknown key"),
    ("wrong length", _edit(r"^resolution = \[800, 600\]", "resolution = [800]"),
     "camera.resolution", "list of 2"),
    ("non-positive radius", _edit(r"^radius = 0.0716", "radius = -0.1"), "targets[0].radius",
     "in (0, 10] m, got -0.1"),
    ("zero normal", _edit(r"^normal = \[0.655935, -0.753046, -0.0516835\]", "normal = [0, 0, 0]"),
     "targets[0].normal", "non-zero"),
    ("bad kind", _edit(r'^kind = "circle"', 'kind = "cube"'), "targets[0].kind", "circle"),
    ("grey colour", _edit(r"^color = \[1, 0, 0\]", "color = [0.5, 0.5, 0.5]"),
     "targets[0].color", "grey of the scene"),
    ("bad K", _edit(r"^intrinsics = \[\[450, 0, 401\]", "intrinsics = [[450, 1, 401]"),
     "camera.intrinsics", "no skew"),
    ("missing table", _edit(r"^\[robot\]\ninitial_q = .*$", ""), "robot", "missing"),
    ("both desired", _edit(r"^\[desired\]", "[desired]\nq = [0, 0, 0, -1, 0, 1, 0]"),
     "desired", "exactly one"),
    ("bad choice", _edit(r"^occlusion|^\[controller\]", "[controller]\ninteraction = \"best\""),
     "controller.interaction", "one of"),
    ("not toml", "name = [", "file", "TOML"),
    # rim 0.0716 m from a centre 0.05 m up, in a vertical plane: 2.16 cm below the floor
    ("circle below the floor", _edit(r"^center = \[0.45706, 0.61551, 0.318486\]",
                                     "center = [0.45706, 0.61551, 0.05]"),
     "targets[0].center", "2.2 cm below the floor"),
    ("sphere below the floor",
     re.sub(r"^center = \[-0.111478, 0.964948, 0.284967\]", "center = [-0.111478, 0.964948, 0.01]",
            (SCENES / "three_spheres.toml").read_text(), count=1, flags=re.M),
     "targets[0].center", "below the floor"),
]


@pytest.mark.parametrize("label,text,field,words", CASES, ids=[c[0] for c in CASES])
def test_bad_scene_fields_are_named(tmp_path, label, text, field, words):
    """Parsing errors name the file, the field, and say what is expected."""
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert str(p) in msg and f"[{field}]" in msg and words in msg, msg


VIEW_CASES = [
    ("joint outside limits", _edit(r"^initial_q = \[-1.42", "initial_q = [-3.5"),
     "robot.initial_q[0]", "outside its limits"),
    ("unreachable", _edit(r"translation = \[-0.349791, 0.100063, 0.039968\]",
                          "translation = [-2.5, 0.1, 0.04]"), "desired.displacement",
     "unreachable"),
    ("target behind camera", _edit(r"^center = \[0.45706, 0.61551, 0.318486\]",
                                   "center = [0.45706, -0.61551, 0.318486]"),
     "targets[0]", "initial view (set by robot.initial_q)"),
    ("target outside image", _edit(r"^center = \[0.481676, 0.644866, 0.319564\]",
                                   "center = [0.481676, 0.644866, 0.919564]"),
     "targets[1]", "px outside it"),
]


@pytest.mark.parametrize("label,text,field,words", VIEW_CASES, ids=[c[0] for c in VIEW_CASES])
def test_bad_views_are_named(tmp_path, label, text, field, words):
    """Geometric errors (limits, reachability, targets out of view) name the field."""
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(SceneError) as ei:
        resolve_views(load_scene(p))
    msg = str(ei.value)
    assert f"[{field}" in msg and words in msg, msg


def test_paper_scenes_load_and_resolve():
    """Both paper scenes are valid; the desired views are reached."""
    for name in ("two_circles", "three_spheres"):
        s = load_scene(SCENES / f"{name}.toml")
        v = resolve_views(s)
        assert v.q_desired.shape == (7,)
