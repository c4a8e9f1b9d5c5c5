"""Target colours: rendered as k c with one lighting factor k in the documented range, found
by the extraction, and sets the extraction cannot separate are refused with both named."""

import re

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.scene.colours import (
    LIGHT_FACTOR,
    RENDER_SCALE,
    box_probability,
    palette_conflict,
    pixel_box,
)

QUICK = (SCENES / "quick.toml").read_text()
#: orange, purple, spring green: no channel pattern of 0s and 1s
COLOURS = ([1, 0.5, 0], [0.5, 0, 1], [0, 1, 0.5])


@pytest.fixture(scope="module")
def coloured(tmp_path_factory):
    """The quick scene with three non-primary sphere colours, and a simulation of it."""
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.simulation import Simulation

    text = QUICK
    for old, new in zip(("[1, 0, 0]", "[0, 1, 0]", "[0, 0, 1]"), COLOURS, strict=True):
        text = text.replace(f"color = {old}", f"color = {new}")
    path = tmp_path_factory.mktemp("colours") / "coloured.toml"
    path.write_text(text)
    scene = load_scene(path)
    sim = Simulation(scene)
    yield sim, scene
    sim.close()


def test_pixels_are_the_colour_times_one_lighting_factor(coloured):
    """On every target pixel, the channels are one factor k times the colour (k the same
    for the three channels, to 8-bit rounding), k within LIGHT_FACTOR, and the pixels lie in
    the colour's box."""
    from vs_mujoco.geometry.targets import project_targets

    sim, scene = coloured
    img = sim.render_camera().astype(float)
    T = sim.camera_pose()
    ks = []
    for t in scene.targets:
        (p,) = project_targets([t], T)
        e = p.ellipse.to_pixels(scene.camera.intrinsics)
        # pixels well inside the analytic outline (scaled by 0.8 about its centre)
        import cv2

        c = np.array([e.xc, e.yc])
        poly = c + 0.8 * (e.boundary(200) - c)
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(mask, [np.round(poly).astype(np.int32)], 1)
        inside = mask > 0
        px = img[inside]
        assert len(px) > 30
        col = 255 * RENDER_SCALE * np.array(t.color)
        k = px[:, col > 0] / col[col > 0]  # (n, channels that are not 0)
        assert np.all(px[:, col == 0] == 0)
        # one factor for all channels: they differ by 8-bit rounding at most (0.5 level each)
        assert np.max(k.max(axis=1) - k.min(axis=1)) <= 1.0 / col[col > 0].min() + 1e-9
        ks.append(k.ravel())
        lo, hi = pixel_box(t.color)
        assert np.all((px >= lo) & (px <= hi))
    ks = np.concatenate(ks)
    assert LIGHT_FACTOR[0] - 0.02 <= ks.min() and ks.max() <= LIGHT_FACTOR[1] + 0.02
    assert ks.max() - ks.min() > 0.3  # the lighting does vary over a sphere


def test_non_primary_colours_are_extracted(coloured):
    """Each target found, its centroid within 0.3 px of the analytic projection."""
    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.perception.extraction import detect_targets

    sim, scene = coloured
    dets = detect_targets(sim.render_camera(), scene.targets)
    T = sim.camera_pose()
    for d, t in zip(dets, scene.targets, strict=True):
        assert d.ok, d
        (p,) = project_targets([t], T)
        e = p.ellipse.to_pixels(scene.camera.intrinsics)
        assert np.hypot(d.ellipse_px.xc - e.xc, d.ellipse_px.yc - e.yc) < 0.3


def test_palette_rules():
    primaries = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1]]
    assert palette_conflict(primaries + list(COLOURS)) is None
    assert palette_conflict([[1, 0, 0], [0.95, 0, 0]]) == (1, 0)
    assert palette_conflict([[1, 0, 0], [0.5, 0, 0]]) is None  # the lit ranges do not meet
    assert palette_conflict([[0.5, 0.5, 0.5]]) == (0, None)  # grey
    assert palette_conflict([[0.02, 0, 0]]) == (0, None)  # too dark: black is grey
    assert palette_conflict([[1, 0.9, 0.9]]) == (0, None)  # too pale
    # boxes written out for red: [0.42 * 255 * 1.35, 0.42 * 255 * 2.35] +- 3, zero elsewhere
    lo, hi = pixel_box([1, 0, 0])
    assert list(lo) == [141, 0, 0] and list(hi) == [255, 3, 3]


