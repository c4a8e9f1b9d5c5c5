"""The sensor models (vs_mujoco.perception.sensor and the loop's latency and drops), each on its
own, on rendered images."""

from pathlib import Path

import numpy as np
import pytest

from vs_mujoco.exceptions import SceneError
from vs_mujoco.geometry.distortion import distort_normalised
from vs_mujoco.geometry.targets import project_targets
from vs_mujoco.perception.extraction import ExtractionOptions, detect_targets
from vs_mujoco.pipeline.run import believed_kinematics, run_pipeline
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import resolve_views

ROOT = Path(__file__).resolve().parents[2]
QUICK = (ROOT / "scenes" / "quick.toml").read_text()


def _quick(tmp_path: Path, camera: str = "", extra: str = "", name: str = "q") -> Path:
    """The quick scene with lines added to [camera] and tables appended."""
    p = tmp_path / f"{name}.toml"
    p.write_text(QUICK.replace("seed = 0\n", "seed = 0\n" + camera, 1) + extra)
    return p


# ---------------------------------------------------------------------------- pixel noise
def test_image_noise_has_the_set_sigma_and_leaves_the_features_alone(tmp_path, quick_sim):
    sim0, scene0 = quick_sim
    scene = load_scene(_quick(tmp_path, "image_noise_sigma = 5\n"))
    views = resolve_views(scene0)
    sim0.set_q(views.q_initial)
    clean = sim0.render_camera().astype(float)
    with Simulation(scene) as sim:
        sim.set_q(views.q_initial)
        noisy = [sim.render_camera().astype(float) for _ in range(2)]
        opts = sim.extraction_options
    mid = (clean > 25) & (clean < 230)  # no clipping at 0 or 255
    d = noisy[0] - clean
    assert abs(np.std(d[mid]) - 5.0) < 0.1 and abs(np.mean(d[mid])) < 0.1
    assert not np.array_equal(noisy[0], noisy[1])  # new noise each frame
    # the widened colour boxes find the same targets, at the same place
    a = detect_targets(clean.astype(np.uint8), scene.targets)
    b = detect_targets(noisy[0].astype(np.uint8), scene.targets, options=opts)
    for da, db in zip(a, b, strict=True):
        assert db.ok
        assert abs(da.ellipse_px.xc - db.ellipse_px.xc) < 0.2
        assert abs(da.ellipse_px.yc - db.ellipse_px.yc) < 0.2
    # without the widening the noise breaks the colour masks apart
    c = detect_targets(noisy[0].astype(np.uint8), scene.targets)
    assert sum(dc.area_px for dc in c) < 0.9 * sum(da.area_px for da in a)


def test_at_the_largest_accepted_noise_the_paper_scene_extracts_as_clean(circles_sim,
                                                                          tmp_path):
    from vs_mujoco.scene.colours import noise_box_margin, noise_conflict

    sim0, scene0 = circles_sim
    colours = [t.color for t in scene0.targets]
    assert noise_conflict(colours, 10.0, noise_box_margin(10.0)) is None
    assert noise_conflict(colours, 10.5, noise_box_margin(10.5)) is not None
    p = tmp_path / "c.toml"
    p.write_text(scene0.path.read_text().replace("seed = 0\n", "seed = 0\nimage_noise_sigma = 10\n",
                                                 1))
    scene = load_scene(p)
    views = resolve_views(scene0)
    for q in (views.q_initial, views.q_desired):
        sim0.set_q(q)
        clean = detect_targets(sim0.render_camera(), scene0.targets)
        with Simulation(scene) as sim:
            sim.set_q(q)
            noisy = detect_targets(sim.render_camera(), scene.targets,
                                   options=sim.extraction_options)
        for a, b in zip(clean, noisy, strict=True):
            assert a.status == b.status == "ok"
            assert abs(a.ellipse_px.xc - b.ellipse_px.xc) < 0.05
            assert abs(a.ellipse_px.yc - b.ellipse_px.yc) < 0.05


def test_noise_too_strong_for_the_colours_is_refused_at_load(tmp_path):
    p = tmp_path / "s.toml"
    text = QUICK.replace("seed = 0\n", "seed = 0\nimage_noise_sigma = 30\n", 1)
    p.write_text(text)
    with pytest.raises(SceneError, match="image_noise_sigma") as e:
        load_scene(p)
    assert "colour" in str(e.value)


