"""Windowed renders of the hand camera: pixel for pixel the full frame's crop, the cost
model's choice, the full frame where the extraction needs it."""

import dataclasses

import numpy as np
import pytest

from vs_mujoco.perception.extraction import detect_targets
from vs_mujoco.servo.loop import next_windows
from vs_mujoco.sim.windowed import (
    RENDER_KINDS,
    anchored_area_px,
    choose_boxes,
    framebuffer_size,
    is_software_renderer,
    render_cost_px,
)

SHAPE = (600, 800, 3)


def _exact_sim(scene):
    """A simulation of ``scene`` whose windows are rendered by the exact route."""
    from vs_mujoco.sim.simulation import Simulation

    return Simulation(dataclasses.replace(scene, camera=dataclasses.replace(
        scene.camera, render_window="exact")))


@pytest.fixture(scope="module")
def exact_circles(circles_scene):
    with _exact_sim(circles_scene) as sim:
        yield sim, circles_scene


@pytest.fixture(scope="module")
def exact_spheres(spheres_scene):
    with _exact_sim(spheres_scene) as sim:
        yield sim, spheres_scene


@pytest.fixture(scope="module")
def exact_quick():
    from conftest import SCENES

    from vs_mujoco.scene.loader import load_scene

    scene = load_scene(SCENES / "quick.toml")
    with _exact_sim(scene) as sim:
        yield sim, scene


# -- the cost model's arithmetic ----------------------------------------------------------
def test_framebuffer_is_anchored_at_the_bottom_left_and_rounded_to_tiles():
    # x1 = 100 -> 128; H - y0 = 600 - 500 = 100 -> 128
    assert framebuffer_size((20, 500, 100, 560), SHAPE) == (128, 128)
    # a box at the top right needs the whole image: x1 = 800, H - y0 = 600 (capped, not 832)
    assert framebuffer_size((700, 0, 800, 40), SHAPE) == (800, 600)
    assert framebuffer_size((0, 536, 64, 600), SHAPE) == (64, 64)
    assert anchored_area_px((0, 536, 64, 600), SHAPE) == 64 * 64


def test_render_cost_is_calls_times_overhead_plus_anchored_areas():
    boxes = [(0, 536, 64, 600), (0, 0, 64, 64)]  # 64 x 64 and 64 x 600
    assert render_cost_px(boxes, SHAPE, 1000) == 2 * 1000 + 4096 + 38400


def test_far_apart_windows_are_rendered_each():
    """Top left and bottom right: the union is the whole image (80000 + 480000, no cheaper
    than the full frame), each alone 2 * 80000 + 64 * 600 + 800 * 64 = 249600."""
    a, b = (0, 0, 64, 64), (736, 536, 800, 600)
    assert choose_boxes([a, b], SHAPE, 80_000) == [a, b]
    # call overhead 300000: each alone 689600 < the union's 780000
    assert choose_boxes([a, b], SHAPE, 300_000) == [a, b]
    # call overhead 500000: each alone 1089600 > the union's 980000, which is the full
    # frame's cost: the full frame is chosen on a tie
    assert choose_boxes([a, b], SHAPE, 500_000) is None


def test_near_windows_share_their_union():
    """Two windows in one tile row: the union (0, 536, 200, 600) costs 80000 + 256 * 64, each
    alone 160000 + 64 * 64 + 256 * 64."""
    a, b = (0, 536, 60, 600), (140, 540, 200, 600)
    assert choose_boxes([a, b], SHAPE, 80_000) == [(0, 536, 200, 600)]
    # without a call overhead: each alone 4096 + 16384 > the union's 16384
    assert choose_boxes([a, b], SHAPE, 0) == [(0, 536, 200, 600)]


def test_each_alone_wins_without_overhead_where_the_union_is_larger():
    """(0, 536, 64, 600) and (700, 536, 800, 600): union 800 x 64 = 51200, each alone
    4096 + 51200: the union; (0, 0, 64, 64) and (736, 536, 800, 600): each alone 38400 + 51200
    < 480000 with no overhead."""
    assert choose_boxes([(0, 536, 64, 600), (700, 536, 800, 600)], SHAPE, 0) == [
        (0, 536, 800, 600)]
    assert choose_boxes([(0, 0, 64, 64), (736, 536, 800, 600)], SHAPE, 0) == [
        (0, 0, 64, 64), (736, 536, 800, 600)]


