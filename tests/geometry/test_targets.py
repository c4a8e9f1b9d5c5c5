"""World-frame targets seen from a camera (vs_mujoco.geometry.targets) against brute force: sampled
3-D
circle points and sphere tangent points moved to the camera with numpy's inverse and projected
point by point, and central differences of the stacked features under camera motion."""

import numpy as np
import pytest
from brute_force import (
    circle_points,
    fit_conic,
    numeric_interaction,
    polygon_moments,
    project,
    sphere_silhouette_rays,
)
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.primitives import Circle, Sphere
from vs_mujoco.geometry.targets import (
    ellipse_margin_px,
    fov_margin_px,
    interaction_with_planes,
    project_targets,
    stacked_features,
)
from vs_mujoco.scene.settings import default_layout
from vs_mujoco.sim.views import resolve_views

SCENES = ["circles", "spheres"]


@pytest.fixture(scope="module")
def views(circles_scene, spheres_scene):
    return {"circles": (circles_scene, resolve_views(circles_scene)),
            "spheres": (spheres_scene, resolve_views(spheres_scene))}


def _poses_near(T, rng, n, angle=0.08, dist=0.04):
    """Camera poses (world) near T: random rotations up to ``angle`` rad, shifts up to
    ``dist`` m."""
    out = []
    for _ in range(n):
        P = T.copy()
        P[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(rng.uniform(-angle, angle, 3)).as_matrix()
        P[:3, 3] = T[:3, 3] + rng.uniform(-dist, dist, 3)
        out.append(P)
    return out


def _camera_points(target, T_world_camera, n=4000):
    """Camera-frame 3-D points of the target's outline: the circle itself, or the sphere's
    limb (tangent points, at distance sqrt(|o|^2 - r^2) along the tangent rays)."""
    T_cw = np.linalg.inv(T_world_camera)
    if target.kind == "circle":
        P = circle_points(target.center, target.normal, target.radius, n)
        return P @ T_cw[:3, :3].T + T_cw[:3, 3]
    o = T_cw[:3, :3] @ target.center + T_cw[:3, 3]
    rays = sphere_silhouette_rays(o, target.radius, n)
    return rays * np.sqrt(o @ o - target.radius**2)


@pytest.mark.parametrize("which", SCENES)
def test_projections_match_brute_force(which, views):
    """Conic, centroid, moments and limb/circle plane of each target from poses about both
    ends of the paper scenes equal those of the projected 3-D samples."""
    scene, v = views[which]
    rng = np.random.default_rng(0 if which == "circles" else 1)
    poses = (_poses_near(v.T_world_initial, rng, 4) + _poses_near(v.T_world_desired, rng, 4))
    for T in poses:
        projs = project_targets(scene.targets, T)
        assert len(projs) == len(scene.targets)
        for t, p in zip(scene.targets, projs, strict=True):
            P = _camera_points(t, T)
            XY = project(P)
            k, kf = p.conic / np.linalg.norm(p.conic), fit_conic(XY)
            assert min(np.abs(k - kf).max(), np.abs(k + kf).max()) < 1e-8
            area, cx, cy, m20, m11, m02 = polygon_moments(XY)
            e = p.ellipse
            scale = np.sqrt(max(m20, m02))
            np.testing.assert_allclose([e.xc, e.yc], [cx, cy], atol=1e-7 * scale)
            np.testing.assert_allclose([e.mu20, e.mu11, e.mu02], [m20, m11, m02],
                                       atol=1e-6 * scale**2)
            assert e.m00 == pytest.approx(area, rel=1e-6)
            # every sampled outline point satisfies 1/z = a X + b Y + c
            np.testing.assert_allclose(np.c_[XY, np.ones(len(XY))] @ p.plane, 1 / P[:, 2],
                                       rtol=1e-10)


def test_projection_error_names_the_target():
    """A target behind the camera: the error says which one."""
    ahead = Sphere("ahead", np.array([0.0, 0.0, 1.0]), 0.05, (1.0, 0.0, 0.0))
    behind = Circle("behind_me", np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]), 0.05,
                    (0.0, 1.0, 0.0))
    assert len(project_targets([ahead], np.eye(4))) == 1
    with pytest.raises(ProjectionError, match="'behind_me'"):
        project_targets([ahead, behind], np.eye(4))
    # the same circle seen from a camera turned round (a half turn about y) is in front
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, np.pi, 0.0]).as_matrix()
    with pytest.raises(ProjectionError, match="'ahead'"):
        project_targets([behind, ahead], T)


def _brute_margin(uv, intr):
    return min(uv[:, 0].min() + 0.5, intr.width - 0.5 - uv[:, 0].max(),
               uv[:, 1].min() + 0.5, intr.height - 0.5 - uv[:, 1].max())


