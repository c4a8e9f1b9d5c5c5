"""The Panda's visual meshes: converted from COLLADA, loaded by MuJoCo, drawn only in the
external view; the hand camera's images are the same with or without them."""

import json
import warnings

import numpy as np
import pytest
from conftest import render_external_view

from vs_mujoco.scene.robots import PANDA
from vs_mujoco.sim import meshes
from vs_mujoco.sim.model import ARM_GROUP, CAMERA_NAME, VISUAL_GROUP, build_model


@pytest.fixture(scope="module")
def parts():
    p = meshes.visual_parts()
    assert p is not None, "the conversion failed on this machine (trimesh, pycollada?)"
    return p


def test_every_visual_link_is_converted_and_cached(parts):
    links = {link for link, _, _ in meshes.urdf_visuals()}
    assert {p.link for p in parts} == links
    assert all(p.file.is_file() and p.file.suffix == ".obj" for p in parts)
    folder = parts[0].file.parent
    import importlib.metadata

    assert importlib.metadata.version("example-robot-data") in folder.name  # keyed on it
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["format"] == meshes.FORMAT and len(manifest["parts"]) == len(parts)
    assert all(0.0 <= c <= 1.0 for p in parts for c in p.rgba)
    # the Panda's look: white and dark grey parts
    assert any(min(p.rgba[:3]) > 0.85 for p in parts)
    assert any(max(p.rgba[:3]) < 0.3 for p in parts)