def test_shared_windows_count_once_and_large_windows_give_the_full_frame():
    w = (0, 536, 64, 600)
    assert choose_boxes([w, w, w], SHAPE, 80_000) == [w]
    assert choose_boxes([(10, 10, 790, 590)], SHAPE, 80_000) is None
    assert choose_boxes([], SHAPE) is None


def test_the_frustum_route_pays_for_its_box_and_each_geom_drawn():
    """Under "frustum" the area is the box's, rounded to tiles, wherever it lies: a 100 x 40
    box at the top right is 128 x 64 (the exact route's: 800 x 600); and each geom drawn
    costs ``geom_px``."""
    from vs_mujoco.sim.windowed import RenderCost, viewport_area_px

    top_right = (700, 0, 800, 40)
    assert viewport_area_px(top_right, SHAPE) == 128 * 64
    assert viewport_area_px((0, 0, 800, 600), SHAPE) == 800 * 600
    cost = RenderCost(call_px=1000, geom_px=500, route="frustum")
    assert render_cost_px([top_right, (0, 536, 64, 600)], SHAPE, cost, [2, 1]) == (
        2 * 1000 + 3 * 500 + 128 * 64 + 64 * 64)
    assert render_cost_px([top_right], SHAPE, RenderCost(1000, 500, "exact"), [1]) == (
        1000 + 500 + 800 * 600)


def test_the_geoms_drawn_decide_between_the_union_and_each_window():
    """Two windows 300 px apart on one tile row, each with its own sphere. Frustum route,
    call 10000, geom 50000: the union (704 x 64 after rounding: 45056 px) draws both spheres
    in one call, each alone (128 x 64 twice) one each: 10000 + 100000 + 45056 = 155056
    against 20000 + 100000 + 16384 = 136384, so each alone. When the union's call would draw
    only one of them (a geom count of 1), the union: 105056 < 136384."""
    from vs_mujoco.sim.windowed import RenderCost

    a, b = (0, 536, 100, 600), (600, 536, 700, 600)
    cost = RenderCost(call_px=10_000, geom_px=50_000, route="frustum")

    def both(box):
        return 1 if box in (a, b) else 2

    assert choose_boxes([a, b], SHAPE, cost, both) == [a, b]
    assert choose_boxes([a, b], SHAPE, cost, lambda box: 1) == [(0, 536, 700, 600)]
    # without the geom count the geoms cost nothing: 55056 for the union, 36384 each alone
    assert choose_boxes([a, b], SHAPE, cost) == [a, b]


def test_software_renderers_are_named():
    assert is_software_renderer({"renderer": "llvmpipe (LLVM 15.0.6, 256 bits)"})
    assert not is_software_renderer({"renderer": "NVIDIA H100 80GB HBM3/PCIe/SSE2"})
    assert not is_software_renderer({})


# -- the pixels ---------------------------------------------------------------------------
def _assert_boxes_equal_full(sim, boxes):
    full = sim.render_camera()
    img, n = sim.render_boxes(boxes)
    assert n == sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in boxes)
    for x0, y0, x1, y1 in boxes:
        np.testing.assert_array_equal(img[y0:y1, x0:x1], full[y0:y1, x0:x1])
    return full


def _run_frames(sim, scene, poses):
    """(q, the loop's search windows for it) along ``poses``, as the loop predicts them from
    the previous frame's detections."""
    colors = [t.color for t in scene.targets]
    out, prev, win = [], None, None
    for q in poses:
        sim.set_q(q)
        img = sim.render_camera()
        dets = detect_targets(img, scene.targets, windows=win)
        out.append((q, win))
        win = next_windows(prev, dets, img.shape, colors)
        prev = dets
    return out


@pytest.mark.parametrize("which", ["circles", "spheres"])
def test_windowed_frames_equal_the_full_frame_along_the_paper_scenes(which, exact_circles,
                                                                      exact_spheres,
                                                                      circle_poses,
                                                                      sphere_poses):
    """The poses between the views of each paper scene, with the windows the loop
    predicts from the previous pose: each rendered box equals the full frame's crop, bit for
    bit, and the detections in it are the full frame's."""
    sim, scene = exact_circles if which == "circles" else exact_spheres
    poses = circle_poses if which == "circles" else sphere_poses
    kinds = []
    for q, win in _run_frames(sim, scene, poses):
        sim.set_q(q)
        shot = sim.capture(win)
        full = sim.render_camera()
        for x0, y0, x1, y1 in shot.boxes:
            np.testing.assert_array_equal(shot.image[y0:y1, x0:x1], full[y0:y1, x0:x1])
        got = detect_targets(shot.image, scene.targets, windows=win, full_image=shot.full)
        assert got == detect_targets(full, scene.targets)
        kinds.append(shot.kind)
    print(which, {k: kinds.count(k) for k in RENDER_KINDS})
    assert kinds.count("windows") >= 20  # the windows were used, not the full frame
    sim.set_q(scene.initial_q)


