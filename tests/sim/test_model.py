"""The compiled MuJoCo model of a scene (vs_mujoco.sim.model) against the other sources of the same
facts: Pinocchio's joint limits (vs_mujoco.sim.robot.Kinematics), the scene's intrinsics and
hand-eye pose, and the scene's targets (positions, sizes, colours)."""

import numpy as np
import pytest

from vs_mujoco.scene.robots import PANDA
from vs_mujoco.sim.model import annulus_mesh
from vs_mujoco.sim.robot import Kinematics

SIMS = ["circles_sim", "spheres_sim", "quick_sim"]


@pytest.fixture(params=SIMS)
def sim_scene(request):
    return request.getfixturevalue(request.param)


def test_arm_joints_and_limits_are_pinocchios(circles_sim):
    """Exactly the 7 arm hinges (fingers removed), limited to the ranges Pinocchio loads."""
    import mujoco

    sim, scene = circles_sim
    m = sim.model
    kin = Kinematics(scene.camera.T_hand_camera)
    assert m.njnt == 7 and m.nq == 7 and m.nv == 7 and m.nu == 7
    assert tuple(m.joint(i).name for i in range(m.njnt)) == PANDA.arm_joints
    for i, name in enumerate(PANDA.arm_joints):
        j = m.joint(name)
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert m.jnt_limited[j.id]
        np.testing.assert_allclose(j.range, [kin.q_lower[i], kin.q_upper[i]], rtol=0,
                                   atol=1e-12)
        assert m.actuator(f"{name}_velocity").trnid[0] == j.id


def test_hand_camera_intrinsics_are_the_scenes(sim_scene):
    """Resolution, focal lengths and vertical field of view from the true K: fovy =
    2 atan(H / (2 fy)); the principal point offset is the image centre minus (cx, cy) in
    pixels (the sign that tests/test_simulation.py measures on rendered markers)."""
    sim, scene = sim_scene
    m, intr = sim.model, scene.camera.intrinsics
    c = sim.camera_id
    W, H = intr.width, intr.height
    np.testing.assert_array_equal(m.cam_resolution[c], [W, H])
    px_w, px_h = m.cam_sensorsize[c] / [W, H]  # sensor size of one pixel
    fx_len, fy_len, ox_len, oy_len = m.cam_intrinsic[c]
    # cam_intrinsic is stored in float32
    assert fx_len / px_w == pytest.approx(intr.fx, rel=1e-6)
    assert fy_len / px_h == pytest.approx(intr.fy, rel=1e-6)
    assert m.cam_fovy[c] == pytest.approx(np.degrees(2 * np.arctan(H / (2 * intr.fy))),
                                          rel=1e-6)
    assert ox_len / px_w == pytest.approx((W - 1) / 2 - intr.cx, abs=1e-3)
    assert oy_len / px_h == pytest.approx((H - 1) / 2 - intr.cy, abs=1e-3)
    assert m.cam_projection[c] == 0  # perspective


def test_hand_camera_sits_at_the_hand_eye_pose(circles_sim):
    """On panda_hand, at the hand-eye translation; MuJoCo's camera looks along its -z, which
    must be the OpenCV optical axis (3rd column of the hand-eye rotation), and its y (up)
    the opposite of OpenCV's y (down)."""
    sim, scene = circles_sim
    m, c = sim.model, sim.camera_id
    T = scene.camera.T_hand_camera
    assert m.body(m.cam_bodyid[c]).name == PANDA.flange
    np.testing.assert_allclose(m.cam_pos[c], T[:3, 3], atol=1e-12)
    w, x, y, z = m.cam_quat[c]
    # rotation matrix of a unit (w, x, y, z) quaternion, written out
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(R[:, 0], T[:3, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], -T[:3, 1], atol=1e-12)
    np.testing.assert_allclose(-R[:, 2], T[:3, 2], atol=1e-12)


def _material(m, gid):
    mid = m.geom_matid[gid]
    assert mid >= 0
    return m.mat_rgba[mid], m.mat_emission[mid]


def test_one_geom_per_target_with_its_colour(sim_scene):
    """Each target is one geom ``target_<name>`` at its centre, with an emissive material of
    the target's colour; no other geom is named as a target or shares those materials."""
    import mujoco

    from vs_mujoco.scene.colours import RENDER_SCALE

    sim, scene = sim_scene
    m, d = sim.model, sim.data
    names = [m.geom(i).name for i in range(m.ngeom)]
    assert sorted(n for n in names if n.startswith("target_")) == sorted(
        f"target_{t.name}" for t in scene.targets)
    mats = set()
    for t in scene.targets:
        g = m.geom(f"target_{t.name}")
        rgba, emission = _material(m, g.id)
        # the colour scaled so its lit render does not clip (vs_mujoco.scene.colours)
        np.testing.assert_allclose(rgba, [*(RENDER_SCALE * np.array(t.color)), 1.0], atol=1e-7)
        assert emission == 1.0
        assert m.body(g.bodyid[0]).name == "world"
        np.testing.assert_allclose(d.geom_xpos[g.id], t.center, atol=1e-7)
        assert g.contype[0] == 0 and g.conaffinity[0] == 0  # drawn only, never collides
        if t.kind == "sphere":
            assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
            assert g.size[0] == pytest.approx(t.radius, rel=1e-12)
        else:
            assert g.type[0] == mujoco.mjtGeom.mjGEOM_MESH
        mats.add(int(m.geom_matid[g.id]))
    others = [i for i, n in enumerate(names) if not n.startswith("target_")]
    assert not mats & {int(m.geom_matid[i]) for i in others}


