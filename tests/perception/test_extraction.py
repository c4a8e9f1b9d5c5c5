"""Extraction from rendered images vs the analytic projection through the true K."""

import numpy as np
import pytest

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.features import feature_values
from vs_mujoco.geometry.targets import project_targets
from vs_mujoco.perception.cracks import ellipse_from_cv
from vs_mujoco.perception.extraction import (
    STATUS_CUT,
    STATUS_NOT_VISIBLE,
    STATUS_OCCLUDED,
    STATUS_OK,
    detect_targets,
    search_window,
    search_windows,
)
from vs_mujoco.perception.masks import colour_masks


def test_opencv_rotated_rect_convention():
    """cv2.fitEllipseDirect on exact points of a known ellipse: full axes, angle in degrees."""
    import cv2

    from vs_mujoco.geometry.projection import Ellipse

    for ang in (0.0, 0.3, 1.2, -0.7, 1.5707):
        e = Ellipse.from_axes(300.0, 200.0, 80.0, 30.0, ang, "px")
        box = cv2.fitEllipseDirect(e.boundary(400).astype(np.float32))
        f = ellipse_from_cv(box)
        np.testing.assert_allclose([f.xc, f.yc, f.mu20, f.mu11, f.mu02],
                                   [e.xc, e.yc, e.mu20, e.mu11, e.mu02], rtol=1e-4, atol=1e-2)


def _errors(sim_ctx, scene, poses):
    """Centroid, extremes and 1/m00 errors of extraction vs analytic (true K) over poses."""
    sim, intr = sim_ctx, scene.camera.intrinsics
    cen, ext, area = [], [], []
    for q in poses:
        sim.set_q(q)
        dets = detect_targets(sim.render_camera(), scene.targets)
        projs = project_targets(scene.targets, sim.camera_pose())
        for d, p in zip(dets, projs, strict=True):
            assert d.status == STATUS_OK, d
            e_true = p.ellipse.to_pixels(intr)
            e = d.ellipse_px
            cen.append(np.hypot(e.xc - e_true.xc, e.yc - e_true.yc))
            ext.append(np.abs(np.subtract(e.extremes, e_true.extremes)).max())
            area.append(abs(e_true.m00 / e.m00 - 1.0))
    return np.array(cen), np.array(ext), np.array(area)


def _circle_errors(sim, scene, poses):
    """Errors over the detections reported ok (a flagged detection is never used)."""
    intr = scene.camera.intrinsics
    cen, ext, n_ok, n = [], [], 0, 0
    for q in poses:
        sim.set_q(q)
        dets = detect_targets(sim.render_camera(), scene.targets)
        projs = project_targets(scene.targets, sim.camera_pose())
        for d, p in zip(dets, projs, strict=True):
            n += 1
            if d.status != STATUS_OK:
                continue
            n_ok += 1
            e_true, e = p.ellipse.to_pixels(intr), d.ellipse_px
            cen.append(np.hypot(e.xc - e_true.xc, e.yc - e_true.yc))
            ext.append(np.abs(np.subtract(e.extremes, e_true.extremes)).max())
    return np.array(cen), np.array(ext), n_ok / n


def test_rendered_circles_typical_accuracy(circles_sim, circle_poses):
    """Two mutually occluding rings: 90 % of ok detections within 0.3 px (centroid) and 0.5 px
    (extremes); at least 90 % of detections are ok."""
    sim, scene = circles_sim
    cen, ext, ok_share = _circle_errors(sim, scene, circle_poses)
    assert ok_share >= 0.9
    assert np.percentile(cen, 90) <= 0.3 and np.percentile(ext, 90) <= 0.5


def test_rendered_circles_worst_case(circles_sim, circle_poses):
    """Worst case over 50 poses: centroid <= 0.3 px, extremes <= 0.5 px (issue 3: with heavy
    mutual occlusion, a ring's outline hidden just behind the other ring's inner edge)."""
    sim, scene = circles_sim
    cen, ext, _ = _circle_errors(sim, scene, circle_poses)
    assert cen.max() <= 0.3 and ext.max() <= 0.5, (cen.max(), ext.max())