def test_blur_has_the_set_sigma_in_pixels(tmp_path, quick_sim):
    """The blurred render is the clean one convolved with a Gaussian of std blur_px: of
    scipy's Gaussian filters (an independent implementation), the best match has that
    sigma."""
    from scipy.ndimage import gaussian_filter

    sim0, scene0 = quick_sim
    views = resolve_views(scene0)
    sim0.set_q(views.q_initial)
    clean = sim0.render_camera().astype(float)
    scene = load_scene(_quick(tmp_path, "blur_px = 1.2\n"))
    with Simulation(scene) as sim:
        sim.set_q(views.q_initial)
        blurred = sim.render_camera().astype(float)
    sigmas = np.arange(0.8, 1.61, 0.05)
    inner = (slice(8, -8), slice(8, -8))  # away from the border handling
    cost = [np.mean((gaussian_filter(clean, (s, s, 0), mode="nearest") - blurred)[inner] ** 2)
            for s in sigmas]
    assert abs(sigmas[int(np.argmin(cost))] - 1.2) < 0.06
    assert min(cost) < 0.3  # grey levels^2: the 8-bit rounding


@pytest.mark.parametrize("blur", [0.8, 1.4])
def test_blurred_targets_are_fitted_at_half_contrast(circles_sim, tmp_path, blur):
    """The paper's intersecting rings, blurred: the half-contrast masks fit each ring's
    analytic ellipse (true K) to 0.3 px; the colour boxes alone erode the blurred rings and
    lose them (occluded) or fit them pixels off."""
    from vs_mujoco.perception.extraction import ExtractionOptions

    sim0, scene0 = circles_sim
    p = tmp_path / "b.toml"
    p.write_text(scene0.path.read_text().replace("seed = 0\n", f"seed = 0\nblur_px = {blur}\n",
                                                 1))
    scene = load_scene(p)
    intr = scene.camera.intrinsics
    views = resolve_views(scene0)
    with Simulation(scene) as sim:
        for q in (views.q_initial, views.q_desired):
            sim.set_q(q)
            img = sim.render_camera()
            projs = project_targets(scene.targets, sim.camera_pose())
            aware = detect_targets(img, scene.targets, options=sim.extraction_options)
            boxes = detect_targets(img, scene.targets, options=ExtractionOptions())
            worst_box = 0.0
            for pj, a, b in zip(projs, aware, boxes, strict=True):
                e = pj.ellipse.to_pixels(intr)
                true = np.array([e.xc, e.yc, np.sqrt(e.mu20), np.sqrt(e.mu02)])
                f = a.ellipse_px
                assert a.ok
                assert np.abs([f.xc, f.yc, np.sqrt(f.mu20), np.sqrt(f.mu02)] - true).max() < 0.3
                g = b.ellipse_px
                worst_box = max(worst_box, np.inf if not b.ok else np.abs(
                    [g.xc, g.yc, np.sqrt(g.mu20), np.sqrt(g.mu02)] - true).max())
            assert worst_box > 1.0


def test_a_thin_ring_blurred_below_its_colour_is_still_found(tmp_path):
    """A rotation-family circle scene at 320 x 240 (ring bands about 2 px wide): at 1 px of
    blur no pixel keeps the ring's full colour, and the colour boxes find nothing; the faint
    hue seeds the ring, fitted to 0.3 px of its analytic ellipse."""
    from vs_mujoco.perception.extraction import ExtractionOptions

    # rotation_circles_09000 as the rotation family built it before its ends had to leave
    # the avoidance region (the study's scene; the seed now builds another one)
    base = (Path(__file__).parents[1] / "data" / "thin_rings.toml").read_text()
    p = tmp_path / "b.toml"
    p.write_text(base.replace("[camera]\n", "[camera]\nblur_px = 1.0\n", 1))
    scene = load_scene(p)
    intr = scene.camera.intrinsics
    with Simulation(scene) as sim:
        sim.set_q(resolve_views(scene).q_initial)
        img = sim.render_camera()
        projs = project_targets(scene.targets, sim.camera_pose())
        aware = detect_targets(img, scene.targets, options=sim.extraction_options)
        boxes = detect_targets(img, scene.targets, options=ExtractionOptions())
    assert any(b.status == "not_visible" for b in boxes)
    for pj, a in zip(projs, aware, strict=True):
        e, f = pj.ellipse.to_pixels(intr), a.ellipse_px
        assert a.ok
        assert np.abs(np.array([f.xc - e.xc, f.yc - e.yc, np.sqrt(f.mu20) - np.sqrt(e.mu20),
                                np.sqrt(f.mu02) - np.sqrt(e.mu02)])).max() < 0.3


