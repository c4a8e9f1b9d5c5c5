"""The unplanned path's checks and the sampled poses (studies/straight_path.py): the report's
margins and gaps against the targets' outlines sampled in 3-D and projected point by point
(tests/brute_force.py) along the same path, its figure read back, and the sampled poses'
promises checked the same way."""

import numpy as np
import pytest
from brute_force import polygon_signed_gap, target_outlines_px
from conftest import SCENES

from vs_mujoco.geometry.path import path_pose
from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.straight_path import poses_between, spheres_apart, straight_path_report


def _margin(uv, intr):
    return min(np.min(uv + 0.5), np.min([intr.width - 0.5, intr.height - 0.5] - uv))


@pytest.mark.parametrize("name", ["two_circles.toml", "three_spheres.toml"])
def test_the_report_against_sampled_outlines(name, tmp_path, saved_figures):
    """Along b = d = 0 at 21 abscissae: the smallest FOV margin and (spheres) the smallest
    gap between images equal those of the sampled outlines to 0.05 px (the inscribed
    polygons' error), at the same w. The README's claims: on two_circles the straight path
    cuts a circle by the border (margin < 0), on three_spheres two spheres' images overlap
    (gap < 0). The figure: the image border and one centroid track per target."""
    scene = load_scene(SCENES / name)
    views = resolve_views(scene)
    n = 21
    rep = straight_path_report(SCENES / name, png=tmp_path / "s.png", n=n)
    intr = scene.camera.intrinsics
    margins, gaps = [], []
    for w in np.linspace(0, 1, n):
        T = views.T_world_initial @ path_pose(views.T_initial_desired, w)
        margins.append(min(_margin(p, intr) for p in target_outlines_px(scene.targets, T, intr)))
        if scene.targets[0].kind == "sphere":  # 400 points: the Minkowski difference's 160 000
            uv = target_outlines_px(scene.targets, T, intr, n=400)
            gaps.append(min(polygon_signed_gap(uv[i], uv[j]) for i in range(len(uv))
                            for j in range(i)))
    np.testing.assert_allclose(rep["fov_margin_px"], margins, atol=0.05)
    assert rep["min_fov_margin_px"] == pytest.approx(min(margins), abs=0.05)
    assert rep["w_min_fov"] == pytest.approx(np.argmin(margins) / (n - 1))
    if gaps:
        assert rep["min_gap_px"] == pytest.approx(min(gaps), abs=0.05)
        assert rep["w_min_gap"] == pytest.approx(np.argmin(gaps) / (n - 1))
        assert rep["min_gap_px"] < 0
    else:
        assert rep["min_gap_px"] is None and rep["w_min_gap"] is None
        assert rep["min_fov_margin_px"] < 0
    ax = saved_figures["s.png"].axes[0]
    (border,) = ax.patches
    assert (border.get_xy(), border.get_width(), border.get_height()) == (
        (-0.5, -0.5), intr.width, intr.height)
    tracks = [ln for ln in ax.get_lines() if ln.get_label().endswith(" centroid")]
    assert sorted(ln.get_label() for ln in tracks) == sorted(f"{t.name} centroid"
                                                             for t in scene.targets)


def test_sampled_poses_keep_their_promises(spheres_scene, sphere_poses):
    """poses_between: the fixture's 50 configurations (seed 1) begin with the 10 drawn
    again with that seed; from every fifth, every sphere's sampled silhouette is at least
    3 px inside the image and no two images overlap."""
    again = poses_between(spheres_scene, 10, 1)
    np.testing.assert_array_equal(np.array(again), np.array(sphere_poses[:10]))
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    intr = spheres_scene.camera.intrinsics
    for q in sphere_poses[::5]:
        uv = target_outlines_px(spheres_scene.targets, kin.camera_pose(q),
                                spheres_scene.camera.intrinsics, n=400)
        assert min(_margin(p, intr) for p in uv) >= 3.0 - 0.05
        assert min(polygon_signed_gap(uv[i], uv[j]) for i in range(3) for j in range(i)) > 0
    assert not np.array_equal(poses_between(spheres_scene, 1, 2)[0], sphere_poses[0])


def test_spheres_apart_is_the_sum_of_semi_major_axes_and_the_gap():
    """Apart iff the centres are at least A1 + A2 + gap apart (normalised units)."""
    from types import SimpleNamespace as P

    def pair(d):
        return [P(ellipse=Ellipse(0.0, 0.0, 0.04**2, 0.0, 0.02**2)),
                P(ellipse=Ellipse(d, 0.0, 0.01**2, 0.0, 0.03**2))]

    edge = 0.04 + 0.03 + 3e-3
    assert spheres_apart(pair(edge + 1e-12)) and not spheres_apart(pair(edge - 1e-9))
    assert spheres_apart(pair(0.08), gap=0.01 - 1e-9) and not spheres_apart(pair(0.08),
                                                                            gap=0.0101)