def test_converted_meshes_fit_the_collision_meshes(parts):
    """Each link's converted visual parts, as MuJoCo loaded them, span the same box as its
    collision mesh (an independent file of the same link) to within 6 mm."""
    import mujoco

    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.simulation import Simulation

    scene = load_scene("scenes/quick.toml")
    m = build_model(scene, arm_visual=True)
    d = mujoco.MjData(m)
    q = Simulation(scene).data.qpos.copy()
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)

    def world_vertices(g):
        mid = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        return v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]

    checked = 0
    for b in range(m.nbody):
        geoms = np.flatnonzero(m.geom_bodyid == b)
        vis = [g for g in geoms if m.geom_group[g] == VISUAL_GROUP]
        col = [g for g in geoms if m.geom_group[g] == ARM_GROUP
               and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
        if not vis or not col:
            continue
        V = np.vstack([world_vertices(g) for g in vis])
        C = np.vstack([world_vertices(g) for g in col])
        np.testing.assert_allclose(V.min(0), C.min(0), atol=6e-3, err_msg=m.body(b).name)
        np.testing.assert_allclose(V.max(0), C.max(0), atol=6e-3, err_msg=m.body(b).name)
        checked += 1
    assert checked == 9  # link0-7 and the hand (the fingers collide as boxes)


def test_visual_model_has_the_simulations_joints_and_bodies(quick_sim, parts):
    sim, scene = quick_sim
    m = build_model(scene, arm_visual=True)
    assert (m.nq, m.nv, m.nbody, m.nu) == (sim.model.nq, sim.model.nv, sim.model.nbody,
                                           sim.model.nu)
    vis = m.geom_group == VISUAL_GROUP
    assert vis.sum() == len(parts)
    assert np.all(m.geom_contype[vis] == 0) and np.all(m.geom_conaffinity[vis] == 0)
    np.testing.assert_allclose(m.body_mass, sim.model.body_mass)  # no mass added
    # every geom of the simulation's model is there, in the same order, before the new ones
    assert [m.geom(i).name for i in range(m.ngeom) if not vis[i]] == [
        sim.model.geom(i).name for i in range(sim.model.ngeom)]


def test_external_render_shows_the_visual_meshes(quick_sim, parts):
    """The external view with the visual meshes differs from the collision-mesh render on
    the arm, and only there (the floor far from the arm is the same)."""
    from vs_mujoco.sim.simulation import ExternalView

    sim, scene = quick_sim
    a = ExternalView(scene, (320, 240), arm_visual=True)
    b = ExternalView(scene, (320, 240), arm_visual=False)
    try:
        va, vb = a.render(sim.data.qpos), b.render(sim.data.qpos)
        assert a.visual and not b.visual
    finally:
        a.close()
        b.close()
    diff = np.any(va != vb, axis=-1)
    assert diff.sum() > 300
    # white links: many more near-white pixels with the visual meshes
    white = lambda img: int(np.sum(np.all(img > 200, axis=-1)))  # noqa: E731
    assert white(va) > white(vb) + 200
    ys, xs = np.nonzero(diff)
    # the differences form one region around the arm: a bounding box well inside the image
    assert (xs.max() - xs.min()) < 0.8 * 320 and (ys.max() - ys.min()) < 0.95 * 240


def test_hand_camera_images_are_the_same_with_the_visual_meshes(quick_sim, parts):
    """At joint angles where links show in the hand camera's image, its render in the model
    with the visual meshes (hidden from it, as the simulation hides them) equals the
    simulation's render (collision meshes only)."""
    import mujoco

    sim, scene = quick_sim
    m = build_model(scene, arm_visual=True)
    d = mujoco.MjData(m)
    intr = scene.camera.intrinsics
    r = mujoco.Renderer(m, intr.height, intr.width)
    opt = mujoco.MjvOption()
    opt.geomgroup[VISUAL_GROUP] = 0
    cam = m.camera(CAMERA_NAME).id
    rng = np.random.default_rng(3)
    lo, hi = sim.model.jnt_range[[sim.model.joint(n).id for n in PANDA.arm_joints]].T
    seen = 0
    try:
        for _ in range(300):
            sim.set_q(rng.uniform(lo, hi))
            if not sim.arm_may_be_in_view():
                continue
            d.qpos[:] = sim.data.qpos
            mujoco.mj_forward(m, d)
            r.update_scene(d, camera=cam, scene_option=opt)
            img = r.render()
            ref = sim.render_camera()
            np.testing.assert_array_equal(img, ref)
            seen += 1
            if seen == 3:
                break
    finally:
        r.close()
        sim.set_q(scene.initial_q)
    assert seen == 3


def test_cache_is_reused_not_converted_again(parts, monkeypatch):
    meshes.visual_parts.cache_clear()

    def fail(dest):
        raise AssertionError("converted again")

    monkeypatch.setattr(meshes, "convert_visual_meshes", fail)
    try:
        assert meshes.visual_parts() == parts
    finally:
        meshes.visual_parts.cache_clear()


def test_conversion_failure_falls_back_with_one_warning(quick_sim, tmp_path, monkeypatch):
    """Without the converter, the external view draws the collision meshes and says so
    in one line."""

    sim, scene = quick_sim

    def no_trimesh(dest):
        raise ImportError("No module named 'trimesh'")

    monkeypatch.setenv("VS_MUJOCO_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(meshes, "convert_visual_meshes", no_trimesh)
    meshes.visual_parts.cache_clear()
    try:
        view, img, warned = render_external_view(scene, sim.data.qpos)
        msgs = [m for m in warned if "visual meshes" in m]
        assert len(msgs) == 1 and "\n" not in msgs[0] and "trimesh" in msgs[0]
        assert not view.visual and img.shape == (120, 160, 3)
        assert not any((tmp_path / "cache").glob("*/manifest.json"))  # nothing half-written
    finally:
        meshes.visual_parts.cache_clear()


def test_a_cache_of_another_format_is_converted_again(tmp_path, monkeypatch):
    """A manifest whose format is not this version's is a damaged cache: it is converted
    again; where that cannot run, the one-line warning names the damage and the fallback."""
    import json

    monkeypatch.setenv("VS_MUJOCO_CACHE", str(tmp_path / "cache"))
    folder = meshes.cache_folder()
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps({"format": meshes.FORMAT + 1,
                                                      "parts": []}))

    def no_trimesh(dest):
        raise ImportError("No module named 'trimesh'")

    monkeypatch.setattr(meshes, "convert_visual_meshes", no_trimesh)
    meshes.visual_parts.cache_clear()
    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            assert meshes.visual_parts() is None
        msgs = [str(x.message) for x in w if "visual meshes" in str(x.message)]
        assert len(msgs) == 1 and "\n" not in msgs[0]
        assert f"the cache {folder} is damaged" in msgs[0]
        assert f"[format] is {meshes.FORMAT + 1}" in msgs[0] and "collision meshes" in msgs[0]
    finally:
        meshes.visual_parts.cache_clear()