def test_twelve_default_colours_load(tmp_path):
    """Twelve spheres without colours, on a 4 x 3 grid 0.45 m in front of the quick scene's
    initial camera (centres from its forward kinematics), get twelve different colours, and
    the rendered image tells each apart: the pixels in each colour's box (cv2.inRange on the
    clean render) all lie on its own sphere's analytic image (its outline grown by 1.5 px),
    none on the floor, the arm or another sphere, and cover at least 60 % of that image; the
    extraction finds each sphere with its centroid within 0.3 px of the analytic one."""
    import cv2

    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.perception.extraction import detect_targets
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.simulation import Simulation

    quick = load_scene(SCENES / "quick.toml")
    T_wc = Kinematics(quick.camera.T_hand_camera).camera_pose(np.array(quick.initial_q))
    intr = quick.camera.intrinsics
    depth, radius = 0.45, 0.02
    centres = []
    for v in (50.0, 120.0, 190.0):
        for u in (45.0, 115.0, 205.0, 275.0):
            p_cam = depth * np.array([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])
            centres.append(T_wc[:3, :3] @ p_cam + T_wc[:3, 3])
    head = QUICK.split("[[targets]]")[0]
    tail = QUICK.split("[robot]")[1]
    ts = "".join(f'[[targets]]\nkind = "sphere"\nname = "s{i}"\n'
                 f"center = [{c[0]:.6f}, {c[1]:.6f}, {c[2]:.6f}]\nradius = {radius}\n"
                 for i, c in enumerate(centres))
    p = tmp_path / "twelve.toml"
    p.write_text(head + ts + "[robot]" + tail)
    scene = load_scene(p)
    assert len({t.color for t in scene.targets}) == 12
    sim = Simulation(scene)
    try:
        img = sim.render_camera()
        T = sim.camera_pose()
    finally:
        sim.close()
    np.testing.assert_allclose(T, T_wc, atol=1e-9)
    dets = detect_targets(img, scene.targets)
    for t, d in zip(scene.targets, dets, strict=True):
        (proj,) = project_targets([t], T)
        e = proj.ellipse.to_pixels(intr)
        c = np.array([e.xc, e.yc])
        a, b = e.semi_axes
        poly = c + (e.boundary(200) - c) * (1.0 + 1.5 / min(a, b))
        own = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(own, [np.round(poly).astype(np.int32)], 1)
        lo, hi = pixel_box(t.color)
        in_box = cv2.inRange(img, lo, hi) > 0
        assert np.all(own[in_box] == 1), (t.name, t.color, int(np.sum(in_box & (own == 0))))
        assert in_box.sum() >= 0.6 * np.pi * a * b, (t.name, int(in_box.sum()), np.pi * a * b)
        assert d.ok, (t.name, d)
        assert np.hypot(d.ellipse_px.xc - e.xc, d.ellipse_px.yc - e.yc) < 0.3, t.name


def test_close_colours_name_both(tmp_path, capsys):
    from vs_mujoco.cli.main import main

    p = tmp_path / "close.toml"
    p.write_text(re.sub(r"color = \[0, 0, 1\]", "color = [1, 0.03, 0]", QUICK))
    assert main(["model", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "targets[2].color" in err and "[1, 0.03, 0]" in err and "[1, 0, 0]" in err
    assert "'far'" in err and not (tmp_path / "o").exists()


def test_noise_conflict_probability_matches_sampled_noise():
    """The per-pixel probability the loader bounds, against noise drawn and rounded as the
    sensor does: a grey of 88 (two_circles' floor) in red's box widened for 14 grey levels."""
    box = pixel_box((1, 0, 0), 56)
    p = box_probability(np.full((1, 3), 88.0), box, 14.0)[0]
    rng = np.random.default_rng(1)
    x = np.clip(np.rint(88.0 + rng.normal(0, 14.0, (2_000_000, 3))), 0, 255)
    inside = np.all((x >= box[0]) & (x <= box[1]), axis=1).mean()
    assert 2e-4 < p < 1e-3  # the case that broke two_circles' desired view at 14 levels
    assert abs(inside - p) < 4 * np.sqrt(p / 2_000_000)
