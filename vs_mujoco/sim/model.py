"""Build the MuJoCo model of a scene: the URDF arm, the hand camera, targets and obstacles.

The arm is the scene's (``scene.robot``, a :class:`~vs_mujoco.scene.robots.RobotDescription`),
from the same URDF as :class:`vs_mujoco.sim.robot.Kinematics` (MuJoCo's URDF importer,
collision STL meshes for drawing). Its locked joints are removed (the Panda's fingers welded
closed, as Pinocchio locks them). Each arm joint has a velocity servo
``force = kv (qdot_cmd - qdot)`` with gravity compensation on every body, the URDF's effort as
force limit and its velocity limit as control range; the joint position limits are enforced
by MuJoCo's joint limits.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import R_MJCAM_CVCAM, quat_wxyz_from_matrix
from vs_mujoco.geometry.primitives import Circle
from vs_mujoco.perception.sensor import render_intrinsics
from vs_mujoco.scene.colours import material_rgba
from vs_mujoco.scene.robots import RobotDescription
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.robot import urdf_joint_limits, urdf_text

if TYPE_CHECKING:
    import mujoco

__all__ = ["ARM_GROUP", "VISUAL_GROUP", "CAMERA_NAME", "MAX_SLICES", "MIN_SLICES",
           "PATH_RADIUS_FACTOR", "TESSELLATION_TOLERANCE_PX", "largest_sphere_radius_px",
           "outline_deviation_px", "sphere_tessellation", "DISC_HALF_THICKNESS",
           "EXTERNAL_CAMERA", "EXTERNAL_RESOLUTION", "MODELS_DIR", "model_xml",
           "RING_SEGMENTS", "SCENE_BASE", "annulus_mesh", "build_model", "build_spec",
           "principal_pixel_offset"]

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
SCENE_BASE = "scene_base.xml"
CAMERA_NAME = "hand_camera"
EXTERNAL_CAMERA = "external"
DISC_HALF_THICKNESS = 5e-5  # [m]; its edge shows < 0.1 px at 0.3 m
RING_SEGMENTS = 512  # polygon sides of a ring's outline
EXTERNAL_RESOLUTION = (640, 480)
#: Largest distance [px] of a rendered sphere's polygonal outline from the true outline.
TESSELLATION_TOLERANCE_PX = 0.05
#: The largest projected sphere radius at either end of the task, grown by this factor, is the
#: radius the tessellation is chosen for (a sphere may look larger on the way; the loop
#: reports it when one does).
PATH_RADIUS_FACTOR = 1.25
#: Bounds on the sphere tessellation's slices (its stacks are half as many).
MIN_SLICES, MAX_SLICES = 24, 720
#: The tessellation where the ends' views cannot be computed (the loader reports the scene).
FALLBACK_TESSELLATION = (160, 96)
#: MuJoCo geom group of the arm's geoms (the targets, obstacles and floor are in group 0).
#: Both groups are visible by default; the hand camera's render leaves the arm's out whenever
#: none of its geoms can be in view (:meth:`vs_mujoco.sim.simulation.Simulation.render_camera`).
ARM_GROUP = 1
#: MuJoCo geom group of the arm's visual meshes (:mod:`vs_mujoco.sim.meshes`), present only in a
#: model built for the external view; the hand camera never draws this group.
VISUAL_GROUP = 2


def _base_xml() -> str:
    path = MODELS_DIR / SCENE_BASE
    if not path.is_file():
        from vs_mujoco.exceptions import DependencyError

        raise DependencyError(f"{path} is missing: vs_mujoco runs from its repository; install "
                              "it with 'pip install -e .' from a full checkout")
    return path.read_text()


def _arm_spec(robot: RobotDescription) -> mujoco.MjSpec:
    import mujoco

    text = re.sub(r"(<robot[^>]*>)", r"\1<mujoco><compiler strippath='false' "
                  r"discardvisual='true' fusestatic='false' balanceinertia='true'/></mujoco>",
                  urdf_text(robot), count=1)
    return mujoco.MjSpec.from_string(text)


def build_spec(scene: Scene, arm_visual: bool = False) -> mujoco.MjSpec:
    """The scene as an ``mujoco.MjSpec`` (not compiled).

    With ``arm_visual``, the arm's visual meshes (:func:`vs_mujoco.sim.meshes.visual_parts`) are
    added in geom group :data:`VISUAL_GROUP` (no collision, no mass) for the external view;
    the model's joints, bodies and every other geom are the same as without.
    """
    import mujoco

    spec = mujoco.MjSpec.from_string(_base_xml())
    _attach_arm(spec, scene.robot, arm_visual)
    render_intr = render_intrinsics(scene.camera)  # wider than the image under distortion
    _set_render_quality(spec, scene, render_intr)
    _add_velocity_servos(spec, scene.robot)
    _add_cameras(spec, scene, render_intr)
    _add_targets(spec, scene)
    return spec


def _attach_arm(spec: mujoco.MjSpec, robot: RobotDescription, arm_visual: bool) -> None:
    """The URDF arm, its locked joints welded, gravity-compensated, its geoms in
    :data:`ARM_GROUP` (and its visual meshes with ``arm_visual``), attached to the world by
    its root link."""
    import mujoco

    arm = _arm_spec(robot)
    for j in list(arm.joints):
        if j.name in robot.locked_joints:
            arm.delete(j)
    for b in arm.bodies:
        b.gravcomp = 1.0
    for g in arm.geoms:
        g.group = ARM_GROUP
    for j in arm.joints:
        j.armature = robot.joint_armature
    if arm_visual:
        _add_visual_meshes(arm, robot)
    frame = spec.worldbody.add_frame()
    # Names are kept as in the URDF on purpose (no prefix); silence MuJoCo's note about it.
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            frame.attach_body(arm.body(robot.root_link), "", "")
    finally:
        mujoco.set_mju_user_warning(previous)


def _set_render_quality(spec: mujoco.MjSpec, scene: Scene, render_intr: Intrinsics) -> None:
    """The offscreen buffer (room for the hand camera's render and the external view),
    multisampling, and the sphere tessellation chosen for the task's largest sphere image."""
    ms = max(render_intr.width, EXTERNAL_RESOLUTION[0])
    spec.visual.global_.offwidth = max(ms, 800)
    spec.visual.global_.offheight = max(render_intr.height, EXTERNAL_RESOLUTION[1], 600)
    spec.visual.quality.offsamples = 4 if scene.camera.multisample else 0
    r = largest_sphere_radius_px(scene)
    ns, nst = (FALLBACK_TESSELLATION if r is None
               else sphere_tessellation(PATH_RADIUS_FACTOR * r))
    spec.visual.quality.numslices, spec.visual.quality.numstacks = ns, nst


def _add_velocity_servos(spec: mujoco.MjSpec, robot: RobotDescription) -> None:
    """A velocity servo per arm joint (gain: the description's ``servo_kv``), its control
    range the URDF's velocity limit and its force range the URDF's effort."""
    import mujoco

    limits = urdf_joint_limits(robot)
    for i, name in enumerate(robot.arm_joints):
        act = spec.add_actuator()
        act.name = f"{name}_velocity"
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_velocity(kv=float(robot.servo_kv[i]))
        act.ctrllimited = 1
        act.ctrlrange = [-limits[name]["velocity"], limits[name]["velocity"]]
        act.forcelimited = 1
        act.forcerange = [-limits[name]["effort"], limits[name]["effort"]]


def _add_cameras(spec: mujoco.MjSpec, scene: Scene, render_intr: Intrinsics) -> None:
    """The hand camera (its pose and the pinhole render's intrinsics) and the fixed external
    camera."""
    # The hand camera: OpenCV pose from the scene, converted to MuJoCo's axes here, once.
    T = scene.camera.T_hand_camera
    cam = spec.body(scene.robot.flange).add_camera()
    cam.name = CAMERA_NAME
    cam.pos = T[:3, 3]
    cam.quat = quat_wxyz_from_matrix(T[:3, :3] @ R_MJCAM_CVCAM)
    _set_intrinsics(cam, render_intr)

    ext = spec.worldbody.add_camera()
    ext.name = EXTERNAL_CAMERA
    # Look at the middle of the arm and the targets, from the front-right, above.
    centre = 0.6 * np.mean([t.center for t in scene.targets], axis=0) + 0.4 * np.array(
        [0.2, 0.0, 0.6])
    _look_at(ext, eye=centre + np.array([1.05, -1.25, 0.7]), target=centre)
    ext.fovy = 45.0


def _add_targets(spec: mujoco.MjSpec, scene: Scene) -> None:
    """The targets (emissive spheres and flat rings, no collision) and the obstacles (dark
    spheres, no collision)."""
    import mujoco

    for i, t in enumerate(scene.targets):
        mat = spec.add_material()
        mat.name = f"target{i}"
        mat.rgba = material_rgba(t.color)  # lit without clipping: vs_mujoco.scene.colours
        mat.emission = 1.0
        mat.specular = 0.0
        mat.shininess = 0.0
        g = spec.worldbody.add_geom()
        g.name = f"target_{t.name}"
        g.material = mat.name
        g.contype = g.conaffinity = 0
        g.pos = t.center
        if isinstance(t, Circle):
            mesh = spec.add_mesh()
            mesh.name = f"ring{i}"
            verts, faces = annulus_mesh(t.radius, t.radius - t.width, DISC_HALF_THICKNESS)
            mesh.uservert = verts.ravel().tolist()
            mesh.userface = faces.ravel().tolist()
            g.type = mujoco.mjtGeom.mjGEOM_MESH
            g.meshname = mesh.name
            g.quat = _quat_z_to(t.normal)
        else:
            g.type = mujoco.mjtGeom.mjGEOM_SPHERE
            g.size = [t.radius, 0, 0]
    for i, o in enumerate(scene.obstacles):
        g = spec.worldbody.add_geom()
        g.name = f"obstacle{i}"
        g.type = mujoco.mjtGeom.mjGEOM_SPHERE
        g.size = [o.radius, 0, 0]
        g.pos = o.center
        g.rgba = [0.15, 0.15, 0.15, 1.0]
        g.contype = g.conaffinity = 0


def annulus_mesh(r_out: float, r_in: float, half_thickness: float,
                 n: int = RING_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """A flat ring (annulus) in the z = 0 plane as a closed triangle mesh.

    The outline is a regular ``n``-gon whose vertices lie at radius ``r (pi/n) / sin(pi/n)``:
    the distance from the centre averaged along the polygon's edges (over the edge's angle,
    ``R sin(pi/n) / (pi/n)`` for the chord) then equals r, and the outline is off a true
    circle by < 2e-5 r for n = 512. Every face is wound outwards (counter-clockwise seen from
    outside the material). Returns vertices (4n, 3) and faces (8n, 3).
    """
    k = (np.pi / n) / np.sin(np.pi / n)
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], -1)
    verts = []
    for r in (r_out * k, max(r_in, 0.0) * k):
        for z in (half_thickness, -half_thickness):
            verts.append(np.column_stack([r * ring, np.full(n, z)]))
    V = np.concatenate(verts)  # blocks: outer-top, outer-bottom, inner-top, inner-bottom
    ot, ob, it, ib = (np.arange(n) + j * n for j in range(4))
    nx = lambda x: np.roll(x, -1)  # noqa: E731
    faces = []
    for p0, p1, q0, q1, out in ((ot, nx(ot), it, nx(it), True),  # top face, +z
                                (ob, nx(ob), ib, nx(ib), False),  # bottom face, -z
                                (ot, nx(ot), ob, nx(ob), False),  # outer wall, away from axis
                                (it, nx(it), ib, nx(ib), True)):  # inner wall, to the axis
        if out:
            faces += [np.stack([p0, p1, q1], -1), np.stack([p0, q1, q0], -1)]
        else:
            faces += [np.stack([p0, q1, p1], -1), np.stack([p0, q0, q1], -1)]
    return V, np.concatenate(faces).astype(np.int32)


