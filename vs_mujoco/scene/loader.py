"""Scene files: TOML in, a validated, immutable :class:`Scene` out.

Every field is checked at this boundary; errors are :class:`~vs_mujoco.exceptions.SceneError`
naming the file, the field and the fix. World frame: the robot base frame (z up), metres,
radians. Geometry checks that need the robot (joint limits, reachability, targets in view)
are done by :func:`vs_mujoco.sim.views.resolve_views`.

The documentation describes the schema.
"""

from __future__ import annotations

import hashlib
import stat
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.exceptions import SceneError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FEATURE_SETS
from vs_mujoco.geometry.frames import transform_from_rotvec
from vs_mujoco.geometry.primitives import Circle, Obstacle, Sphere, Target
from vs_mujoco.scene.colours import noise_box_margin, noise_conflict, palette_conflict
from vs_mujoco.scene.fields import FieldReader, config_table, toml_value
from vs_mujoco.scene.robots import RobotDescription, read_robot
from vs_mujoco.scene.settings import (
    MAX_FRAMES,
    RENDER_WINDOWS,
    CameraConfig,
    ControllerConfig,
    DesiredConfig,
    EstimationConfig,
    FeatureConfig,
    PlannerConfig,
    Scene,
)

__all__ = ["MAX_TARGETS", "load_scene"]

#: most targets a scene may hold (the extraction labels pixels with an int8; in practice the
#: colours run out first: each must be told apart from the others, :mod:`vs_mujoco.scene.colours`)
MAX_TARGETS = 24
#: largest target radius, obstacle distance and |centre| accepted [m]
MAX_SIZE_M = 10.0
MAX_DISTANCE_M = 100.0
#: how far a target may reach below the floor plane (z = 0) [m]: the floor hides what is below
FLOOR_TOLERANCE_M = 1e-6
#: a circle's normal is normalised when its norm is within this of 1 (with a warning when it
#: is off by more than NORMAL_SILENT), else rejected
NORMAL_TOLERANCE = 1e-3
NORMAL_SILENT = 1e-5  # the rounding of components given to 6 digits
#: largest scene file read [bytes]
MAX_SCENE_BYTES = 1_000_000


#: the default colours, in order (the first six are the saturated primaries and secondaries)
_COLORS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 0.0),
           (1.0, 0.0, 1.0), (0.0, 1.0, 1.0), (1.0, 0.5, 0.0), (0.5, 0.0, 1.0),
           (0.0, 1.0, 0.5), (1.0, 0.0, 0.5), (0.5, 1.0, 0.0), (0.0, 0.5, 1.0))