# ---------------------------------------------------------------------------- distortion
#: k1, k2, p1, p2, k3 of a moderate barrel lens
BARREL = [-0.25, 0.06, 0.002, -0.001, 0.0]


def _line_scene(tmp_path: Path, camera: str) -> Path:
    """Seven small spheres on a straight line across the top of the quick scene's initial
    view (640 x 480), 0.5 m ahead."""
    scene = load_scene(ROOT / "scenes" / "quick.toml")
    T = Kinematics(scene.camera.T_hand_camera).camera_pose(scene.initial_q)
    z = 0.5
    pts = [T[:3, :3] @ np.array([x * z, -0.38 * z, z]) + T[:3, 3]
           for x in np.linspace(-0.58, 0.58, 7)]
    targets = "".join(f"""
[[targets]]
kind = "sphere"
name = "s{i}"
center = [{p[0]:.6f}, {p[1]:.6f}, {p[2]:.6f}]
radius = 0.012
""" for i, p in enumerate(pts))
    text = f"""name = "line"
[camera]
resolution = [640, 480]
intrinsics = [[330, 0, 319.5], [0, 330, 239.5], [0, 0, 1]]
{camera}
{targets}
[robot]
initial_q = {[float(v) for v in scene.initial_q]}
[desired]
displacement = {{ rotation_vector = [0, 0, 0.01], translation = [0, 0, 0.005] }}
"""
    p = tmp_path / "line.toml"
    p.write_text(text)
    return p


def _sagitta(pts: np.ndarray) -> np.ndarray:
    """Signed distance (px) of each point from the line through the first and last."""
    a, b = pts[0], pts[-1]
    n = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    return (pts - a) @ n


def _render_line(path: Path, *options: ExtractionOptions | None):
    """The line scene's initial image: (scene, analytic projections, detections with the
    simulation's extraction options, then with each of ``options``)."""
    scene = load_scene(path)
    with Simulation(scene) as sim:
        sim.set_q(resolve_views(scene).q_initial)
        img = sim.render_camera()
        projs = project_targets(scene.targets, sim.camera_pose())
        dets = [detect_targets(img, scene.targets, options=o or sim.extraction_options)
                for o in (None, *options)]
    return scene, projs, dets


def test_distortion_bends_a_straight_line_by_the_expected_amount(tmp_path):
    """The centres of spheres on a 3-D line project on a straight image line through the
    pinhole; through the barrel lens they bend by what OpenCV's model predicts (their
    analytic pinhole centres, distorted)."""
    scene, projs, (dets,) = _render_line(_line_scene(
        tmp_path, f"distortion = {BARREL}\ndistortion_estimate = [0, 0, 0, 0, 0]"))
    intr = scene.camera.intrinsics
    assert all(d.ok for d in dets)
    pin = np.array([[p.ellipse.to_pixels(intr).xc, p.ellipse.to_pixels(intr).yc]
                    for p in projs])
    seen = np.array([[d.ellipse_px.xc, d.ellipse_px.yc] for d in dets])
    expected = intr.normalised_to_pixels(distort_normalised(intr.pixels_to_normalised(pin),
                                                            BARREL))
    assert np.abs(_sagitta(pin)).max() < 0.05  # straight through the pinhole
    sag = _sagitta(seen)
    assert np.abs(sag).max() > 8.0  # visibly bent...
    # ... by the model's amount (a sphere's image centroid under distortion is not exactly
    # the distorted centroid: 0.3 px)
    np.testing.assert_allclose(sag, _sagitta(expected), atol=0.3)