def outline_deviation_px(radius_px: float, numslices: int, numstacks: int) -> float:
    """Upper bound [px] on the distance between the outline of MuJoCo's tessellated sphere
    (a latitude-longitude grid of ``numslices`` x ``numstacks`` facets, vertices on the
    sphere) and the true outline, for a sphere whose outline has radius ``radius_px``.

    The outline of the polyhedron is the hull of its projected vertices; two neighbours on it
    are at most one facet diagonal apart, an angle of at most 2 pi / numslices in longitude
    and pi / numstacks in latitude, and the chord between them dips below the sphere by at
    most ``r (1 - cos(pi / numslices) cos(pi / (2 numstacks)))``.
    """
    return float(radius_px * (1.0 - np.cos(np.pi / numslices)
                              * np.cos(np.pi / (2.0 * numstacks))))


def sphere_tessellation(radius_px: float, tol_px: float = TESSELLATION_TOLERANCE_PX
                        ) -> tuple[int, int]:
    """The fewest (numslices, numstacks = numslices / 2) whose outline deviation for a sphere
    of outline radius ``radius_px`` is at most ``tol_px``, within [MIN_SLICES, MAX_SLICES]."""
    ns = MIN_SLICES
    while ns < MAX_SLICES and outline_deviation_px(radius_px, ns, ns // 2) > tol_px:
        ns += 2
    return ns, ns // 2


def largest_sphere_radius_px(scene: Scene) -> float | None:
    """The largest semi-axis [px] of a sphere's (target's or obstacle's) image at either end
    of the task (initial joints, and the desired joints or displacement: forward kinematics
    only; a sphere not in front of the camera at an end is skipped there); 0 without spheres,
    None when the ends cannot be computed."""
    from vs_mujoco.exceptions import VsMujocoError
    from vs_mujoco.geometry.primitives import Sphere
    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.sim.robot import Kinematics

    spheres = [t for t in scene.targets if not isinstance(t, Circle)]
    spheres += [Sphere(f"obstacle{i}", o.center, o.radius, (0.0, 0.0, 0.0))
                for i, o in enumerate(scene.obstacles)]
    if not spheres:
        return 0.0
    try:
        kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
        T_wi = kin.camera_pose(scene.initial_q)
        T_wd = (kin.camera_pose(scene.desired.q) if scene.desired.q is not None
                else T_wi @ scene.desired.T_initial_desired)
    except (VsMujocoError, ValueError, TypeError, np.linalg.LinAlgError):
        return None
    out = 0.0
    for T in (T_wi, T_wd):
        for sph in spheres:
            try:
                (p,) = project_targets([sph], T)
            except (VsMujocoError, ValueError, np.linalg.LinAlgError):
                continue
            out = max(out, p.ellipse.to_pixels(scene.camera.intrinsics).semi_axes[0])
    return out


def build_model(scene: Scene, arm_visual: bool = False) -> mujoco.MjModel:
    """Compile the scene to an ``mujoco.MjModel`` (``arm_visual``: see :func:`build_spec`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return build_spec(scene, arm_visual).compile()


def model_xml(scene: Scene) -> str:
    """The scene's compiled MJCF as a string (the arm's names kept as in its URDF, without
    MuJoCo's note about an attachment with no prefix)."""
    spec = build_spec(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        spec.compile()
        return str(spec.to_xml())


def _add_visual_meshes(arm: mujoco.MjSpec, robot: RobotDescription) -> None:
    """Add the converted visual meshes to the arm's bodies; nothing where they are
    unavailable (:func:`vs_mujoco.sim.meshes.visual_parts` warned; the model then has no geom in
    :data:`VISUAL_GROUP`)."""
    import mujoco

    from vs_mujoco.sim.meshes import visual_parts

    parts = visual_parts(robot)
    for i, p in enumerate(parts or ()):
        mesh = arm.add_mesh()
        mesh.name = f"visual_{i}"
        mesh.file = str(p.file)
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        g = arm.body(p.link).add_geom()
        g.name = f"visual_{i}_{p.link}"
        g.type = mujoco.mjtGeom.mjGEOM_MESH
        g.meshname = mesh.name
        g.group = VISUAL_GROUP
        g.contype = g.conaffinity = 0
        g.mass = 0.0
        g.rgba = list(p.rgba)


def _set_intrinsics(cam: mujoco.MjsCamera, intr: Intrinsics) -> None:
    """Pinhole intrinsics from pixel focal lengths and principal point (see
    :func:`principal_pixel_offset` for the principal point's sign)."""
    W, H = intr.width, intr.height
    cam.resolution = [W, H]
    cam.sensor_size = [W * 1e-5, H * 1e-5]  # any size: only the pixel ratios matter
    cam.focal_pixel = [intr.fx, intr.fy]
    cam.principal_pixel = [*principal_pixel_offset(intr)]


def principal_pixel_offset(intr: Intrinsics) -> tuple[float, float]:
    """MuJoCo ``principalpixel`` for an OpenCV principal point (cx, cy), pixel-centre origin.

    Measured, not read: rendered markers land at ``u = fx X + cx`` (rows top-down as
    ``Renderer.render`` returns them) when the offset is *image centre minus principal point*,
    ``((W-1)/2 - cx, (H-1)/2 - cy)``, the opposite of the sign a first reading suggests, with the
    image centre at (W-1)/2 in OpenCV's pixel-centre convention. Checked to 0.1 px by
    tests/sim/test_simulation.py::test_rendered_markers_land_where_K_says.
    """
    W, H = intr.width, intr.height
    return ((W - 1) / 2.0 - intr.cx, (H - 1) / 2.0 - intr.cy)


def _quat_z_to(n: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) rotating +z onto the unit vector n."""
    from scipy.spatial.transform import Rotation

    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s = np.linalg.norm(axis)
    ang = np.arctan2(s, float(z @ n))
    rot = Rotation.from_rotvec(axis / s * ang) if s > 1e-12 else (
        Rotation.identity() if n[2] > 0 else Rotation.from_rotvec([np.pi, 0, 0]))
    x, y, zq, w = rot.as_quat()
    return np.array([w, x, y, zq])


def _look_at(cam: mujoco.MjsCamera, eye: np.ndarray, target: np.ndarray) -> None:
    """Place a MuJoCo camera at ``eye`` looking at ``target`` with world z up in the image."""
    f = target - eye
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    R = np.stack([right, up, -f], axis=1)  # MuJoCo camera axes in world
    cam.pos = eye
    cam.quat = quat_wxyz_from_matrix(R)