def test_boxes_at_the_image_border_and_across_it(exact_spheres, sphere_poses):
    sim, scene = exact_spheres
    sim.set_q(sphere_poses[10])
    _assert_boxes_equal_full(sim, [(0, 0, 97, 61), (700, 530, 800, 600), (0, 300, 800, 600),
                                   (383, 0, 800, 1), (0, 599, 5, 600)])
    sim.set_q(scene.initial_q)


def _poses_with_the_arm_near_view(sim, seed, tries=300):
    """Random joint positions (set in ``sim``) where some link of the arm may be in view."""
    joints = sim.scene.robot.arm_joints
    lo, hi = sim.model.jnt_range[[sim.model.joint(n).id for n in joints]].T
    rng = np.random.default_rng(seed)
    for _ in range(tries):
        q = rng.uniform(lo, hi)
        sim.set_q(q)
        if sim.arm_may_be_in_view():
            yield q


def test_boxes_with_an_arm_link_in_view(exact_quick):
    """Random joints where a link of the arm shows (its box test keeps it in the render):
    boxes over the whole image, in tiles, equal the full frame."""
    sim, scene = exact_quick
    H, W = sim.sensor.render_intrinsics.height, sim.sensor.render_intrinsics.width
    tiles = [(x, y, min(x + 70, W), min(y + 50, H)) for x in range(0, W, 70)
             for y in range(0, H, 50)]
    seen = 0
    for _ in _poses_with_the_arm_near_view(sim, 3):
        full = _assert_boxes_equal_full(sim, tiles)
        seen += bool(np.any(full != full[0, 0]))
        if seen == 3:
            break
    assert seen == 3
    sim.set_q(scene.initial_q)


def test_multisampled_windows_equal_the_full_frame(spheres_scene, sphere_poses):
    from vs_mujoco.sim.simulation import Simulation

    sc = dataclasses.replace(spheres_scene, camera=dataclasses.replace(
        spheres_scene.camera, multisample=True, render_window="exact"))
    with Simulation(sc) as sim:
        sim.set_q(sphere_poses[20])
        _assert_boxes_equal_full(sim, [(120, 80, 420, 330), (500, 10, 790, 200)])


@pytest.mark.parametrize("camera", [{"blur_px": 1.0}, {"image_noise_sigma": 2.0},
                                    {"distortion": (-0.1, 0.0, 0.0, 0.0, 0.0)}])
def test_sensor_models_take_the_full_frame(spheres_scene, sphere_poses, camera):
    """Blur, pixel noise and lens distortion need the whole pinhole render: the frame is the
    full one, the same image as render_camera's (noise: same generator state)."""
    from vs_mujoco.sim.simulation import Simulation

    sc = dataclasses.replace(spheres_scene, camera=dataclasses.replace(spheres_scene.camera,
                                                                       **camera))
    with Simulation(sc) as a, Simulation(sc) as b:
        a.set_q(sphere_poses[5])
        b.set_q(sphere_poses[5])
        shot = a.capture([(100, 100, 300, 300)] * 3)
        assert shot.kind == "full" and not shot.boxes
        np.testing.assert_array_equal(shot.image, b.render_camera())


def test_a_target_out_of_its_window_is_found_by_the_full_frame(exact_spheres, sphere_poses):
    """Windows predicted at one pose, the image taken 20 poses later (the targets far from
    them): the whole-image search renders the full frame and gives the full frame's
    detections."""
    sim, scene = exact_spheres
    colors = [t.color for t in scene.targets]
    sim.set_q(sphere_poses[0])
    dets = detect_targets(sim.render_camera(), scene.targets)
    win = next_windows(None, dets, SHAPE, colors)
    assert win is not None
    sim.set_q(sphere_poses[25])
    shot = sim.capture(win)
    assert shot.kind == "windows"
    got = detect_targets(shot.image, scene.targets, windows=win, full_image=shot.full)
    assert shot.kind == "windows_then_full"
    assert RENDER_KINDS.index(shot.kind) == 2
    full = sim.render_camera()
    np.testing.assert_array_equal(shot.image, full)
    assert got == detect_targets(full, scene.targets)
    assert all(d.ok for d in got)
    sim.set_q(scene.initial_q)