def test_undistorted_edge_points_fit_the_true_ellipse(tmp_path):
    """With the right distortion estimate, the ellipses fitted to undistorted edge points
    are the analytic pinhole ones to 0.2 px; with none, they are off by pixels."""
    scene, projs, (right, none) = _render_line(_line_scene(tmp_path, f"distortion = {BARREL}"),
                                               ExtractionOptions())
    intr = scene.camera.intrinsics
    worst_right = worst_none = 0.0
    for p, a, b in zip(projs, right, none, strict=True):
        e = p.ellipse.to_pixels(intr)
        true = np.array([e.xc, e.yc, np.sqrt(e.mu20), np.sqrt(e.mu02)])
        for d, acc in ((a, "right"), (b, "none")):
            f = d.ellipse_px
            err = np.abs(np.array([f.xc, f.yc, np.sqrt(f.mu20), np.sqrt(f.mu02)]) - true).max()
            if acc == "right":
                worst_right = max(worst_right, err)
            else:
                worst_none = max(worst_none, err)
    assert worst_right <= 0.2
    assert worst_none > 5.0


def test_distortion_supersample_sets_the_pinhole_render(tmp_path):
    from vs_mujoco.perception.sensor import render_intrinsics

    cams = [load_scene(_quick(tmp_path, f"distortion = {BARREL}\n"
                                        f"distortion_supersample = {k}\n", name=f"s{k}")).camera
            for k in (1, 3)]
    r1, r3 = (render_intrinsics(c) for c in cams)
    assert (r3.width, r3.height) == (3 * r1.width, 3 * r1.height)
    assert r3.fx == 3 * r1.fx and r3.cx == 3 * (r1.cx + 0.5) - 0.5
    with pytest.raises(SceneError, match="distortion_supersample"):
        load_scene(_quick(tmp_path, "distortion_supersample = 5\n", name="bad"))


def test_a_distortion_that_folds_over_is_refused(tmp_path):
    p = _quick(tmp_path, "distortion = [-2.5, 0, 0, 0, 0]\n")
    with pytest.raises(SceneError, match="camera.distortion") as e:
        load_scene(p)
    assert "folds over" in str(e.value)


# ---------------------------------------------------------------------- latency and drops
@pytest.fixture(scope="module")
def latency_run(tmp_path_factory):
    path = _quick(tmp_path_factory.mktemp("lat"), "latency_frames = 3\n").read_text()
    path = path.replace("feature_noise_px = 0.3", "feature_noise_px = 0.0")
    p = tmp_path_factory.mktemp("lat2") / "lat.toml"
    p.write_text(path)
    return run_pipeline(load_scene(p), strategy="planned")


def test_latency_delays_the_features_by_exactly_the_set_frames(latency_run):
    r = latency_run.loop.record
    n = len(r["t"])
    assert latency_run.record.status == "converged"
    np.testing.assert_array_equal(r["capture_frame"][:3], -1)
    np.testing.assert_array_equal(r["capture_frame"][3:], np.arange(n - 3))
    # the features the law used at frame k are those of the image of frame k - 3 (here the
    # analytic ones of that frame's true pose, to the extraction's accuracy; K differs from
    # the estimate the measured ones are normalised with, so compare the true-K pixels)
    m, t = r["features_measured_px"], r["features_true_px"]
    moving = np.flatnonzero(np.linalg.norm(np.diff(t, axis=0), axis=1) > 0.5) + 1
    moving = moving[(moving >= 4) & (moving < n - 4)]
    assert len(moving) > 10
    lag_err = {lag: np.nanmedian(np.abs(m[moving] - t[moving - lag])) for lag in range(6)}
    assert min(lag_err, key=lag_err.get) == 3
    # until the first image arrives the camera is commanded no twist (the null-space motion
    # of the joint command goes on): the camera stays where it was
    np.testing.assert_array_equal(r["twist"][:3], 0.0)
    T = r["T_world_camera"]
    assert np.linalg.norm(T[3, :3, 3] - T[0, :3, 3]) < 1e-3
    assert np.linalg.norm(T[min(n - 1, 20), :3, 3] - T[0, :3, 3]) > 5e-3  # then it moves


