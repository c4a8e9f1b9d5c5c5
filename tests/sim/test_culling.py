"""Which geoms a windowed render draws: the bounding-sphere test against points sampled in
the spheres and projected, and the geoms a box around one target keeps."""

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.sim.culling import spheres_in_view
from vs_mujoco.sim.windowed import frustum_normals

INTR = Intrinsics(fx=410.0, fy=388.0, cx=409.0, cy=297.0, width=800, height=600)


def _sampled_in_box(centre, radius, box, rng, n=4000):
    """Whether some point sampled in the ball projects into ``box`` (image px, half-open;
    pixel x covers [x - 0.5, x + 0.5]) in front of the camera."""
    d = rng.normal(size=(n, 3))
    p = centre + radius * d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(
        0, 1, (n, 1)) ** (1 / 3)
    p = p[p[:, 2] > 1e-6]
    u = INTR.fx * p[:, 0] / p[:, 2] + INTR.cx
    v = INTR.fy * p[:, 1] / p[:, 2] + INTR.cy
    x0, y0, x1, y1 = box
    return bool(np.any((u >= x0 - 0.5) & (u < x1 - 0.5) & (v >= y0 - 0.5) & (v < y1 - 0.5)))


def test_a_sphere_seen_in_a_box_is_never_left_out():
    """Random balls and boxes: wherever a sampled point of a ball projects into the box, the
    test keeps the ball; and it leaves out most balls that no sample reaches (it is not
    always true)."""
    rng = np.random.default_rng(7)
    kept_unseen = unseen = 0
    for _ in range(400):
        centre = rng.uniform([-1.0, -1.0, -0.3], [1.0, 1.0, 2.0])
        radius = rng.uniform(0.01, 0.2)
        x0, y0 = rng.integers(0, 700), rng.integers(0, 500)
        box = (int(x0), int(y0), int(x0 + rng.integers(2, 100)), int(y0 + rng.integers(2, 100)))
        keep = spheres_in_view(centre[None], np.array([radius]),
                               frustum_normals(INTR, box=box))[0]
        if _sampled_in_box(centre, radius, box, rng):
            assert keep, (centre, radius, box)
        else:
            unseen += 1
            kept_unseen += keep
    assert unseen > 300 and kept_unseen < 0.2 * unseen


def _camera_scene(sim):
    """The hand camera's abstract scene at the simulation's pose, the arm left out."""
    import mujoco

    from vs_mujoco.sim.model import ARM_GROUP, VISUAL_GROUP

    scn = mujoco.MjvScene(sim.model, maxgeom=200)
    opt = mujoco.MjvOption()
    opt.geomgroup[ARM_GROUP] = opt.geomgroup[VISUAL_GROUP] = 0
    cam = mujoco.MjvCamera()
    cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, sim.camera_id
    mujoco.mjv_updateScene(sim.model, sim.data, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
    return scn


def test_a_box_around_one_sphere_draws_the_floor_and_that_sphere(spheres_scene, sphere_poses):
    """A box grown 10 px about one sphere's measured ellipse, far from the others: its call
    keeps the floor and that sphere only, and its pixels are the full frame's."""
    import dataclasses

    from vs_mujoco.perception.extraction import detect_targets
    from vs_mujoco.perception.windows import ellipse_box, union_box
    from vs_mujoco.sim.simulation import Simulation

    scene = spheres_scene
    sim = Simulation(dataclasses.replace(scene, camera=dataclasses.replace(
        scene.camera, render_window="exact")))  # the box's pixels are the full frame's
    seen = 0
    for q in sphere_poses:
        sim.set_q(q)
        full = sim.render_camera()
        dets = detect_targets(full, scene.targets)
        boxes = [ellipse_box(d.ellipse_px, 10.0, full.shape) for d in dets]
        for i, b in enumerate(boxes):
            others = [o for j, o in enumerate(boxes) if j != i]
            u = union_box(others)
            if u[0] < b[2] + 60 and b[0] < u[2] + 60 and u[1] < b[3] + 60 and b[1] < u[3] + 60:
                continue  # another sphere within 60 px of the box
            sim.culling.update(sim.data, sim.camera_pose())
            assert sim.culling.count(b) == 1
            keep = sim.culling.keep(_camera_scene(sim), [b])[0]
            objids = [_camera_scene(sim).geoms[k].objid for k in keep]
            assert objids == [sim.model.geom("floor").id,
                              sim.model.geom(f"target_{scene.targets[i].name}").id]
            img, _ = sim.render_boxes([b])
            x0, y0, x1, y1 = b
            np.testing.assert_array_equal(img[y0:y1, x0:x1], full[y0:y1, x0:x1])
            seen += 1
        if seen >= 5:
            break
    sim.close()
    assert seen >= 5


def test_tiles_cutting_through_the_targets_equal_the_full_frame(spheres_scene, sphere_poses):
    """The image in 70 x 50 tiles, one call each (exact route): every tile, with the targets
    its call leaves out, equals the full frame's crop, and some tiles leave a target out
    while others hold part of one."""
    import dataclasses

    from vs_mujoco.sim.simulation import Simulation

    scene = spheres_scene
    W, H = scene.camera.intrinsics.width, scene.camera.intrinsics.height
    tiles = [(x, y, min(x + 70, W), min(y + 50, H)) for x in range(0, W, 70)
             for y in range(0, H, 50)]
    counts = set()
    with Simulation(dataclasses.replace(scene, camera=dataclasses.replace(
            scene.camera, render_window="exact"))) as sim:
        for q in sphere_poses[:3]:
            sim.set_q(q)
            full = sim.render_camera()
            img, _ = sim.render_boxes(tiles)
            np.testing.assert_array_equal(img, full)
            sim.culling.update(sim.data, sim.camera_pose())
            counts |= {sim.culling.count(t) for t in tiles}
    assert 0 in counts and max(counts) >= 1