def test_gl_strings_are_read(spheres_sim):
    sim, scene = spheres_sim
    s = sim.renderer_strings()
    assert set(s) == {"vendor", "renderer", "version", "window_route"}
    assert all(isinstance(v, str) and v for v in s.values())
    assert s["window_route"] == scene.camera.render_window


def test_the_video_camera_view_renders_the_simulation_frame(spheres_sim, sphere_poses):
    """The hand camera rendered from a copy of qpos by its own model (the video's full frames
    while the loop renders windows) equals the simulation's frame."""
    from vs_mujoco.sim.camera_view import CameraView

    sim, scene = spheres_sim
    view = CameraView(scene)
    try:
        for q in sphere_poses[::16]:
            sim.set_q(q)
            np.testing.assert_array_equal(view.render(sim.data.qpos.copy()), sim.render_camera())
    finally:
        view.close()
    sim.set_q(scene.initial_q)


def test_the_arm_is_left_out_of_boxes_it_cannot_reach(exact_quick):
    """Joints where a link may be in view: a box whose frustum holds none of the arm's
    bounding boxes renders without the arm, and every box still equals the full frame's
    crop (the tiles of test_boxes_with_an_arm_link_in_view); the frustum of the whole image
    is the box (0, 0, W, H)'s."""
    from vs_mujoco.sim.windowed import frustum_normals

    sim, scene = exact_quick
    intr = sim.sensor.render_intrinsics
    np.testing.assert_array_equal(frustum_normals(intr),
                                  frustum_normals(intr, box=(0, 0, intr.width, intr.height)))
    H, W = intr.height, intr.width
    tiles = [(x, y, min(x + 40, W), min(y + 40, H)) for x in range(0, W, 40)
             for y in range(0, H, 40)]
    culled = 0
    for _ in _poses_with_the_arm_near_view(sim, 5):
        left_out = [b for b in tiles if not sim.arm_may_be_in_view(b)]
        if left_out:
            full = sim.render_camera()
            for x0, y0, x1, y1 in left_out:  # one box a call: the arm is left out of each
                img, _ = sim.render_boxes([(x0, y0, x1, y1)])
                np.testing.assert_array_equal(img[y0:y1, x0:x1], full[y0:y1, x0:x1])
            culled += 1
        if culled == 3:
            break
    assert culled == 3
    sim.set_q(scene.initial_q)


# -- the narrowed-frustum route ------------------------------------------------------------
def _centroid_change_px(a, b):
    """The largest change [px] of a coordinate of two detections' ellipse centroids."""
    ea, eb = a.ellipse_px, b.ellipse_px
    return max(abs(ea.xc - eb.xc), abs(ea.yc - eb.yc))


@pytest.mark.parametrize("name", ["quick", "two_circles", "three_spheres"])
def test_frustum_windows_keep_the_detections_within_the_bound_on_every_run_frame(name):
    """A planned run of each paper scene with ``render_window = "frustum"``, replayed frame by
    frame: the frustum route's capture with the windows the loop predicts from the previous
    frame against the full frame's detections. Same statuses, and each ellipse's centroid
    within FRUSTUM_BOUND_PX; the run converges."""
    from conftest import SCENES

    from vs_mujoco.pipeline.run import run_pipeline
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.servo.records import Status
    from vs_mujoco.sim.simulation import Simulation
    from vs_mujoco.sim.windowed import FRUSTUM_BOUND_PX

    scene = load_scene(SCENES / f"{name}.toml")
    fr = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera,
                                                               render_window="frustum"))
    colors = [t.color for t in scene.targets]
    worst, windowed, differing = 0.0, 0, 0
    with Simulation(fr) as a, Simulation(scene) as b:
        result = run_pipeline(fr, sim=a)
        assert result.record.status == Status.CONVERGED, result.record.message
        kinds = result.loop.record["render_kind"]
        assert np.count_nonzero(kinds == RENDER_KINDS.index("windows")) > 0.8 * len(kinds)
        prev, win = None, None
        for q in result.loop.record["q"]:
            a.set_q(q)
            b.set_q(q)
            full = b.render_camera()
            ref = detect_targets(full, scene.targets, windows=win)
            shot = a.capture(win)
            got = detect_targets(shot.image, scene.targets, windows=win, full_image=shot.full)
            windowed += shot.kind == "windows"
            differing += sum(int(np.count_nonzero(np.any(
                shot.image[y0:y1, x0:x1] != full[y0:y1, x0:x1], axis=2)))
                for x0, y0, x1, y1 in shot.boxes)
            assert [d.status for d in got] == [d.status for d in ref]
            for g, r in zip(got, ref, strict=True):
                if r.ellipse_px is not None:
                    worst = max(worst, _centroid_change_px(g, r))
            win = next_windows(prev, ref, full.shape, colors)
            prev = ref
    print(name, f"{len(result.loop.record['q'])} frames, {windowed} windowed, {differing} "
          f"pixels differ, largest centroid change {worst:.4f} px")
    assert worst <= FRUSTUM_BOUND_PX
    assert windowed > 0.8 * len(result.loop.record["q"])


