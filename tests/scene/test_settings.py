"""The settings types (scene/settings.py) against the scene-format page: every number field
of [planner], [controller] and [estimation] has the default, the unit, the integer type and
the range the page's tables state, and the loader refuses a value just past either end of
it, naming the field. The derived quantities (the desired displacement, the believed
hand-eye pose, the feature layout) against values written out here."""

import dataclasses
import re

import numpy as np
import pytest
from conftest import ROOT, SCENES
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import SceneError
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.settings import (
    CameraConfig,
    ControllerConfig,
    DesiredConfig,
    EstimationConfig,
    FeatureConfig,
    PlannerConfig,
    layout_for,
)

SECTIONS = {"planner": PlannerConfig, "controller": ControllerConfig,
            "estimation": EstimationConfig}
UNITS = {"m/s²": "m/s^2", "rad/s²": "rad/s^2", "px per unit twist": "px", "frames": ""}


def _doc_rows(section):
    """{field: (unit, range text, default text)} of the page's table for ``[section]``."""
    text = (ROOT / "docs" / "guide" / "scene-format.md").read_text()
    block = text.split(f"## `[{section}]`")[1].split("\n## ")[0]
    rows = {}
    for line in block.splitlines():
        m = re.match(r"\| `(\w+)` \| ([^|]+) \| ([^|]+) \| ([^|]+) \|", line)
        if m:
            rows[m.group(1)] = tuple(g.strip() for g in m.groups()[1:])
    return rows


def _num(s):
    return float(s.replace(" ", ""))


@pytest.mark.parametrize("section", list(SECTIONS))
def test_every_field_as_the_scene_format_page_states_it(section):
    cls, rows = SECTIONS[section], _doc_rows(section)
    assert set(rows) == {f.name for f in dataclasses.fields(cls)}
    for f in dataclasses.fields(cls):
        unit, rng, default = rows[f.name]
        if isinstance(f.default, bool):
            assert rng == "boolean" and default == f"`{str(f.default).lower()}`", f.name
            continue
        if isinstance(f.default, str):
            assert default == f'`"{f.default}"`' and f'"{f.default}"' in rng, f.name
            continue
        m = f.metadata
        if default.startswith("the robot's"):  # filled in by the loader from the robot
            from vs_mujoco.scene.robots import PANDA, UR5

            panda = re.search(r"Panda ([0-9.]+)", default)
            assert panda is not None and _num(panda.group(1)) == f.default, (f.name, default)
            assert PANDA.camera_limits.controller_fields()[f.name] == f.default, f.name
            assert ("UR5 none" in default) == (UR5.camera_limits is None), (f.name, default)
        else:
            assert _num(default) == f.default, f.name
        assert (UNITS.get(unit, unit) if unit != "-" else "") == m["unit"], f.name
        assert rng.startswith("integer in ") == (type(f.default) is int), f.name
        r = re.search(r"([\[(])([-0-9.e ]+), ([-0-9.e ]+)\]", rng)
        assert r is not None, (f.name, rng)
        assert (r.group(1) == "(") == m["lo_open"], f.name
        assert (_num(r.group(2)), _num(r.group(3))) == (m["lo"], m["hi"]), f.name
        lo = m["lo"]
        assert (lo < f.default if m["lo_open"] else lo <= f.default) and f.default <= m["hi"]


def _with(tmp_path, section, key, value):
    """quick.toml with ``section.key = value`` (replacing the key if the file sets it)."""
    lines = (SCENES / "quick.toml").read_text().splitlines()
    if f"[{section}]" not in lines:
        lines += ["", f"[{section}]"]
    i = lines.index(f"[{section}]")
    j = next((k for k in range(i + 1, len(lines)) if lines[k].startswith("[")), len(lines))
    lines[i + 1:j] = [f"{key} = {value!r}"] + [x for x in lines[i + 1:j]
                                               if not x.startswith(f"{key} =")]
    p = tmp_path / f"{section}_{key}.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("section,key", [(s, f.name) for s, c in SECTIONS.items()
                                         for f in dataclasses.fields(c)
                                         if f.metadata.get("hi") is not None])
def test_the_loader_refuses_a_value_past_the_range(tmp_path, section, key):
    """Just above hi (by 1 for an integer, 0.1 % otherwise), and at lo for an open range or
    just below a closed one: SceneError on ``section.key``."""
    f = {f.name: f for f in dataclasses.fields(SECTIONS[section])}[key]
    m, integer = f.metadata, type(f.default) is int
    above = m["hi"] + 1 if integer else m["hi"] * 1.001
    below = m["lo"] if m["lo_open"] else (m["lo"] - 1 if integer else m["lo"] - 1e-3)
    for v in (above, below):
        with pytest.raises(SceneError) as e:
            load_scene(_with(tmp_path, section, key, v))
        assert e.value.field == f"{section}.{key}", (v, str(e.value))


def test_derived_poses_and_the_layout():
    """T_initial_desired is exp of the rotation vector (scipy) with the translation; None
    when either is missing. The believed hand-eye pose is the estimate when there is one.
    The layout stacks each target's features in order, 6 rows for the paper's circles, 3
    for its spheres, 5 for circle moments."""
    r, t = np.array([0.1, -0.4, 0.25]), np.array([0.3, -0.02, 0.1])
    T = DesiredConfig(None, r, t).T_initial_desired
    np.testing.assert_allclose(T[:3, :3], Rotation.from_rotvec(r).as_matrix(), atol=1e-15)
    np.testing.assert_array_equal(T[:3, 3], t)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    assert DesiredConfig(np.zeros(7), None, t).T_initial_desired is None
    assert DesiredConfig(None, r, None).T_initial_desired is None
    scene = load_scene(SCENES / "quick.toml")
    cam = scene.camera
    assert cam.T_hand_camera_estimate is None and cam.T_hand_camera_believed is cam.T_hand_camera
    E = np.eye(4)
    E[0, 3] = 0.01
    cam2 = dataclasses.replace(cam, T_hand_camera_estimate=E)
    assert isinstance(cam2, CameraConfig) and cam2.T_hand_camera_believed is E
    circles = load_scene(SCENES / "two_circles.toml").targets
    lay = layout_for(circles + scene.targets[:1], FeatureConfig())
    assert lay.size == 6 + 6 + 3
    np.testing.assert_array_equal(lay.target_index, [0] * 6 + [1] * 6 + [2] * 3)
    assert lay.names[6] == f"{circles[1].name}.Xbar" and lay.names[-1].endswith(".inv_m00")
    m = layout_for(circles, FeatureConfig(circle="moments"))
    assert m.size == 10 and m.kinds == ("moments", "moments")
    assert FeatureConfig(sphere="moments").label == "circle=extremes,sphere=moments"