def test_fov_margin_matches_sampled_extremes():
    """fov_margin_px vs the projected samples' distance to the image's outer pixel edges,
    through an asymmetric K (fx != fy, principal point off centre), targets inside, touching
    and cut by the border (negative margins)."""
    rng = np.random.default_rng(2)
    intr = Intrinsics(430.0, 470.0, 350.3, 330.7, 640, 480)
    K = intr.matrix
    seen = []
    for i in range(300):
        z = rng.uniform(0.4, 1.5)
        c = np.array([rng.uniform(-0.9, 0.9) * z, rng.uniform(-0.7, 0.7) * z, z])
        if i % 2:
            t = Sphere("s", c, rng.uniform(0.02, 0.1), (1.0, 0.0, 0.0))
        else:
            n = rng.normal(size=3)
            n[2] = -abs(n[2]) - 0.5
            t = Circle("c", c, n / np.linalg.norm(n), rng.uniform(0.02, 0.1), (1.0, 0.0, 0.0))
        try:
            p = project_targets([t], np.eye(4))[0]
        except ProjectionError:
            continue
        P = _camera_points(t, np.eye(4))
        uvw = P @ K.T
        ref = _brute_margin(uvw[:, :2] / uvw[:, 2:3], intr)
        m = fov_margin_px(p, intr)
        e_px = p.ellipse.to_pixels(intr)
        assert m == pytest.approx(ref, abs=1e-3 + 1e-6 * np.sqrt(max(e_px.mu20, e_px.mu02)))
        assert ellipse_margin_px(e_px, intr) == m
        seen.append(ref)
    seen = np.array(seen)
    assert (seen < 0).sum() > 20 and (seen > 0).sum() > 20  # both sides were exercised


def test_default_layout_and_stacked_features_match_brute_force(views):
    """The paper's features (eq. 13 for circles: centroid and extremes; eq. 18 for spheres:
    centroid and 1/m00) in scene order, from the sampled outlines."""
    for which in SCENES:
        scene, v = views[which]
        lay = default_layout(scene.targets)
        per = {"circle": 6, "sphere": 3}
        assert lay.kinds == tuple(t.kind for t in scene.targets)
        assert lay.size == sum(per[t.kind] for t in scene.targets)
        s, L = stacked_features(project_targets(scene.targets, v.T_world_initial), lay)
        assert s.shape == (lay.size,) and L.shape == (lay.size, 6)
        ref = []
        for t in scene.targets:
            XY = project(_camera_points(t, v.T_world_initial))
            area, cx, cy, *_ = polygon_moments(XY)
            if t.kind == "circle":
                ref += [cx, cy, XY[:, 0].max(), XY[:, 1].max(), XY[:, 0].min(), XY[:, 1].min()]
            else:
                ref += [cx, cy, 1 / area]
        np.testing.assert_allclose(s, ref, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("which", SCENES)
def test_stacked_interaction_matrix_matches_finite_differences(which, views):
    """d s / dt = L [v, omega]: central differences of the stacked features of the world
    targets as the camera moves (reference.numeric_interaction)."""
    scene, v = views[which]
    lay = default_layout(scene.targets)
    T0 = v.T_world_initial
    _, L = stacked_features(project_targets(scene.targets, T0), lay)

    def f(R, t):  # the camera moved by (R, t) in its own frame
        T = T0.copy()
        T[:3, :3] = T0[:3, :3] @ R
        T[:3, 3] = T0[:3, :3] @ t + T0[:3, 3]
        return stacked_features(project_targets(scene.targets, T), lay)[0]

    Ln = numeric_interaction(f)
    err = np.abs(L - Ln).max(axis=1) / np.abs(Ln).max(axis=1)
    assert err.max() < 1e-5


@pytest.mark.parametrize("which", SCENES)
def test_interaction_with_planes_of_the_references_own_ellipses_is_L(which, views):
    """With the reference's own ellipses, interaction_with_planes is stacked_features' L;
    with other ellipses it is not (the rows follow the ellipses given)."""
    scene, v = views[which]
    lay = default_layout(scene.targets)
    for T in (v.T_world_initial, v.T_world_desired):
        projs = project_targets(scene.targets, T)
        _, L = stacked_features(projs, lay)
        L2 = interaction_with_planes([p.ellipse for p in projs], projs, lay)
        np.testing.assert_allclose(L2, L, rtol=1e-12, atol=1e-15)
    other = project_targets(scene.targets, v.T_world_desired)
    projs = project_targets(scene.targets, v.T_world_initial)
    L_mixed = interaction_with_planes([p.ellipse for p in other], projs, lay)
    assert np.abs(L_mixed - stacked_features(projs, lay)[1]).max() > 1e-3