def _gl_window_x(cam, x_eye, z_eye, width):
    """Window x [px, continuous; pixel i covers [i, i + 1)] of an eye-frame point (GL: the
    camera looks along -z) through glFrustum(center -+ width, ...) and a viewport of
    ``width`` px."""
    left, right = cam.frustum_center - cam.frustum_width, cam.frustum_center + cam.frustum_width
    near = cam.frustum_near
    ndc = (2 * near / (right - left) * x_eye + (right + left) / (right - left) * z_eye) / -z_eye
    return (ndc + 1) / 2 * width


def _gl_window_y(cam, y_eye, z_eye, height):
    b, t, near = cam.frustum_bottom, cam.frustum_top, cam.frustum_near
    ndc = (2 * near / (t - b) * y_eye + (t + b) / (t - b) * z_eye) / -z_eye
    return (ndc + 1) / 2 * height


def test_a_narrowed_frustum_puts_each_point_at_its_pixel_in_the_box():
    """glFrustum's arithmetic written out: a point's window position through the frustum
    narrowed to a box, in a viewport of the box's size, is its full-image position less the
    box's corner (GL rows from the bottom: less H - y1)."""
    from types import SimpleNamespace

    from vs_mujoco.sim.windowed import narrow_frustum

    W, H = 800, 600
    whole = dict(frustum_center=-0.0006, frustum_width=0.0234, frustum_bottom=-0.0187,
                 frustum_top=0.0184, frustum_near=0.024)
    rng = np.random.default_rng(4)
    for box in [(0, 0, W, H), (37, 51, 411, 377), (700, 530, 800, 600), (0, 599, 5, 600)]:
        cam = SimpleNamespace(**whole)
        narrow_frustum(cam, box, (H, W))
        full = SimpleNamespace(**whole)
        x0, y0, x1, y1 = box
        for _ in range(20):
            z = -rng.uniform(0.2, 2.0)
            x, y = rng.uniform(-0.5, 0.5, 2) * -z
            assert _gl_window_x(cam, x, z, x1 - x0) == pytest.approx(
                _gl_window_x(full, x, z, W) - x0, abs=1e-9)
            assert _gl_window_y(cam, y, z, y1 - y0) == pytest.approx(
                _gl_window_y(full, y, z, H) - (H - y1), abs=1e-9)


def test_frustum_boxes_are_the_full_frame_but_for_single_edge_pixels(spheres_scene,
                                                                       sphere_poses):
    """The frustum route on boxes at the border, across it and inside, with the geoms each
    box cannot show left out: almost every pixel is the full frame's, and those that differ
    lie on an edge (a neighbour of another colour in the full frame)."""
    from vs_mujoco.sim.simulation import Simulation

    sc = dataclasses.replace(spheres_scene, camera=dataclasses.replace(
        spheres_scene.camera, render_window="frustum"))
    boxes = [(0, 0, 97, 61), (700, 530, 800, 600), (0, 300, 800, 600), (383, 0, 800, 1),
             (120, 80, 420, 330), (500, 10, 790, 200)]
    with Simulation(sc) as sim:
        for q in sphere_poses[::10]:
            sim.set_q(q)
            full = sim.render_camera()
            img, n = sim.render_boxes(boxes)
            assert n == sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in boxes)
            grey = full.astype(int).sum(axis=2)
            edge = np.zeros(grey.shape, bool)
            edge[1:] |= grey[1:] != grey[:-1]
            edge[:-1] |= grey[1:] != grey[:-1]
            edge[:, 1:] |= grey[:, 1:] != grey[:, :-1]
            edge[:, :-1] |= grey[:, 1:] != grey[:, :-1]
            for x0, y0, x1, y1 in boxes:
                diff = np.any(img[y0:y1, x0:x1] != full[y0:y1, x0:x1], axis=2)
                assert np.count_nonzero(diff) <= 1e-3 * diff.size + 2
                assert np.all(edge[y0:y1, x0:x1][diff])
