"""The paper scenes have the properties later stages rely on, shown on rendered images: on the
unplanned path (b = d = 0) between the true ends the circles leave the image and the spheres'
images run over one another."""

from pathlib import Path

import numpy as np
import pytest

from vs_mujoco.geometry.path import path_pose
from vs_mujoco.perception.extraction import (
    STATUS_CUT,
    STATUS_NOT_VISIBLE,
    STATUS_OCCLUDED,
    detect_targets,
)
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.studies.straight_path import straight_path_report

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def _render_at(sim, scene, w):
    kin = Kinematics(scene.camera.T_hand_camera)
    v = resolve_views(scene, kin)
    T = v.T_world_initial @ path_pose(v.T_initial_desired, w)
    q = kin.solve_ik(T, v.q_initial + w * (v.q_desired - v.q_initial), limit_margin=0.0)
    sim.set_q(q)
    return detect_targets(sim.render_camera(), scene.targets)


def test_circles_leave_the_image_on_the_straight_path(circles_sim):
    """Analytic: the ellipses cross the 800 x 600 border; rendered there: a target is cut."""
    sim, scene = circles_sim
    rep = straight_path_report(SCENES / "two_circles.toml")
    assert rep["min_fov_margin_px"] < -20
    dets = _render_at(sim, scene, rep["w_min_fov"])
    assert any(d.status in (STATUS_CUT, STATUS_NOT_VISIBLE) for d in dets)


def test_spheres_overlap_on_the_straight_path(spheres_sim):
    """Analytic: two sphere images overlap (gap < 0) while every image is inside the border;
    rendered there: a sphere is hidden, in part (occluded) or wholly (not visible)."""
    sim, scene = spheres_sim
    rep = straight_path_report(SCENES / "three_spheres.toml")
    assert rep["min_gap_px"] < -10
    k = int(np.argmin(np.abs(rep["w"] - rep["w_min_gap"])))
    assert rep["fov_margin_px"][k] > 0
    dets = _render_at(sim, scene, rep["w_min_gap"])
    assert any(d.status in (STATUS_OCCLUDED, STATUS_NOT_VISIBLE) for d in dets)


@pytest.mark.parametrize("name", ["two_circles", "three_spheres"])
def test_targets_fully_visible_at_both_ends(request, name):
    """At both ends every target is detected ok in the rendered image."""
    sim, scene = request.getfixturevalue("circles_sim" if name == "two_circles"
                                         else "spheres_sim")
    v = resolve_views(scene)
    for q in (v.q_initial, v.q_desired):
        sim.set_q(q)
        assert all(d.ok for d in detect_targets(sim.render_camera(), scene.targets))
