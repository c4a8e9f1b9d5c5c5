"""Seeded random scenes for benchmarks: 2-3 circles or 3 spheres in front of the arm.

:func:`random_scene` draws an initial arm configuration near the paper's, targets in front of
its camera, and a desired camera displacement (rotation up to ``max_angle_deg``, translation up
to ``max_translation_m``) that keeps every target in view; the result is written as a scene
file and validated by the normal loader and :func:`vs_mujoco.sim.views.resolve_views` (reachable
inside the joint limits, every target in view and, for spheres, unoccluded at both ends), and
the planner's margins must hold at both ends with room to spare (``END_SLACK``; else no path
could be feasible once the ends are estimated), both arm
configurations must lie outside the controller's damped region around singularities
(:data:`vs_mujoco.servo.control.SINGULAR_REGION`: the arm cannot follow a twist precisely there),
and
every target must be extracted cleanly from the rendered images at both ends (a ring hidden
in part by another by at most half the extraction's limit: ``END_OCCLUDED_SHARE``).
The same (kind, seed, resolution) always gives the same file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import InvalidArgumentError, SceneError, VsMujocoError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import make_transform, matrix_to_rotvec, transform_from_rotvec
from vs_mujoco.outputs.atomic import write_text
from vs_mujoco.planning.reach import Reach
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.robots import DEFAULT_ROBOT, PANDA, RobotDescription
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo.control import SINGULAR_REGION
from vs_mujoco.sim.robot import REACH_SLACK_M, Kinematics
from vs_mujoco.sim.views import Views, resolve_views

__all__ = ["BASE_Q", "COLORS", "END_OCCLUDED_SHARE", "END_SLACK", "FEATURE_NOISE_PX",
           "MIN_RING_ASPECT", "MIN_RING_SEMI_AXIS_PX", "default_kinematics",
           "extraction_failures", "generated_intrinsics", "initial_configuration",
           "look_at_rotation", "random_scene", "scene_draw", "write_valid_scene"]

#: the Panda's initial arm configurations the draws start from (the paper scenes'; each
#: robot's are its description's ``base_configurations``).
BASE_Q = tuple(np.array(q) for q in PANDA.base_configurations)
COLORS = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
#: rings at either end must have a minor semi-axis of at least this many px and this share of
#: the major one (an edge-on ring's band is too thin to extract).
MIN_RING_SEMI_AXIS_PX = 8.0
#: the planner's margins must hold at both ends by this much (per unit): the planner sees the
#: ends through the noisy VVS estimate and target model, so an end feasible by a fraction of
#: a pixel can leave no feasible plan
END_SLACK = {"px": 3.0, "m": 0.005}
MIN_RING_ASPECT = 0.35
#: a ring partly hidden by another at either end may have at most this share of the
#: extraction's limit (:data:`vs_mujoco.perception.extraction.MAX_OCCLUDED_FRACTION`) of its
#: outline hidden: the hidden share moves quickly between frames a few mm apart, and a ring
#: that starts near the limit is soon lost
END_OCCLUDED_SHARE = 0.5


def look_at_rotation(z_axis: np.ndarray, roll: float) -> np.ndarray:
    """The rotation (3, 3) of a camera whose optical axis (z) points along ``z_axis`` (3,),
    its x axis orthogonal to the frame's y axis (the frame's x where ``z_axis`` is along y),
    then rolled by ``roll`` [rad] about its optical axis."""
    z = z_axis / np.linalg.norm(z_axis)
    x = np.cross([0.0, 1.0, 0.0], z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return R @ Rotation.from_rotvec([0.0, 0.0, roll]).as_matrix()


def initial_configuration(rng: np.random.Generator, kin: Kinematics
                          ) -> tuple[np.ndarray, np.ndarray]:
    """An initial arm configuration near one of the robot's base configurations (the Panda's:
    the paper scenes'), q0 (n,) [rad], and its camera pose T_world_camera (4, 4)."""
    base = kin.robot.base_configurations
    q0 = (np.array(base[rng.integers(len(base))])
          + rng.normal(0, kin.robot.config_sigma, kin.nq))
    q0 = np.clip(q0, kin.q_lower + 0.1, kin.q_upper - 0.1)
    return q0, kin.camera_pose(q0)


