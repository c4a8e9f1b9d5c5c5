"""Seeded random scenes (studies/random_scenes.py): the camera rotation that looks at a
point, the generated K's field of view, and the written scenes' promises checked against
the targets' outlines sampled in 3-D and projected point by point at both ends (low
resolution, no render check: cheap)."""

import tomllib

import numpy as np
import pytest
from brute_force import polygon_signed_gap, target_outlines_px
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import InvalidArgumentError, SceneError
from vs_mujoco.geometry.frames import make_transform
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.random_scenes import (
    END_SLACK,
    generated_intrinsics,
    look_at_rotation,
    random_scene,
    scene_draw,
    write_valid_scene,
)


@pytest.mark.parametrize("z,roll", [([0.3, -0.2, 1.0], 0.0), ([0.3, -0.2, 1.0], 0.7),
                                    ([0.0, 2.0, 0.0], -0.4)])
def test_look_at_rotation(z, roll):
    """A rotation (orthonormal, det 1) whose optical axis is z_axis; unrolled, its x axis is
    orthogonal to the frame's y (the frame's x where z is along y); the roll turns x and y
    about the optical axis by roll, counter-clockwise from x to y."""
    R = look_at_rotation(np.array(z), roll)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], np.array(z) / np.linalg.norm(z), atol=1e-12)
    R0 = look_at_rotation(np.array(z), 0.0)
    if z[0] or z[2]:
        assert abs(R0[1, 0]) < 1e-12  # x . e_y
    else:
        np.testing.assert_array_equal(R0[:, 0], [1.0, 0.0, 0.0])
    c, s = np.cos(roll), np.sin(roll)
    np.testing.assert_allclose(R[:, 0], c * R0[:, 0] + s * R0[:, 1], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], -s * R0[:, 0] + c * R0[:, 1], atol=1e-12)


def test_generated_intrinsics():
    """f = 0.62 W: a horizontal field of view of 2 atan(1 / 1.24) = 77.77 deg at any size;
    the principal point at the image centre (W - 1) / 2, (H - 1) / 2."""
    for W, H in ((160, 120), (320, 240), (800, 600)):
        K = generated_intrinsics((W, H))
        fov = 2 * np.degrees(np.arctan(W / 2 / K.fx))
        assert fov == pytest.approx(77.77, abs=0.01) and K.fy == K.fx
        assert (K.cx, K.cy, K.width, K.height) == ((W - 1) / 2, (H - 1) / 2, W, H)


def test_scene_draw_puts_the_camera_frame_targets_in_the_world():
    """The world targets seen back from the initial camera are the given ones; the desired
    displacement is the given T_cd as a rotation vector and translation."""
    T_wc = make_transform(Rotation.from_rotvec([0.2, -0.5, 1.0]).as_matrix(), [0.4, 0.1, 0.6])
    T_cd = make_transform(Rotation.from_rotvec([0.1, 0.3, -0.2]).as_matrix(), [0.05, 0, 0.1])
    t = [{"kind": "circle", "center": np.array([0.01, 0.02, 0.5]),
          "normal": np.array([0, 0, -1.0]), "radius": 0.05},
         {"kind": "sphere", "center": np.array([-0.05, 0, 0.45]), "radius": 0.03}]
    d = scene_draw(np.zeros(7), T_wc, t, T_cd)
    Ti = np.linalg.inv(T_wc)
    for src, w in zip(t, d["targets"], strict=True):
        np.testing.assert_allclose(Ti[:3, :3] @ w["center"] + Ti[:3, 3], src["center"],
                                   atol=1e-12)
        assert w["radius"] == src["radius"] and w["kind"] == src["kind"]
    np.testing.assert_allclose(Ti[:3, :3] @ d["targets"][0]["normal"], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(Rotation.from_rotvec(d["rotvec"]).as_matrix(), T_cd[:3, :3],
                               atol=1e-12)
    np.testing.assert_array_equal(d["translation"], T_cd[:3, 3])
    assert t[0]["center"][2] == 0.5  # the input unchanged


@pytest.mark.parametrize("kind", ["circles", "spheres"])
def test_a_random_scene_keeps_its_promises(kind, tmp_path):
    """A 160 x 120 scene of seed 3: written again byte for byte from the same seed; it
    loads and the arm reaches both views; the desired rotation is at most 60 deg and its
    translation 0.4 m (the defaults); at both ends every target's sampled outline is at
    least fov_margin_px + END_SLACK px inside the image the planner believes (the estimated
    K; 0.05 px for the inscribed polygon), and sphere images are apart."""
    p = random_scene(kind, 3, tmp_path / "a", resolution=(160, 120), render_check=False)
    again = random_scene(kind, 3, tmp_path / "b", resolution=(160, 120), render_check=False)
    assert p.name == f"{kind}_00003.toml" and p.read_bytes() == again.read_bytes()
    assert sorted(x.name for x in p.parent.iterdir()) == [p.name]
    scene = load_scene(p)
    views = resolve_views(scene)
    T = views.T_initial_desired
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(T[:3, :3]).as_rotvec())) <= 60.0
    assert np.linalg.norm(T[:3, 3]) <= 0.4
    assert len(scene.targets) == 3 if kind == "spheres" else 2 <= len(scene.targets) <= 3
    intr = scene.camera.intrinsics_estimate
    need = scene.planner.fov_margin_px + END_SLACK["px"] - 0.05
    for T_wc in (views.T_world_initial, views.T_world_desired):
        uv = target_outlines_px(scene.targets, T_wc, intr, n=400)
        for o in uv:
            m = min(np.min(o + 0.5), np.min([intr.width - 0.5, intr.height - 0.5] - o))
            assert m >= need, (m, need)
        if kind == "spheres":
            assert min(polygon_signed_gap(uv[i], uv[j]) for i in range(3) for j in range(i)) > 0
    other = random_scene(kind, 4, tmp_path / "a", resolution=(160, 120), render_check=False)
    assert other.read_bytes() != p.read_bytes()


def test_no_valid_draw_leaves_no_file(tmp_path):
    """A draw that always asks for another, or a check that always refuses: SceneError
    saying how many draws and what failed last, and no scene file left behind; a wrong
    kind is refused before any draw."""
    def refuse():
        raise SceneError("<random>", "desired", "no displacement within the angle bound")

    with pytest.raises(SceneError, match=r"no valid scene in 3 draws; last: .*angle bound"):
        write_valid_scene("x", "spheres", 0, tmp_path, (160, 120), 10.0, 3, refuse)
    with pytest.raises(SceneError, match=r"no valid scene in 1 draws; last: \['not mine'\]"):
        src = tmp_path / "src"
        good = random_scene("circles", 3, src, resolution=(160, 120), render_check=False)
        raw = tomllib.loads(good.read_text())
        d = raw["desired"]["displacement"]
        draw = {"q0": np.array(raw["robot"]["initial_q"]), "rotvec": np.array(
            d["rotation_vector"]), "translation": np.array(d["translation"]),
                "targets": [{k: (np.array(v) if isinstance(v, list) else v)
                             for k, v in t.items() if k in ("kind", "center", "radius",
                                                             "normal")}
                            for t in raw["targets"]]}
        write_valid_scene("y", "circles", 3, tmp_path, (160, 120), 10.0, 1, lambda: draw,
                          render_check=False, check=lambda s, v: ["not mine"])
    assert sorted(x.name for x in tmp_path.iterdir()) == ["src"]
    with pytest.raises(InvalidArgumentError, match="kind must be"):
        random_scene("cubes", 0, tmp_path / "c")
    assert not (tmp_path / "c").exists()