def test_rendered_spheres_match_analytic(spheres_sim, sphere_poses):
    """Spheres: centroid <= 0.3 px, extremes <= 0.5 px, 1/m00 within 1 % (worst case)."""
    sim, scene = spheres_sim
    cen, ext, area = _errors(sim, scene, sphere_poses)
    assert cen.max() <= 0.3, (np.median(cen), cen.max())
    assert ext.max() <= 0.5, (np.median(ext), ext.max())
    assert area.max() <= 0.01, (np.median(area), area.max())


def test_circle_features_from_image_use_the_estimated_K(circles_sim):
    """Features are normalised through the estimated K: they differ from the true-K ones by the
    calibration error, not by extraction error."""
    from vs_mujoco.perception.extraction import measured_features
    from vs_mujoco.scene.settings import default_layout

    sim, scene = circles_sim
    sim.set_q(scene.initial_q)
    dets = detect_targets(sim.render_camera(), scene.targets)
    layout = default_layout(scene.targets)
    s_est = measured_features(dets, layout, scene.camera.intrinsics_estimate)
    s_true = measured_features(dets, layout, scene.camera.intrinsics)
    projs = project_targets(scene.targets, sim.camera_pose())
    s_ref = np.concatenate([feature_values(p, "circle") for p in projs])
    err_true = layout.pixel_error(s_true, s_ref, scene.camera.intrinsics)
    assert np.abs(err_true).max() < 0.5
    assert np.abs(s_est - s_true).max() > 1e-3  # the calibration error shows


def test_statuses_not_visible_cut_occluded(spheres_sim):
    """Blank image -> not visible; a sphere over the border -> cut; overlapping -> occluded."""
    import cv2

    sim, scene = spheres_sim
    img = np.full((600, 800, 3), 100, np.uint8)
    dets = detect_targets(img, scene.targets)
    assert all(d.status == STATUS_NOT_VISIBLE and d.ellipse_px is None for d in dets)
    colors = [tuple(int(255 * c) for c in t.color) for t in scene.targets]
    cv2.circle(img, (10, 300), 40, colors[0], -1)  # over the left border
    cv2.circle(img, (400, 300), 40, colors[1], -1)
    cv2.circle(img, (450, 300), 40, colors[2], -1)  # drawn over target 1
    dets = detect_targets(img, scene.targets)
    assert dets[0].status == STATUS_CUT
    assert dets[1].status == STATUS_OCCLUDED
    assert dets[2].status == STATUS_OCCLUDED
    # border points are not used: the cut disc's fit is still close to the true circle
    e = dets[0].ellipse_px
    assert abs(e.xc - 10) < 1.0 and abs(e.semi_axes[0] - 40) < 1.0


def _paint(img, e, colour, hole=0.0):
    """Paint the pixels whose centres lie in ellipse e (px) and outside e scaled by ``hole``."""
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]].astype(float)
    Minv = np.linalg.inv(e.shape_matrix)
    dx, dy = xx - e.xc, yy - e.yc
    q = Minv[0, 0] * dx * dx + 2 * Minv[0, 1] * dx * dy + Minv[1, 1] * dy * dy
    img[(q <= 1.0) & (q > hole * hole)] = colour


def test_ring_outline_hidden_behind_another_rings_inner_edge(circles_scene):
    """Ring b behind ring a, its outline hidden within a pixel of a's inner edge along an arc:
    the cracks on a's inner edge are not taken for b's outline (they once pulled b's fit by
    6-7 px while it was flagged ok)."""
    from vs_mujoco.geometry.projection import Ellipse

    colours = [tuple(int(255 * c) for c in t.color) for t in circles_scene.targets]
    a = Ellipse.from_axes(400.0, 300.0, 100.0, 70.0, 0.4)
    for b in (Ellipse.from_axes(453.4, 302.9, 63.7, 34.1, -1.23),
              Ellipse.from_axes(359.0, 299.0, 68.9, 56.0, -0.91),
              Ellipse.from_axes(376.5, 306.9, 79.1, 66.2, -0.89)):
        img = np.full((600, 800, 3), 100, np.uint8)
        _paint(img, b, colours[1], hole=0.8)
        _paint(img, a, colours[0], hole=0.8)
        dets = detect_targets(img, circles_scene.targets)
        for d, e in zip(dets, (a, b), strict=True):
            assert d.status == STATUS_OK, d
            err = np.abs(np.subtract(d.ellipse_px.extremes, e.extremes)).max()
            assert err <= 0.3, (d.name, err)