def _parse_target(ctx: FieldReader, t: Any, i: int) -> Target:
    where = f"targets[{i}]"
    if not isinstance(t, dict):
        raise ctx.err(where, "each [[targets]] entry must be a table")
    kind = t.get("kind")
    if kind not in ("circle", "sphere"):
        raise ctx.err(f"{where}.kind", 'must be "circle" or "sphere", got '
                      f"{toml_value(kind) if kind is not None else 'nothing'}; e.g. "
                      'kind = "sphere"')
    allowed = {"kind", "name", "center", "radius", "color"} | (
        {"normal", "width"} if kind == "circle" else set())
    ctx.no_unknown(t, allowed, where)
    name = t.get("name", f"{kind}{i}")
    if not isinstance(name, str) or not name:
        raise ctx.err(f"{where}.name", f"must be a non-empty string, got {toml_value(name)}; "
                      f'e.g. name = "{kind}{i}"')
    center = ctx.vector(t, "center", where, 3)
    if np.linalg.norm(center) > MAX_DISTANCE_M:
        raise ctx.err(f"{where}.center", f"is {np.linalg.norm(center):.4g} m from the robot "
                      f"base; targets must lie within {MAX_DISTANCE_M:g} m (the arms reach "
                      "less than 1 m)")
    radius = ctx.number(t, "radius", where, lo=0.0, hi=MAX_SIZE_M, lo_open=True, unit="m")
    color = tuple(ctx.vector(t, "color", where, 3, default=_COLORS[i % len(_COLORS)]))
    if not all(0.0 <= c <= 1.0 for c in color):
        raise ctx.err(f"{where}.color", f"got {toml_value(list(color))}: each component (red, "
                      "green, blue) must lie in [0, 1]; e.g. color = [1, 0.5, 0] (orange)")
    if palette_conflict([color]) is not None:
        raise ctx.err(f"{where}.color", f"{toml_value(list(color))} can render as a grey of "
                      "the scene (floor, arm, background): it is too pale, too dark or too "
                      "unsaturated for the extraction to find; use a saturated colour, e.g. "
                      "color = [1, 0.5, 0]")
    if kind == "sphere":
        if center[2] < radius - FLOOR_TOLERANCE_M:
            raise ctx.err(f"{where}.center", f"the sphere (radius {radius:g} m) reaches "
                          f"{100 * (radius - center[2]):.1f} cm below the floor (z = 0): the "
                          "floor would cut its image, which is then no ellipse; raise "
                          f"center[2] to at least the radius, e.g. center = "
                          f"{toml_value([center[0], center[1], radius], 6)}")
        return Sphere(name, center, radius, color)
    normal = ctx.vector(t, "normal", where, 3)
    nn = float(np.linalg.norm(normal))
    if nn < 1e-9:
        raise ctx.err(f"{where}.normal", "must be a non-zero vector (the circle's plane normal), "
                      f"got {toml_value(t['normal'])}")
    if abs(nn - 1.0) > NORMAL_TOLERANCE:
        raise ctx.err(f"{where}.normal",
                      f"must be a unit vector (norm within {NORMAL_TOLERANCE:g} of 1), got norm "
                      f"{nn:.6g}; use normal = {toml_value(list(normal / nn), 6)}")
    if abs(nn - 1.0) > NORMAL_SILENT:
        warnings.warn(f"{ctx.path}: {where}.normal has norm {nn:.6g}; normalised to "
                      f"{toml_value(list(normal / nn), 6)}", UserWarning, stacklevel=2)
    width = ctx.number(t, "width", where, default=0.25 * radius, lo=0.0, hi=radius, lo_open=True,
                       unit="m (at most the radius; width = radius draws a full disc)")
    n = normal / nn
    low = float(center[2] - radius * np.sqrt(max(1.0 - n[2] * n[2], 0.0)))  # lowest rim point
    if low < -FLOOR_TOLERANCE_M:
        raise ctx.err(f"{where}.center", f"the circle's rim reaches {100 * -low:.1f} cm below "
                      "the floor (z = 0): the floor would hide part of it; raise center[2] by "
                      f"at least {-low:.4g} m, or turn its normal towards +z")
    return Circle(name, center, n, radius, color, width)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file.

    Raises:
        SceneError: the file is missing, not TOML, or a field is invalid.
    """
    path = Path(path)
    ctx = FieldReader(path)
    raw, data = _read_toml(path)
    ctx.no_unknown(data, {"name", "description", "camera", "targets", "obstacles", "robot",
                          "desired", "planner", "controller", "estimation", "features"}, "")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ctx.err("name", "missing or empty; give the scene a name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.err("description", "must be a string")
    robot, initial_q = read_robot(ctx, data)
    camera = _read_camera(ctx, data, robot)
    targets = _read_targets(ctx, data)
    obstacles = _read_obstacles(ctx, data)
    desired = _read_desired(ctx, data, robot.dof)
    planner = config_table(ctx, data, "planner", PlannerConfig,
                           {"occlusion": ("exact", "paper", "none")})
    # the camera caps the [controller] table leaves unset are the robot's
    controller = replace(_read_controller(ctx, data), **robot.camera_caps(data.get("controller")))
    estimation = config_table(ctx, data, "estimation", EstimationConfig,
                              {"interaction": ("current", "desired", "mean")})
    features = config_table(ctx, data, "features", FeatureConfig,
                            {k: tuple(v) for k, v in FEATURE_SETS.items()})
    if camera.image_noise_sigma > 0:
        _check_noise_palette(ctx, targets, camera.image_noise_sigma)

    return Scene(path=path, name=name.strip(), description=description, camera=camera,
                 targets=targets, obstacles=obstacles, initial_q=initial_q,
                 desired=desired, planner=planner, controller=controller,
                 estimation=estimation, sha256=hashlib.sha256(raw).hexdigest(),
                 features=features, robot=robot)


def _read_toml(path: Path) -> tuple[bytes, dict[str, Any]]:
    """The file's bytes and its TOML tables, after checking that it is a regular file of at
    most :data:`MAX_SCENE_BYTES` bytes of UTF-8 text."""
    try:
        st = path.stat()
    except OSError as e:
        raise SceneError(str(path), "file", f"cannot be read: {e.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        what = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file (a pipe or device?)"
        raise SceneError(str(path), "file", f"is {what}; give a scene file (.toml), e.g. "
                         "scenes/quick.toml")
    if st.st_size > MAX_SCENE_BYTES:
        raise SceneError(str(path), "file", f"is {st.st_size} bytes; a scene file is at most "
                         f"{MAX_SCENE_BYTES} bytes")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SceneError(str(path), "file", f"cannot be read: {e.strerror}") from None
    try:
        # utf-8-sig: a byte-order mark, as some editors write, is skipped
        data = tomllib.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError as e:
        raise SceneError(str(path), "file", f"is not UTF-8 text (byte {e.start}); save it as "
                         "UTF-8") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(str(path), "file", f"is not valid TOML: {e}") from None
    return raw, data


def _read_camera(ctx: FieldReader, data: dict[str, Any], robot: RobotDescription
                 ) -> CameraConfig:
    """The [camera] table: resolution, intrinsics, hand-eye pose (default: the robot's
    mount), noise and sensor models."""
    cam = ctx.table(data, "camera", {"resolution", "intrinsics", "intrinsics_estimate",
                                      "hand_eye", "feature_noise_px", "seed", "multisample",
                                      "render_window", *SENSOR_FIELDS}, required=True)
    res = ctx.vector(cam, "resolution", "camera", 2)
    if np.any(res < 16) or np.any(res > 4096) or np.any(res != np.round(res)):
        raise ctx.err("camera.resolution", "must be two integers in [16, 4096], got "
                      f"{toml_value(cam['resolution'])}; e.g. resolution = [800, 600]")
    res_i = (int(res[0]), int(res[1]))
    K_true = ctx.intrinsics(cam, "intrinsics", "camera", res_i)
    K_est = ctx.intrinsics(cam, "intrinsics_estimate", "camera", res_i, default=K_true)
    T_hand_camera = _pose(ctx, cam, "hand_eye", robot.hand_eye_rotvec,
                          robot.hand_eye_translation)
    return CameraConfig(
        intrinsics=K_true, intrinsics_estimate=K_est, T_hand_camera=T_hand_camera,
        feature_noise_px=ctx.number(cam, "feature_noise_px", "camera", default=0.0, lo=0.0,
                                    hi=100.0, unit="px"),
        seed=ctx.number(cam, "seed", "camera", default=0, integer=True, lo=0, hi=2**63 - 1),
        multisample=ctx.boolean(cam, "multisample", "camera", False),
        render_window=ctx.choice(cam, "render_window", "camera", RENDER_WINDOWS, "exact"),
        **_sensor_fields(ctx, cam, K_true, K_est, T_hand_camera))


def _read_targets(ctx: FieldReader, data: dict[str, Any]) -> tuple[Target, ...]:
    """The [[targets]] tables: each target, then unique names and colours told apart."""
    tl = data.get("targets")
    if not isinstance(tl, list) or not tl:
        raise ctx.err("targets", "missing; add at least one [[targets]] table (circle or sphere)")
    if len(tl) > MAX_TARGETS:
        raise ctx.err("targets", f"{len(tl)} targets given; at most {MAX_TARGETS} are supported "
                      "(each is found in the image by a colour of its own): remove "
                      f"{len(tl) - MAX_TARGETS}")
    targets = tuple(_parse_target(ctx, t, i) for i, t in enumerate(tl))
    names = [t.name for t in targets]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ctx.err(f"targets[{i}].name", f"{toml_value(n)} is already the name of "
                          f"targets[{names.index(n)}]; names must be unique")
    _check_palette(ctx, targets, tl)
    return targets


def _check_palette(ctx: FieldReader, targets: tuple[Target, ...], tl: list[Any]) -> None:
    """Every target's colour told apart from every earlier one's (``tl``: the tables read)."""
    colors = [t.color for t in targets]
    clash = palette_conflict(colors)  # the first target whose colour meets an earlier one's
    if clash is None:
        return
    i, j = clash
    assert j is not None  # each colour alone was checked by _parse_target
    c = colors[i]
    free = [toml_value(list(x)) for x in _COLORS
            if palette_conflict([*colors[:i], x]) is None]
    given = "color" in tl[i]
    what = ("is already used by" if c == colors[j] else
            f"is too close to {toml_value(list(colors[j]))} of")
    raise ctx.err(f"targets[{i}].color", f"{toml_value(list(c))} "
                  f"{'' if given else '(the default for this target) '}{what} "
                  f"targets[{j}] ({targets[j].name!r}): the extraction cannot tell the two "
                  "apart (their lit renders can give the same pixel); each target needs a "
                  "colour of its own" + (f", e.g. color = {free[0]}" if free else ""))


def _read_obstacles(ctx: FieldReader, data: dict[str, Any]) -> tuple[Obstacle, ...]:
    """The [[obstacles]] tables (none by default)."""
    obstacles = []
    for i, o in enumerate(data.get("obstacles", [])):
        where = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise ctx.err(where, "each [[obstacles]] entry must be a table")
        ctx.no_unknown(o, {"center", "safe_distance", "radius"}, where)
        sd = ctx.number(o, "safe_distance", where, lo=0.0, hi=MAX_SIZE_M, lo_open=True, unit="m")
        obstacles.append(Obstacle(ctx.vector(o, "center", where, 3), sd,
                                  ctx.number(o, "radius", where, default=0.3 * sd, lo=0.0,
                                             hi=MAX_SIZE_M, lo_open=True, unit="m")))
    return tuple(obstacles)


def _read_desired(ctx: FieldReader, data: dict[str, Any], dof: int) -> DesiredConfig:
    """The [desired] table: joint angles (``dof`` of them), or a displacement from the
    initial camera frame."""
    des = ctx.table(data, "desired", {"q", "displacement"}, required=True)
    if ("q" in des) == ("displacement" in des):
        raise ctx.err("desired", f"give exactly one of q = [{dof} angles] or displacement = "
                      "{ rotation_vector = [...], translation = [...] }")
    if "q" in des:
        return DesiredConfig(ctx.vector(des, "q", "desired", dof), None, None)
    disp = des["displacement"]
    if not isinstance(disp, dict):
        raise ctx.err("desired.displacement", "must be a table")
    ctx.no_unknown(disp, {"rotation_vector", "translation"}, "desired.displacement")
    rv = ctx.vector(disp, "rotation_vector", "desired.displacement", 3)
    if np.linalg.norm(rv) >= np.pi:
        raise ctx.err("desired.displacement.rotation_vector", "norm must be < pi rad (a "
                      f"rotation of less than 180 deg), got {np.linalg.norm(rv):.6g} rad")
    return DesiredConfig(None, rv, ctx.vector(disp, "translation", "desired.displacement", 3))


def _read_controller(ctx: FieldReader, data: dict[str, Any]) -> ControllerConfig:
    """The [controller] table, with its cross-checks: the segment threshold against the final
    one, and the run's frame count."""
    controller = config_table(ctx, data, "controller", ControllerConfig,
                              {"interaction": ("current", "desired", "mean"),
                               "tracking": ("trajectory", "segments"),
                               "time_law": ("optimal", "pass"),
                               "feature_filter": ("none", "alpha_beta")})
    if controller.segment_threshold_px < controller.threshold_px:
        raise ctx.err("controller.segment_threshold_px",
                      f"is {toml_value(controller.segment_threshold_px)} px, below threshold_px = "
                      f"{toml_value(controller.threshold_px)} px: an intermediate segment would "
                      "have to be reached more closely than the final view (with feature noise "
                      "it may never be); use segment_threshold_px >= threshold_px, e.g. "
                      f"segment_threshold_px = {toml_value(max(3.0, controller.threshold_px))}")
    frames = controller.time_limit * controller.camera_rate_hz
    if frames > MAX_FRAMES:
        raise ctx.err("controller.time_limit",
                      f"time_limit x camera_rate_hz = {frames:.6g} frames, more than the "
                      f"{MAX_FRAMES} a run may take; use time_limit <= "
                      f"{toml_value(MAX_FRAMES / controller.camera_rate_hz)} s at "
                      f"{toml_value(controller.camera_rate_hz)} Hz")
    return controller