def scene_draw(q0: np.ndarray, T_wc: np.ndarray, targets: list[dict], T_cd: np.ndarray
               ) -> dict:
    """A scene draw (what :func:`write_valid_scene`'s ``draw`` returns) from targets given in
    the initial camera frame (dicts: kind, center, radius, and normal for circles) and the
    desired camera in it, T_cd (4, 4)."""
    world = []
    for t in targets:
        w = dict(t)
        w["center"] = T_wc[:3, :3] @ t["center"] + T_wc[:3, 3]
        if "normal" in t:
            w["normal"] = T_wc[:3, :3] @ t["normal"]
        world.append(w)
    return {"q0": q0, "targets": world, "rotvec": matrix_to_rotvec(T_cd[:3, :3]),
            "translation": T_cd[:3, 3]}


def _draw(kind: str, rng: np.random.Generator, kin: Kinematics, max_angle: float,
          max_t: float) -> dict:
    q0, T_wc = initial_configuration(rng, kin)
    n = 3 if kind == "spheres" else int(rng.integers(2, 4))
    # targets in the initial camera frame: near the optical axis, 0.35-0.6 m away
    centroid = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04),
                         rng.uniform(0.4, 0.55)])
    targets = []
    for _ in range(n):
        c = centroid + rng.uniform(-1, 1, 3) * [0.12, 0.09, 0.08]
        if kind == "spheres":
            targets.append({"kind": "sphere", "center": c, "radius": rng.uniform(0.025, 0.04)})
        else:
            nrm = Rotation.from_rotvec(rng.normal(size=3) * 0.5).apply([0, 0, -1.0])
            targets.append({"kind": "circle", "center": c, "normal": nrm,
                            "radius": rng.uniform(0.04, 0.07)})
    # desired camera: moved by up to max_t, looking back at the centroid, rolled; the total
    # rotation kept under max_angle
    for _ in range(50):
        d = rng.normal(size=3)
        d *= rng.uniform(0.3, 1.0) * max_t / np.linalg.norm(d)
        R = look_at_rotation(centroid - d, rng.uniform(-0.5, 0.5) * max_angle)
        if np.linalg.norm(matrix_to_rotvec(R)) <= max_angle:
            break
    else:
        raise SceneError("<random>", "desired", "no displacement within the angle bound")
    return scene_draw(q0, T_wc, targets, make_transform(R, d))


#: the feature noise [px] (half-width of the uniform noise) the generated scenes are written with
FEATURE_NOISE_PX = 0.5


def generated_intrinsics(resolution: tuple[int, int]) -> Intrinsics:
    """The true K the generated scenes of ``resolution`` (W, H) [px] are written with."""
    W, H = resolution
    f = 0.62 * W
    return Intrinsics(f, f, (W - 1) / 2, (H - 1) / 2, W, H)


def _toml(name: str, kind: str, seed: int, draw: dict, res: tuple[int, int],
          time_limit: float, description: str | None = None,
          robot: RobotDescription = DEFAULT_ROBOT) -> str:
    W, H = res
    f = 0.62 * W
    fmt = ", ".join

    def v(a: np.ndarray) -> str:
        return "[" + fmt(f"{x:.6f}" for x in a) + "]"

    lines = [f'name = "{name}"',
             'description = "' + (description or f"Random {kind} scene, seed {seed} "
                                  "(vs_mujoco.studies.random_scenes).") + '"', "",
             "[camera]", f"resolution = [{W}, {H}]",
             f"intrinsics = [[{f:.3f}, 0, {(W - 1) / 2:.3f}], [0, {f:.3f}, {(H - 1) / 2:.3f}], "
             "[0, 0, 1]]",
             f"intrinsics_estimate = [[{1.005 * f:.3f}, 0, {(W - 1) / 2 + 0.01 * W:.3f}], "
             f"[0, {0.995 * f:.3f}, {(H - 1) / 2 - 0.01 * H:.3f}], [0, 0, 1]]",
             f"feature_noise_px = {FEATURE_NOISE_PX}", f"seed = {seed}", ""]
    for i, t in enumerate(draw["targets"]):
        lines += ["[[targets]]", f'kind = "{t["kind"]}"', f'name = "{t["kind"]}{i}"',
                  f"center = {v(t['center'])}", f"radius = {t['radius']:.5f}",
                  f"color = {list(COLORS[i])}"]
        if "normal" in t:
            lines.append(f"normal = {v(t['normal'] / np.linalg.norm(t['normal']))}")
        lines.append("")
    model = [] if robot == DEFAULT_ROBOT else [f'model = "{robot.name}"']
    lines += ["[robot]", *model, f"initial_q = {v(draw['q0'])}", "", "[desired]",
              f"displacement = {{ rotation_vector = {v(draw['rotvec'])}, translation = "
              f"{v(draw['translation'])} }}", "", "[planner]",
              "segment_length = 0.03", f"fov_margin_px = {max(2.0, 0.01 * W):.1f}",
              "occlusion_margin_px = 1.0", "max_restarts = 4", "", "[controller]",
              "gain = 3.0", f"time_limit = {time_limit}", ""]
    return "\n".join(lines)