def test_dropped_frames_hold_the_previous_twist(tmp_path):
    scene = load_scene(_quick(tmp_path, "drop_probability = 0.3\n"))
    res = run_pipeline(scene, strategy="planned")
    r = res.loop.record
    running = ~r["braking"]
    dropped = (r["capture_frame"] == -1) & running
    frac = dropped[1:].mean()
    n = running[1:].sum()
    assert abs(frac - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)
    k = np.flatnonzero(dropped[1:]) + 1
    np.testing.assert_array_equal(r["twist"][k], r["twist"][k - 1])
    assert res.record.status == "converged"


# ---------------------------------------------------------------------------- hand-eye
def test_hand_eye_error_is_what_the_controller_believes(tmp_path):
    scene = load_scene(_quick(tmp_path, "hand_eye_error = { rotation_vector = [0.05, 0, 0], "
                                        "translation = [0.01, 0, 0] }\n"))
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    kb, vb = believed_kinematics(scene, kin, views)
    q = views.q_initial
    # the believed camera is the true one moved by the error, in the true camera's frame
    rel = np.linalg.inv(kin.camera_pose(q)) @ kb.camera_pose(q)
    np.testing.assert_allclose(rel[:3, 3], [0.01, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.arccos(np.clip((np.trace(rel[:3, :3]) - 1) / 2, -1, 1)), 0.05,
                               atol=1e-9)
    np.testing.assert_allclose(vb.T_world_initial, kb.camera_pose(q))
    assert not np.allclose(kb.camera_jacobian(q), kin.camera_jacobian(q))
    # the desired view is the scene's, reached with the true hand-eye pose
    np.testing.assert_allclose(vb.q_desired, views.q_desired)
    res = run_pipeline(scene, strategy="planned", kin=kin, views=views)
    assert res.record.status == "converged"


# ---------------------------------------------------------------------- desired averaging
def test_desired_frames_average_the_desired_view(tmp_path):
    """The desired features are the mean of ``camera.desired_frames`` measurements, each with
    its own uniform noise on [-1, 1] px (std 1/sqrt(3) = 0.577 px) on every feature's pixel
    length, so their error falls as 1/sqrt(frames): an RMS error of 0.577 px from one frame
    and a ratio of 1/4 for 16 frames against one (5 frames: 0.447).

    Measured on the quick scene's 9 features in pixel lengths (the noise's own units) against
    the noiseless measurement, over 24 seeds: M = 216 draws per count. The RMS of M draws has
    a relative standard deviation of sqrt(var(d^2) / E[d^2]^2 / M) / 2: 0.030 for one frame
    (a uniform d: var(d^2) / E[d^2]^2 = 4/5), 0.047 for 16 (nearly Gaussian: 2 - 0.075), so
    the ratio's is 0.056. The bounds are 4 of those: one frame's RMS 0.577 (1 +- 0.12), the
    ratio 0.25 (1 +- 0.22), i.e. 0.195-0.305, which 5 frames' 0.447 fails. (Measured:
    0.592 px and 0.243.)"""
    from vs_mujoco.pipeline.estimate import estimate_scene

    seeds = 24
    errs, draws = {}, {}
    for n in (1, 16):
        scene = load_scene(_quick(tmp_path, f"desired_frames = {n}\n", name=f"d{n}"))
        views = resolve_views(scene)
        intr = scene.camera.intrinsics_estimate
        with Simulation(scene) as sim:
            clean = estimate_scene(scene, sim, views, noise_px=0.0, seed=0)
            layout = clean.layout

            def lengths(s, layout=layout, intr=intr):
                return layout.pixel_lengths(layout.to_pixels(s, intr))

            dev = np.array([lengths(estimate_scene(scene, sim, views, noise_px=1.0,
                                                   seed=seed).s_desired)
                            - lengths(clean.s_desired) for seed in range(seeds)])
        errs[n], draws[n] = np.sqrt(np.mean(np.square(dev))), dev.size
    assert draws[1] == draws[16] == 216
    rel = {1: np.sqrt(0.8 / 216) / 2, 16: np.sqrt((2 - 0.075) / 216) / 2}
    assert abs(errs[1] / np.sqrt(1 / 3) - 1) < 4 * rel[1], errs[1]
    sigma = np.hypot(rel[1], rel[16])
    assert abs(errs[16] / errs[1] / 0.25 - 1) < 4 * sigma, errs[16] / errs[1]