def test_rings_lie_in_the_circle_plane_with_its_radius(circles_sim):
    """The world-frame vertices of each ring mesh are within the disc's half thickness of the
    circle's plane, at in-plane distances from the centre r k (outer) and (r - width) k
    (inner), k = (pi/n) / sin(pi/n) for the polygon of n sides (float32 vertices)."""
    sim, scene = circles_sim
    m, d = sim.model, sim.data
    for t in scene.targets:
        g = m.geom(f"target_{t.name}")
        mid = g.dataid[0]
        V = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        P = V @ d.geom_xmat[g.id].reshape(3, 3).T + d.geom_xpos[g.id] - t.center
        h = P @ t.normal
        rho = np.linalg.norm(P - np.outer(h, t.normal), axis=1)
        n = len(V) // 4
        k = (np.pi / n) / np.sin(np.pi / n)
        assert np.abs(h).max() <= 5e-5 * (1 + 1e-5)  # DISC_HALF_THICKNESS
        outer = rho > t.radius - 0.5 * t.width
        np.testing.assert_allclose(rho[outer], t.radius * k, rtol=1e-6)
        np.testing.assert_allclose(rho[~outer], (t.radius - t.width) * k, rtol=1e-6)
        assert outer.sum() == 2 * n


def _annulus_triangles(n=64):
    r_out, r_in, h = 0.05, 0.03, 1e-3
    V, F = annulus_mesh(r_out, r_in, h, n)
    return r_out, r_in, h, n, V, F


def test_annulus_mesh_is_a_closed_ring():
    """Every edge of the ring mesh is shared by exactly two faces (a closed surface), the
    vertices are at radius r k at z = +-h, the top and bottom tile the polygonal ring, and the
    outline's mean radius is r to 2e-5 r for the 512 sides used."""
    r_out, r_in, h, n, V, F = _annulus_triangles()
    assert V.shape == (4 * n, 3) and F.shape == (8 * n, 3)
    edges = {}
    for f in F:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            key = (min(a, b), max(a, b))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}
    k = (np.pi / n) / np.sin(np.pi / n)
    np.testing.assert_allclose(np.hypot(V[:, 0], V[:, 1]),
                               np.repeat([r_out * k, r_out * k, r_in * k, r_in * k], n))
    np.testing.assert_allclose(np.abs(V[:, 2]), h)
    # the top and bottom faces each tile the polygonal ring: a regular n-gon of
    # circumradius R has area (n/2) R^2 sin(2 pi / n)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    tri = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    area = 0.5 * n * np.sin(2 * np.pi / n) * ((r_out * k) ** 2 - (r_in * k) ** 2)
    top, bottom = tri[:2 * n], tri[2 * n:4 * n]
    assert top.sum() == pytest.approx(area, rel=1e-12)
    assert bottom.sum() == pytest.approx(area, rel=1e-12)
    # mean radius over the outline of the 512-gon (distance of each edge point from the centre)
    n = 512
    k = (np.pi / n) / np.sin(np.pi / n)
    ang = np.linspace(0, 2 * np.pi / n, 20001)
    edge_r = r_out * k * np.cos(np.pi / n) / np.cos(ang - np.pi / n)
    assert np.trapezoid(edge_r, ang) / (2 * np.pi / n) == pytest.approx(r_out, rel=2e-5)


def test_annulus_mesh_faces_are_consistently_oriented():
    """A closed, consistently wound mesh uses every directed edge once, and its faces point
    out of the material: +z on top, -z below, away from the axis on the outer wall, towards
    it on the inner wall."""
    r_out, r_in, h, n, V, F = _annulus_triangles()
    directed = {}
    for f in F:
        for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            directed[e] = directed.get(e, 0) + 1
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    normal = np.cross(b - a, c - a)
    centre = (a + b + c) / 3
    radial = np.c_[centre[:, :2], np.zeros(len(F))]
    top, bottom, outer, inner = np.split(np.arange(len(F)), 4)
    assert np.all(normal[top, 2] > 0) and np.all(normal[bottom, 2] < 0)
    assert np.all(np.einsum("ij,ij->i", normal[outer], radial[outer]) > 0)
    assert np.all(np.einsum("ij,ij->i", normal[inner], radial[inner]) < 0)
    assert set(directed.values()) == {1}