def _end_margins(scene: Scene, views: Views) -> list[str]:
    """The planner's constraints violated at either end of the task (no path can fix those)."""
    from vs_mujoco.geometry.path import PolynomialPath
    from vs_mujoco.geometry.targets import targets_in_frame
    from vs_mujoco.planning.certify import margins
    from vs_mujoco.planning.scene_planner import planning_problem

    prob = planning_problem(scene, targets_in_frame(scene.targets, views.T_world_initial),
                            views)
    ms = margins(PolynomialPath(views.T_initial_desired, 2, 2), prob, np.array([0.0, 1.0]))
    # with room to spare: the planner sees the ends through the noisy estimate and model
    bad = [f"{k} ({np.min(v):.3g} {u} < {END_SLACK[u]:g})" for k, (v, u) in ms.items()
           if np.min(v) < END_SLACK[u]]
    # both ends outside the controller's damped region around singular configurations
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    for which, q in (("initial", views.q_initial), ("desired", views.q_desired)):
        smin = kin.jacobian_smin(q)
        if smin < SINGULAR_REGION:
            bad.append(f"the {which} arm configuration is near a singularity (smallest "
                       f"singular value of the camera Jacobian {smin:.3f} < {SINGULAR_REGION})")
    # rings must be seen well enough to be extracted: not too oblique, not too small
    from vs_mujoco.geometry.targets import project_targets

    intr = scene.camera.intrinsics
    for T in (views.T_world_initial, views.T_world_desired):
        for g, p in zip(scene.targets, project_targets(scene.targets, T), strict=True):
            if g.kind == "circle":
                A, B = p.ellipse.to_pixels(intr).semi_axes
                if B < MIN_RING_SEMI_AXIS_PX or B < MIN_RING_ASPECT * A:
                    bad.append(f"{g.name} seen too obliquely or too small ({A:.1f} x {B:.1f} px)")
    return bad


def extraction_failures(scene: Scene, views: Views) -> list[str]:
    """Targets not cleanly extracted from the rendered images at either end, or hidden by
    another beyond ``END_OCCLUDED_SHARE`` of the extraction's limit."""
    from vs_mujoco.perception.extraction import MAX_OCCLUDED_FRACTION, detect_targets
    from vs_mujoco.sim.simulation import Simulation

    bad = []
    with Simulation(scene) as sim:
        for which, q in (("initial", views.q_initial), ("desired", views.q_desired)):
            sim.set_q(q)
            dets = detect_targets(sim.render_camera(), scene.targets,
                                  options=sim.extraction_options)
            for g, d in zip(scene.targets, dets, strict=True):
                limit = END_OCCLUDED_SHARE * MAX_OCCLUDED_FRACTION.get(g.kind, 0.0)
                if not d.ok:
                    bad.append(f"{d.name} {d.status} in the {which} image")
                elif d.occluded_fraction > limit:
                    bad.append(f"{d.name} {d.occluded_fraction:.0%} hidden by another target "
                               f"in the {which} image (at most {limit:.0%} at the ends)")
    return bad