#: the [camera] fields of the sensor models (:mod:`vs_mujoco.perception.sensor`)
SENSOR_FIELDS = ("image_noise_sigma", "blur_px", "distortion", "distortion_estimate",
                 "latency_frames", "drop_probability", "hand_eye_error", "desired_frames",
                 "distortion_supersample")
#: largest |coefficient| of the distortion accepted (k1, k2, p1, p2, k3)
MAX_DISTORTION = 10.0


def _pose(ctx: FieldReader, t: dict[str, Any], key: str, rotvec: tuple[float, float, float],
          translation: tuple[float, float, float]) -> np.ndarray:
    """A ``{ rotation_vector = [..], translation = [..] }`` table as a 4x4 transform."""
    he = t.get(key, {})
    if not isinstance(he, dict):
        raise ctx.err(f"camera.{key}", "must be a table { translation = [x, y, z] (m), "
                      "rotation_vector = [rx, ry, rz] (rad) }")
    ctx.no_unknown(he, {"translation", "rotation_vector"}, f"camera.{key}")
    return transform_from_rotvec(
        ctx.vector(he, "rotation_vector", f"camera.{key}", 3, default=rotvec),
        ctx.vector(he, "translation", f"camera.{key}", 3, default=translation))


def _sensor_fields(ctx: FieldReader, cam: dict[str, Any], K_true: Intrinsics, K_est: Intrinsics,
                   T_hand_camera: np.ndarray) -> dict[str, Any]:
    """The sensor models' fields of [camera] (each off by default)."""
    from vs_mujoco.geometry.distortion import check_distortion

    out: dict[str, Any] = {
        "image_noise_sigma": ctx.number(cam, "image_noise_sigma", "camera", default=0.0,
                                        lo=0.0, hi=40.0, unit="grey levels"),
        "blur_px": ctx.number(cam, "blur_px", "camera", default=0.0, lo=0.0, hi=10.0,
                              unit="px"),
        "latency_frames": ctx.number(cam, "latency_frames", "camera", default=0, integer=True,
                                     lo=0, hi=100),
        "drop_probability": ctx.number(cam, "drop_probability", "camera", default=0.0,
                                       lo=0.0, hi=0.9),
        "desired_frames": ctx.number(cam, "desired_frames", "camera", default=1,
                                     integer=True, lo=1, hi=1000),
        "distortion_supersample": ctx.number(cam, "distortion_supersample", "camera",
                                             default=2, integer=True, lo=1, hi=4),
    }
    for key, K, default in (("distortion", K_true, None),
                            ("distortion_estimate", K_est, "distortion")):
        if key in cam:
            d = ctx.vector(cam, key, "camera", 5)
            if np.max(np.abs(d)) > MAX_DISTORTION:
                raise ctx.err(f"camera.{key}", f"coefficients must lie in [-{MAX_DISTORTION:g}, "
                              f"{MAX_DISTORTION:g}], got {toml_value(list(d))}")
            why = check_distortion(d, K, out["distortion_supersample"] if key == "distortion"
                                   else 1)
            if why:
                raise ctx.err(f"camera.{key}", f"{toml_value(list(d))}: {why}")
            out[key] = tuple(float(x) for x in d)
        elif default is not None and default in out:
            out[key] = out[default]
    if "hand_eye_error" in cam:
        err = _pose(ctx, cam, "hand_eye_error", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        out["T_hand_camera_estimate"] = T_hand_camera @ err
    return out


def _check_noise_palette(ctx: FieldReader, targets: tuple[Target, ...], sigma: float) -> None:
    """Image noise widens the colour boxes: the targets' colours must stay apart."""
    margin = noise_box_margin(sigma)
    clash = noise_conflict([t.color for t in targets], sigma, margin)
    if clash is None:
        return
    i, j = clash
    which = ("a grey of the scene" if j is None else
             f"targets[{j}] ({targets[j].name!r}, colour {toml_value(list(targets[j].color))})")
    raise ctx.err("camera.image_noise_sigma",
                  f"= {toml_value(sigma)} grey levels widens each colour's pixel range by "
                  f"{margin} levels, and then targets[{i}] ({targets[i].name!r}, colour "
                  f"{toml_value(list(targets[i].color))}) can no longer be told from {which} "
                  "(noisy pixels of one would be taken for the other); lower the noise or "
                  "give the targets colours further apart (the saturated primaries [1, 0, 0], "
                  "[0, 1, 0], [0, 0, 1] tolerate the most: 10 grey levels)")