def _uv_sphere_outline_deviation(ns: int, nst: int, n_views: int = 200) -> float:
    """Brute force: the largest dip of a unit latitude-longitude polyhedron's outline below
    the unit circle, over random viewing directions (orthographic: the outline is the hull of
    the projected vertices)."""
    from scipy.spatial import ConvexHull
    from scipy.spatial.transform import Rotation

    th = np.linspace(0.0, np.pi, nst + 1)
    ph = np.linspace(0.0, 2 * np.pi, ns, endpoint=False)
    T, P = np.meshgrid(th, ph)
    V = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    worst = 0.0
    for R in Rotation.random(n_views, random_state=1).as_matrix():
        xy = (V @ R.T)[:, :2]
        hull = ConvexHull(xy)
        # distance from the centre to each hull edge's line: the equations' offsets
        worst = max(worst, 1.0 + float(np.max(hull.equations[:, 2])))
    return worst


@pytest.mark.parametrize("ns,nst", [(24, 12), (64, 32), (124, 62)])
def test_outline_deviation_bounds_the_polyhedrons_outline(ns, nst):
    from vs_mujoco.sim.model import outline_deviation_px

    bound = outline_deviation_px(1.0, ns, nst)
    brute = _uv_sphere_outline_deviation(ns, nst)
    assert brute <= bound * (1 + 1e-9)
    assert brute >= 0.5 * bound  # and not loose


def test_tessellation_is_the_fewest_within_tolerance():
    from vs_mujoco.sim.model import MIN_SLICES, outline_deviation_px, sphere_tessellation

    for r in (5.0, 18.4, 60.8, 150.0, 400.0):
        ns, nst = sphere_tessellation(r, 0.05)
        assert nst == ns // 2
        assert outline_deviation_px(r, ns, nst) <= 0.05
        if ns > MIN_SLICES:
            assert outline_deviation_px(r, ns - 2, (ns - 2) // 2) > 0.05


def test_model_tessellation_from_the_largest_sphere_at_the_ends(spheres_sim):
    """The compiled model's sphere tessellation is the one for the largest sphere image at
    the task's ends (computed from the analytic projection there), grown for the path."""
    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.sim.model import PATH_RADIUS_FACTOR, sphere_tessellation
    from vs_mujoco.sim.views import resolve_views

    sim, scene = spheres_sim
    v = resolve_views(scene, Kinematics(scene.camera.T_hand_camera))
    r = max(p.ellipse.to_pixels(scene.camera.intrinsics).semi_axes[0]
            for T in (v.T_world_initial, v.T_world_desired)
            for p in project_targets(scene.targets, T))
    q = sim.model.vis.quality
    assert (q.numslices, q.numstacks) == sphere_tessellation(PATH_RADIUS_FACTOR * r)
    assert sim.sphere_radius_limit_px >= PATH_RADIUS_FACTOR * r


def test_coarse_tessellation_shrinks_the_rendered_sphere_within_the_bound(spheres_scene):
    """Rendered with 24 x 12 facets, each sphere's extracted outline is smaller than the
    analytic one by a clear share of outline_deviation_px (about 0.4 of it) and by at most
    the bound plus 0.1 px for the pixel grid: the bound holds for MuJoCo's own mesh."""
    import warnings

    import mujoco

    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.perception.extraction import detect_targets
    from vs_mujoco.sim.model import build_spec, outline_deviation_px

    spec = build_spec(spheres_scene)
    spec.visual.quality.numslices, spec.visual.quality.numstacks = 24, 12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # MuJoCo's note on unprefixed names
        model = spec.compile()
    data = mujoco.MjData(model)
    kin = Kinematics(spheres_scene.camera.T_hand_camera)
    ids = [model.joint(n).id for n in PANDA.arm_joints]
    data.qpos[[model.jnt_qposadr[i] for i in ids]] = spheres_scene.initial_q
    mujoco.mj_forward(model, data)
    intr = spheres_scene.camera.intrinsics
    with mujoco.Renderer(model, intr.height, intr.width) as r:
        r.update_scene(data, camera="hand_camera")
        dets = detect_targets(r.render(), spheres_scene.targets)
    projs = project_targets(spheres_scene.targets, kin.camera_pose(spheres_scene.initial_q))
    for d, p in zip(dets, projs, strict=True):
        e_true = p.ellipse.to_pixels(intr)
        a_true = e_true.semi_axes[0]
        shrink = np.sqrt(e_true.m00 / np.pi) - np.sqrt(d.ellipse_px.m00 / np.pi)
        bound = outline_deviation_px(a_true, 24, 12)
        assert 0.2 * bound < shrink < bound + 0.1, (d.name, shrink, bound)


def test_written_model_reloads_as_the_same_model_without_warnings(quick_sim):
    """The MJCF that ``vs-mujoco model`` writes loads back in MuJoCo with the same joints,
    bodies and geoms as the model the simulation compiled, and writing it warns of nothing."""
    import warnings

    import mujoco

    from vs_mujoco.sim.model import model_xml

    sim, scene = quick_sim
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        xml = model_xml(scene)
    m = mujoco.MjModel.from_xml_string(xml)
    ref = sim.model
    assert (m.njnt, m.nbody, m.ngeom) == (ref.njnt, ref.nbody, ref.ngeom)
    assert [m.joint(i).name for i in range(m.njnt)] == [ref.joint(i).name
                                                        for i in range(ref.njnt)]
    np.testing.assert_allclose(m.jnt_range, ref.jnt_range)