def random_scene(kind: str, seed: int, out_dir: Path, resolution: tuple[int, int] = (320, 240),
                 max_angle_deg: float = 60.0, max_translation_m: float = 0.4,
                 time_limit: float = 30.0, attempts: int = 200,
                 render_check: bool = True, robot: RobotDescription = DEFAULT_ROBOT) -> Path:
    """Write a valid random scene ``<kind>_<seed>.toml`` into ``out_dir`` for ``robot``;
    return its path.

    With ``render_check`` the scene must also render with every target cleanly extracted
    (status ``ok``) at both ends.

    Raises:
        SceneError: no valid scene in ``attempts`` draws (message says what failed last).
    """
    if kind not in ("spheres", "circles"):
        raise InvalidArgumentError(f"kind must be 'spheres' or 'circles', got {kind!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([seed, 0 if kind == "spheres" else 1])
    kin = default_kinematics(robot)
    return write_valid_scene(
        f"{kind}_{seed:05d}", kind, seed, out_dir, resolution, time_limit, attempts,
        lambda: _draw(kind, rng, kin, np.deg2rad(max_angle_deg), max_translation_m),
        render_check=render_check, robot=robot)


def default_kinematics(robot: RobotDescription = DEFAULT_ROBOT) -> Kinematics:
    """The robot model of every generated scene of ``robot`` (its default hand-eye pose: the
    scenes have no [camera.hand_eye] table)."""
    return Kinematics(transform_from_rotvec(np.array(robot.hand_eye_rotvec),
                                            np.array(robot.hand_eye_translation)), robot)


def write_valid_scene(name: str, kind: str, seed: int, out_dir: Path,
                      resolution: tuple[int, int], time_limit: float, attempts: int,
                      draw: Callable[[], dict], *, render_check: bool = True,
                      check: Callable[[Scene, Views], list[str]] | None = None,
                      description: Callable[[dict], str] | None = None,
                      robot: RobotDescription = DEFAULT_ROBOT) -> Path:
    """Draw (``draw()``, which may raise SceneError to ask for another) until a scene passes
    the loader, :func:`~vs_mujoco.sim.views.resolve_views`, the end checks (margins with room,
    singularities), ``check`` (a family's own property: a list of what fails) and, with
    ``render_check``, clean extraction at both ends; write it as ``<name>.toml`` (for
    ``robot``: ``draw`` draws its configurations).

    Raises:
        SceneError: no valid scene in ``attempts`` draws (the message says what failed last).
    """
    kin = default_kinematics(robot)
    reach = kin.camera_reach_m() + REACH_SLACK_M
    wrist = Reach(kin.shoulder(), kin.wrist_in_camera(), kin.wrist_reach_m() + REACH_SLACK_M)
    path = Path(out_dir) / f"{name}.toml"
    last = ""
    for _ in range(attempts):
        try:
            d = draw()
        except SceneError as e:
            last = str(e)
            continue
        # a desired camera farther from the shoulder than the arm reaches: refused before the
        # IK, which spends most of a family's generation time failing on such draws (the IK
        # would fail: the scenes are the same as without these checks)
        T_des = kin.camera_pose(d["q0"]) @ transform_from_rotvec(d["rotvec"], d["translation"])
        far = float(np.linalg.norm(T_des[:3, 3] - kin.shoulder()))
        if far > reach:
            last = (f"the desired camera is {far:.3f} m from the arm's shoulder, beyond its "
                    f"reach ({reach:.3f} m)")
            continue
        # its wrist point likewise (whatever the last joint does): most of the draws the IK
        # would
        # fail on, refused at a fraction of its cost
        far = wrist.distance(T_des)
        if far > wrist.radius:
            last = (f"the desired camera's wrist point is {far:.3f} m from the arm's "
                    f"shoulder, beyond its reach ({wrist.radius:.3f} m)")
            continue
        write_text(path, _toml(name, kind, seed, d, resolution, time_limit,
                               description(d) if description else None,
                               robot))  # whole or absent
        try:
            scene = load_scene(path)
            views = resolve_views(scene, kin)
            bad = _end_margins(scene, views)
            if not bad and check is not None:
                bad = check(scene, views)
            if not bad and render_check:
                bad = extraction_failures(scene, views)
            if not bad:
                return path
            last = f"{bad}"
        except VsMujocoError as e:
            last = str(e)
    path.unlink(missing_ok=True)
    raise SceneError(str(path), "random", f"no valid scene in {attempts} draws; last: {last}")