def test_areas_and_border_match_full_image_labels(spheres_scene):
    """The work is done in crops: areas and border contacts are those of the full-image
    labels, also for targets on the image border and corner."""
    from vs_mujoco.geometry.projection import Ellipse

    targets = spheres_scene.targets
    colours = [tuple(int(255 * c) for c in t.color) for t in targets]
    img = np.full((600, 800, 3), 100, np.uint8)
    _paint(img, Ellipse.from_axes(790.0, 595.0, 30.0, 20.0, 0.3), colours[0])
    _paint(img, Ellipse.from_axes(300.0, 8.0, 25.0, 25.0, 0.0), colours[1])
    _paint(img, Ellipse.from_axes(100.0, 400.0, 40.0, 30.0, 1.0), colours[2])
    labels = colour_masks(img, [t.color for t in targets])
    dets = detect_targets(img, targets)
    assert [d.area_px for d in dets] == [int(np.count_nonzero(labels == i))
                                        for i in range(len(targets))]
    assert [d.status for d in dets] == [STATUS_CUT, STATUS_CUT, STATUS_OK]
    assert [d.touches_border for d in dets] == [True, True, False]


def _same(a, b):
    """Two detection lists are the same result (statuses, ellipses, counts)."""
    assert [d.status for d in a] == [d.status for d in b]
    for x, y in zip(a, b, strict=True):
        assert (x.area_px, x.n_edge_points, x.touches_border) == \
            (y.area_px, y.n_edge_points, y.touches_border)
        assert x.occluded_fraction == y.occluded_fraction
        if x.ellipse_px is None or y.ellipse_px is None:
            assert x.ellipse_px is None and y.ellipse_px is None
        else:
            assert x.ellipse_px.to_dict() == y.ellipse_px.to_dict()


@pytest.mark.parametrize("which", ["circles", "spheres"])
@pytest.mark.parametrize("per_target", [False, True])
def test_search_window_gives_the_whole_images_result(which, per_target, circles_sim,
                                                     spheres_sim):
    """Frames along a path between the views, each searched in the window predicted from
    the previous frame (one for all targets, or one per target; a tight margin, so that some
    frames need the fallback): every result equals the whole image's, and the windows were
    smaller than the image (per target: together no larger than the one for all, smaller on
    the spheres)."""
    sim, scene = circles_sim if which == "circles" else spheres_sim
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views

    v = resolve_views(scene, Kinematics(scene.camera.T_hand_camera))
    prev, areas = None, []
    colors = [t.color for t in scene.targets]
    for margin in (1.0, 12.0):
        for a in np.linspace(0.0, 1.0, 25):
            sim.set_q((1 - a) * v.q_initial + a * v.q_desired)
            img = sim.render_camera()
            full = detect_targets(img, scene.targets)
            wins = None if prev is None else search_windows(prev, img.shape, margin, colors)
            if wins is None:  # a target not ok in the previous frame: the whole image
                assert prev is None or search_window(prev, img.shape, margin) is None
                _same(detect_targets(img, scene.targets), full)
            elif per_target:
                union = search_window(prev, img.shape, margin)
                assert union is not None
                areas.append(sum((w[2] - w[0]) * (w[3] - w[1]) for w in set(wins))
                             / ((union[2] - union[0]) * (union[3] - union[1])))
                _same(detect_targets(img, scene.targets, windows=wins), full)
            else:
                win = search_window(prev, img.shape, margin)
                assert win is not None
                areas.append((win[2] - win[0]) * (win[3] - win[1])
                             / (img.shape[0] * img.shape[1]))
                _same(detect_targets(img, scene.targets, window=win), full)
            prev = full
    assert areas and max(areas) <= (1.0 if per_target and which == "circles" else 0.999)


def test_search_window_misses_fall_back_to_the_whole_image(spheres_sim):
    """A window holding no target, one cutting a target, and one at the image border."""
    import cv2

    sim, scene = spheres_sim
    img = np.full((600, 800, 3), 100, np.uint8)
    colors = [tuple(int(255 * c) for c in t.color) for t in scene.targets]
    cv2.circle(img, (10, 300), 40, colors[0], -1)  # over the left border
    cv2.circle(img, (400, 300), 40, colors[1], -1)
    cv2.circle(img, (600, 200), 30, colors[2], -1)
    full = detect_targets(img, scene.targets)
    assert [d.status for d in full] == [STATUS_CUT, STATUS_OK, STATUS_OK]
    for win in [(100, 450, 300, 590),   # no target in it
                (0, 250, 420, 350),     # cuts target 1, misses target 2
                (0, 150, 650, 360),     # everything, target 0 at the image's own border
                (0, 0, 800, 600)]:
        _same(detect_targets(img, scene.targets, window=win), full)
    # per target: each in its own box; target 2 jumped out of its box; target 1 cut by its
    # box; target 0 at the image's own border (its box there is no edge)
    for wins in [[(0, 250, 60, 350), (350, 250, 450, 350), (560, 160, 640, 240)],
                 [(0, 250, 60, 350), (350, 250, 450, 350), (100, 450, 300, 590)],
                 [(0, 250, 60, 350), (350, 250, 420, 350), (560, 160, 640, 240)]]:
        _same(detect_targets(img, scene.targets, windows=wins), full)
    with pytest.raises(InvalidArgumentError, match="one box per target"):
        detect_targets(img, scene.targets, windows=[(0, 0, 800, 600)])


def test_targets_of_one_colour_share_their_search_window():
    """Two targets of the same colour: their windows are the union of both boxes, so the
    later target takes every pixel of the colour, as on the whole image."""
    from vs_mujoco.geometry.projection import Ellipse
    from vs_mujoco.perception.extraction import Detection

    a = Detection("a", "sphere", STATUS_OK, Ellipse.from_axes(100.0, 50.0, 20.0, 10.0, 0.0,
                                                              units="px"), 600, 100, 0.0, False)
    b = Detection("b", "sphere", STATUS_OK, Ellipse.from_axes(200.0, 150.0, 10.0, 10.0, 0.0,
                                                              units="px"), 300, 60, 0.0, False)
    c = Detection("c", "sphere", STATUS_OK, Ellipse.from_axes(60.0, 60.0, 10.0, 10.0, 0.0,
                                                              units="px"), 300, 60, 0.0, False)
    wins = search_windows([a, b, c], (240, 320), 5.0, [(1, 0, 0), (0, 1, 0), (1, 0, 0)])
    assert wins is not None
    assert wins[0] == wins[2] == (45, 35, 126, 76)
    assert wins[1] == (185, 135, 216, 166)
    assert search_windows([a, b, c], (240, 320), 5.0)[0] == (75, 35, 126, 66)


def test_search_window_bounds():
    """The window is the ellipses' boxes plus the margin, clipped; None without ellipses."""
    from vs_mujoco.geometry.projection import Ellipse
    from vs_mujoco.perception.extraction import Detection

    e = Ellipse.from_axes(100.0, 50.0, 20.0, 10.0, 0.0, units="px")
    d = Detection("a", "sphere", STATUS_OK, e, 600, 100, 0.0, False)
    assert search_window([d], (240, 320), 5.0) == (75, 35, 126, 66)
    assert search_window([d], (60, 110), 5.0) == (75, 35, 110, 60)
    lost = Detection("b", "sphere", STATUS_NOT_VISIBLE, None, 0, 0, 0.0, False)
    assert search_window([d, lost], (240, 320), 5.0) is None
    assert search_window([d], (240, 320), float("inf")) is None


def test_outline_coverage_equals_a_nearest_neighbour_search():
    """The coverage (sorted-range search) against scipy's KD-tree on random ellipses and
    support sets (a full outline, arcs, scattered points, none)."""
    from scipy.spatial import cKDTree

    from vs_mujoco.geometry.projection import Ellipse
    from vs_mujoco.perception.cracks import outline_coverage

    rng = np.random.default_rng(0)
    for k in range(60):
        e = Ellipse.from_axes(200.0, 150.0, rng.uniform(5, 90), rng.uniform(3, 60),
                              rng.uniform(0, np.pi))
        t = rng.uniform(0, 2 * np.pi * rng.uniform(0.1, 1.0), int(rng.integers(0, 600)))
        pts = e.boundary(4000)[(t / (2 * np.pi) * 4000).astype(int) % 4000]
        pts = pts + rng.normal(0, rng.uniform(0.1, 1.5), pts.shape)
        if k % 10 == 0:
            pts = rng.uniform(100, 300, (int(rng.integers(0, 50)), 2))
        got = outline_coverage(e, pts)
        if len(pts):
            d, _ = cKDTree(pts).query(e.boundary(256), k=1, distance_upper_bound=1.6)
            want = float(np.mean(d <= 1.5))
        else:
            want = 0.0
        assert got == want, (k, got, want)


def test_crack_table_equals_a_full_scan(circles_sim, spheres_sim):
    """CrackTable (one pass for all labels) gives each label's cracks, in the same order, as
    a per-label scan of every pixel pair."""
    from brute_force import cracks_by_full_scan

    from vs_mujoco.perception.cracks import CrackTable

    images = []
    for sim, scene in (circles_sim, spheres_sim):
        sim.set_q(scene.initial_q)
        images.append(colour_masks(sim.render_camera(), [t.color for t in scene.targets]))
    rng = np.random.default_rng(1)
    images.append(rng.integers(-3, 3, size=(40, 50)).astype(np.int8))
    for labels in images:
        table = CrackTable(labels, (5, -2))
        for i in range(3):
            sides = [-3, -2, -1, *range(3)]
            a = table.of(i, sides)
            b = cracks_by_full_scan(labels, i, (5, -2), sides)
            for v in sides:
                np.testing.assert_array_equal(a[v][0], b[v][0])
                np.testing.assert_array_equal(a[v][1], b[v][1])


def test_fast_outline_is_the_ellipse_boundary():
    from vs_mujoco.geometry.projection import Ellipse
    from vs_mujoco.perception.cracks import outline_points

    rng = np.random.default_rng(2)
    for _ in range(20):
        e = Ellipse.from_axes(*rng.uniform(0, 300, 2), *sorted(rng.uniform(1, 80, 2))[::-1],
                              rng.uniform(-np.pi, np.pi))
        np.testing.assert_allclose(outline_points(e, 256), e.boundary(256), rtol=0, atol=1e-9)


def test_an_image_valid_only_in_its_windows_asks_for_the_whole_one_on_a_miss(spheres_sim):
    """An image that holds the scene only inside the windows (zero elsewhere, as a windowed
    render): found there, the whole image is never asked for and the result is the whole
    image's; a target outside its window: ``full_image`` is called once and its result is
    the whole image's."""
    import cv2

    sim, scene = spheres_sim
    img = np.full((600, 800, 3), 100, np.uint8)
    colors = [tuple(int(255 * c) for c in t.color) for t in scene.targets]
    for c, (x, y) in zip(colors, [(100, 300), (400, 300), (600, 200)], strict=True):
        cv2.circle(img, (x, y), 30, c, -1)
    full = detect_targets(img, scene.targets)
    calls = []

    def whole():
        calls.append(1)
        return img

    for wins, asked in [([(50, 250, 150, 350), (350, 250, 450, 350), (550, 150, 650, 250)], 0),
                        ([(50, 250, 150, 350), (350, 250, 450, 350), (100, 450, 300, 590)], 1)]:
        part = np.zeros_like(img)
        for x0, y0, x1, y1 in wins:
            part[y0:y1, x0:x1] = img[y0:y1, x0:x1]
        calls.clear()
        _same(detect_targets(part, scene.targets, windows=wins, full_image=whole), full)
        assert len(calls) == asked
