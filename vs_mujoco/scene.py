"""Scene files: TOML in, a validated, immutable :class:`Scene` out.

Every field is checked at this boundary; errors are :class:`~vs_mujoco.exceptions.SceneError`
naming the file, the field and the fix. World frame: the robot base frame (z up), metres,
radians. Geometry checks that need the robot (joint limits, reachability, targets in view)
are done by :func:`vs_mujoco.views.resolve_views`.

See the README section "Scene format" for the documented schema.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .camera import Intrinsics
from .exceptions import SceneError
from .frames import transform_from_rotvec

#: Default hand-eye pose: camera in ``panda_hand``, OpenCV axes, optical axis along the hand's
#: +z (out of the gripper), level with the fingertips and 5 cm beside them, so that neither
#: the hand nor the fingers are in view.
DEFAULT_HAND_EYE_TRANSLATION = (0.05, 0.0, 0.11)
DEFAULT_HAND_EYE_ROTVEC = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Circle:
    """A planar circle target (world frame), drawn as a flat ring whose *outer* edge is the
    circle. ``normal`` is unit; ``radius`` and ring ``width`` in metres (width = radius draws a
    full disc)."""

    name: str
    center: np.ndarray  # (3,) m
    normal: np.ndarray  # (3,) unit
    radius: float  # m
    color: tuple[float, float, float]
    width: float = 0.0  # m
    kind: str = "circle"


@dataclass(frozen=True)
class Sphere:
    """A sphere target (world frame), radius in metres."""

    name: str
    center: np.ndarray  # (3,) m
    radius: float  # m
    color: tuple[float, float, float]
    kind: str = "sphere"


Target = Circle | Sphere


@dataclass(frozen=True)
class Obstacle:
    """A point obstacle (the paper's l_obs) the camera keeps ``safe_distance`` (m) away from.

    ``radius`` (m) is only the drawn size.
    """

    center: np.ndarray
    safe_distance: float
    radius: float


@dataclass(frozen=True)
class CameraConfig:
    """Camera of the scene.

    Attributes:
        intrinsics: the true K used to render.
        intrinsics_estimate: the K that estimation, planning and control believe.
        T_hand_camera: camera pose in ``panda_hand`` (OpenCV camera axes), 4x4.
        feature_noise_px: half-width a of the uniform noise [-a, a] px added to each feature.
        seed: seed of the noise generator.
        multisample: render with 4x multisampling (slower, antialiased edges).
    """

    intrinsics: Intrinsics
    intrinsics_estimate: Intrinsics
    T_hand_camera: np.ndarray
    feature_noise_px: float
    seed: int
    multisample: bool


@dataclass(frozen=True)
class DesiredConfig:
    """The desired view: joint angles, or the camera displacement from the initial camera frame."""

    q: np.ndarray | None
    rotation_vector: np.ndarray | None  # rad, R = exp([r]x), initial camera frame
    translation: np.ndarray | None  # m, initial camera frame

    @property
    def T_initial_desired(self) -> np.ndarray | None:
        """Desired camera pose in the initial camera frame (4x4), if given as a displacement."""
        if self.rotation_vector is None:
            return None
        return transform_from_rotvec(self.rotation_vector, self.translation)


@dataclass(frozen=True)
class PlannerConfig:
    """Path-planner settings (Section 4 of the paper). Lengths in metres.

    Attributes:
        sigma, tau: degrees of q(w) and t(w).
        straight_line: keep d = 0 (only the rotation is planned; the paper's first scene).
        segment_length: path length per tracked segment (Sect. 4.3) [m].
        fov_margin_px: targets' ellipses stay this far inside the image border [px].
        depth_margin: targets' nearest depth stays this far beyond their radius [m].
        occlusion: sphere-pair condition: ``exact`` (cone test), ``paper`` (eq. 47, sampled
            only) or ``none``.
        occlusion_margin_px: smallest gap between sphere images [px].
        circle_separation: also keep circle images apart (eq. 47 form, sampled only).
        g_star_margin: g* must exceed this for a plan to be feasible.
        g_star_target: the optimiser stops improving g* past this (keeps paths short).
        max_restarts: random restarts of the optimiser when a start fails.
        check_ik: check that the arm reaches every segment end (joint limits included).
    """

    sigma: int = 2
    tau: int = 2
    straight_line: bool = False
    segment_length: float = 0.02
    fov_margin_px: float = 10.0
    depth_margin: float = 0.05
    occlusion: str = "exact"
    occlusion_margin_px: float = 2.0
    circle_separation: bool = False
    g_star_margin: float = 1e-3
    g_star_target: float = 0.1
    max_restarts: int = 8
    check_ik: bool = True


@dataclass(frozen=True)
class ControllerConfig:
    """IBVS tracking settings (Section 4.3). Gain in 1/s, rate in Hz, times in s.

    Attributes:
        gain: lambda of eq. (56).
        threshold_px: the final view is reached when the mean error of the last
            ``converge_frames`` frames is below this in every feature [px].
        segment_threshold_px: an intermediate s_i* is passed when the largest error is below
            this [px] (the paper uses 1 px for all; noise makes that slow mid-path).
        converge_frames: frames averaged for the final convergence test.
        camera_rate_hz: frames per simulated second; the physics steps in between.
        time_limit: simulated time before the run ends with ``timeout``.
        interaction: L^ of the controller (``current``, ``desired`` or ``mean``).
        damping: damped-least-squares damping of the Jacobian inverse.
    """

    gain: float = 2.0
    threshold_px: float = 1.0
    segment_threshold_px: float = 3.0
    converge_frames: int = 5
    camera_rate_hz: float = 30.0
    time_limit: float = 60.0
    interaction: str = "current"
    damping: float = 1e-3


@dataclass(frozen=True)
class EstimationConfig:
    """Virtual visual servoing settings (Section 3).

    Attributes:
        gain: lambda of eq. (12) per iteration (the virtual camera moves by exp(T) each step).
        max_iterations: per start.
        threshold_px: the paper's stop: largest feature error below this [px].
        interaction: which L^ (``current``, ``desired`` or ``mean``).
        prior_noise_m: std [m] of the Gaussian perturbation of the target model's centres and
            radii (the paper's "approximately known" model); 0 uses the true model.
        restarts: extra starts from random poses about the targets, to detect ambiguity.
        refine: after the threshold is met, go on with Gauss-Newton steps to the
            least-squares optimum (more accurate than stopping at 1 px).
        accept_px: a start whose final largest residual is above this is not converged.
    """

    gain: float = 0.5
    max_iterations: int = 500
    threshold_px: float = 1.0
    interaction: str = "current"
    prior_noise_m: float = 0.0
    restarts: int = 8
    refine: bool = True
    accept_px: float = 2.0


@dataclass(frozen=True)
class Scene:
    """A validated scene. Immutable; arrays are copies owned by the scene."""

    path: Path
    name: str
    description: str
    camera: CameraConfig
    targets: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...]
    initial_q: np.ndarray
    desired: DesiredConfig
    planner: PlannerConfig
    controller: ControllerConfig
    estimation: EstimationConfig
    sha256: str = field(default="")


# ----------------------------------------------------------------------------------------------
# Parsing helpers: each raises SceneError with the file and the dotted field name.


class _Ctx:
    def __init__(self, path: Path):
        self.path = path

    def err(self, fld: str, msg: str) -> SceneError:
        return SceneError(str(self.path), fld, msg)

    def table(self, data: dict, key: str, allowed: set[str], required: bool) -> dict:
        if key not in data:
            if required:
                raise self.err(key, f"missing table [{key}]; add it (see README 'Scene format')")
            return {}
        t = data[key]
        if not isinstance(t, dict):
            raise self.err(key, f"must be a table, got {type(t).__name__}")
        self.no_unknown(t, allowed, key)
        return t

    def no_unknown(self, t: dict, allowed: set[str], where: str) -> None:
        unknown = sorted(set(t) - allowed)
        if unknown:
            raise self.err(f"{where}.{unknown[0]}" if where else unknown[0],
                           f"unknown key; allowed keys here: {', '.join(sorted(allowed))}")

    def number(self, t: dict, key: str, where: str, *, default: Any = None,
               positive: bool = False, nonneg: bool = False, integer: bool = False) -> Any:
        fld = f"{where}.{key}" if where else key
        if key not in t:
            if default is None:
                raise self.err(fld, "missing; it is required")
            return default
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(fld, f"must be a number, got {v!r}")
        if integer and not isinstance(v, int):
            raise self.err(fld, f"must be an integer, got {v!r}")
        if not np.isfinite(v):
            raise self.err(fld, f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise self.err(fld, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.err(fld, f"must be >= 0, got {v!r}")
        return int(v) if integer else float(v)

    def vector(self, t: dict, key: str, where: str, n: int, *, default: Any = None) -> np.ndarray:
        fld = f"{where}.{key}" if where else key
        if key not in t:
            if default is None:
                raise self.err(fld, f"missing; give a list of {n} numbers")
            return np.array(default, dtype=float)
        v = t[key]
        if not isinstance(v, list) or len(v) != n:
            got = f"a list of length {len(v)}" if isinstance(v, list) else repr(v)
            raise self.err(fld, f"must be a list of {n} numbers, got {got}")
        if any(isinstance(x, bool) or not isinstance(x, int | float) for x in v):
            raise self.err(fld, f"must contain only numbers, got {v!r}")
        arr = np.array(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.err(fld, f"must be finite, got {v!r}")
        return arr

    def boolean(self, t: dict, key: str, where: str, default: bool) -> bool:
        if key not in t:
            return default
        if not isinstance(t[key], bool):
            raise self.err(f"{where}.{key}", f"must be true or false, got {t[key]!r}")
        return t[key]

    def choice(self, t: dict, key: str, where: str, options: tuple[str, ...], default: str) -> str:
        v = t.get(key, default)
        if v not in options:
            raise self.err(f"{where}.{key}", f"must be one of {', '.join(options)}; got {v!r}")
        return v

    def intrinsics(self, t: dict, key: str, where: str, res: tuple[int, int],
                   default: Any = None) -> Intrinsics:
        fld = f"{where}.{key}"
        if key not in t:
            if default is None:
                raise self.err(fld, "missing; give the 3x3 matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]")
            return default
        K = t[key]
        ok = isinstance(K, list) and len(K) == 3 and all(
            isinstance(r, list) and len(r) == 3 and all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in r) for r in K)
        if not ok:
            raise self.err(fld, f"must be a 3x3 list of numbers, got {K!r}")
        K = np.array(K, dtype=float)
        if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise self.err(fld, "must have the form [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew)")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise self.err(fld, f"focal lengths must be > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
        return Intrinsics.from_matrix(K, *res)


_COLORS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 0.0),
           (1.0, 0.0, 1.0), (0.0, 1.0, 1.0))


def _dataclass_table(ctx: _Ctx, data: dict, key: str, cls: type, choices: dict) -> Any:
    """Parse a flat table of scalars into a config dataclass, with the dataclass defaults."""
    defaults = cls()
    names = set(cls.__dataclass_fields__)
    t = ctx.table(data, key, names, required=False)
    kwargs = {}
    for name in names:
        d = getattr(defaults, name)
        if name in choices:
            kwargs[name] = ctx.choice(t, name, key, choices[name], d)
        elif isinstance(d, bool):
            kwargs[name] = ctx.boolean(t, name, key, d)
        elif isinstance(d, int):
            kwargs[name] = ctx.number(t, name, key, default=d, integer=True, nonneg=True)
        else:
            kwargs[name] = ctx.number(t, name, key, default=d, nonneg=True)
    return cls(**kwargs)


def _positive_fields(ctx: _Ctx, cfg: Any, key: str, names: tuple[str, ...]) -> None:
    for n in names:
        if getattr(cfg, n) <= 0:
            raise ctx.err(f"{key}.{n}", f"must be > 0, got {getattr(cfg, n)!r}")


def _parse_target(ctx: _Ctx, t: Any, i: int) -> Target:
    where = f"targets[{i}]"
    if not isinstance(t, dict):
        raise ctx.err(where, "each [[targets]] entry must be a table")
    kind = t.get("kind")
    if kind not in ("circle", "sphere"):
        raise ctx.err(f"{where}.kind", f"must be \"circle\" or \"sphere\", got {kind!r}")
    allowed = {"kind", "name", "center", "radius", "color"} | (
        {"normal", "width"} if kind == "circle" else set())
    ctx.no_unknown(t, allowed, where)
    name = t.get("name", f"{kind}{i}")
    if not isinstance(name, str) or not name:
        raise ctx.err(f"{where}.name", f"must be a non-empty string, got {name!r}")
    center = ctx.vector(t, "center", where, 3)
    radius = ctx.number(t, "radius", where, positive=True)
    color = tuple(ctx.vector(t, "color", where, 3, default=_COLORS[i % len(_COLORS)]))
    if not all(c in (0.0, 1.0) for c in color) or len(set(color)) == 1:
        raise ctx.err(f"{where}.color", f"got {list(color)}: each component must be 0 or 1, not "
                      "all equal (a saturated colour that renders flat and that no grey of the "
                      "scene can match), e.g. [1, 0, 0] or [0, 1, 1]")
    if kind == "sphere":
        return Sphere(name, center, radius, color)
    normal = ctx.vector(t, "normal", where, 3)
    nn = np.linalg.norm(normal)
    if nn < 1e-9:
        raise ctx.err(f"{where}.normal", "must be a non-zero vector (the circle's plane normal)")
    if abs(nn - 1.0) > 1e-4:
        raise ctx.err(f"{where}.normal",
                      f"must be a unit vector, got norm {nn:.6g}; use {list(normal / nn)}")
    width = ctx.number(t, "width", where, default=0.25 * radius, positive=True)
    if width > radius:
        raise ctx.err(f"{where}.width", f"ring width {width} m exceeds the radius {radius} m; "
                      "use width <= radius (width = radius draws a full disc)")
    return Circle(name, center, normal / nn, radius, color, width)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file.

    Raises:
        SceneError: the file is missing, not TOML, or a field is invalid.
    """
    path = Path(path)
    ctx = _Ctx(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SceneError(str(path), "file", f"cannot be read: {e.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SceneError(str(path), "file", f"is not valid TOML: {e}") from None

    ctx.no_unknown(data, {"name", "description", "camera", "targets", "obstacles", "robot",
                          "desired", "planner", "controller", "estimation"}, "")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ctx.err("name", "missing or empty; give the scene a name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.err("description", "must be a string")

    cam = ctx.table(data, "camera", {"resolution", "intrinsics", "intrinsics_estimate",
                                      "hand_eye", "feature_noise_px", "seed", "multisample"},
                    required=True)
    res = ctx.vector(cam, "resolution", "camera", 2)
    if np.any(res < 16) or np.any(res > 4096) or np.any(res != np.round(res)):
        raise ctx.err("camera.resolution", f"must be two integers in [16, 4096], got {list(res)}")
    res_i = (int(res[0]), int(res[1]))
    K_true = ctx.intrinsics(cam, "intrinsics", "camera", res_i)
    K_est = ctx.intrinsics(cam, "intrinsics_estimate", "camera", res_i, default=K_true)
    he = cam.get("hand_eye", {})
    if not isinstance(he, dict):
        raise ctx.err("camera.hand_eye", "must be a table {translation=[..], rotation_vector=[..]}")
    ctx.no_unknown(he, {"translation", "rotation_vector"}, "camera.hand_eye")
    T_hand_camera = transform_from_rotvec(
        ctx.vector(he, "rotation_vector", "camera.hand_eye", 3, default=DEFAULT_HAND_EYE_ROTVEC),
        ctx.vector(he, "translation", "camera.hand_eye", 3, default=DEFAULT_HAND_EYE_TRANSLATION))
    camera = CameraConfig(
        intrinsics=K_true, intrinsics_estimate=K_est, T_hand_camera=T_hand_camera,
        feature_noise_px=ctx.number(cam, "feature_noise_px", "camera", default=0.0, nonneg=True),
        seed=ctx.number(cam, "seed", "camera", default=0, integer=True, nonneg=True),
        multisample=ctx.boolean(cam, "multisample", "camera", False))

    tl = data.get("targets")
    if not isinstance(tl, list) or not tl:
        raise ctx.err("targets", "missing; add at least one [[targets]] table (circle or sphere)")
    targets = tuple(_parse_target(ctx, t, i) for i, t in enumerate(tl))
    names = [t.name for t in targets]
    if len(set(names)) != len(names):
        raise ctx.err("targets", f"target names must be unique, got {names}")
    colors = [t.color for t in targets]
    for i, c in enumerate(colors):
        if c in colors[:i]:
            raise ctx.err(f"targets[{i}].color", f"{list(c)} is already used by "
                          f"targets[{colors.index(c)}]; each target needs its own colour")

    obstacles = []
    for i, o in enumerate(data.get("obstacles", [])):
        where = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise ctx.err(where, "each [[obstacles]] entry must be a table")
        ctx.no_unknown(o, {"center", "safe_distance", "radius"}, where)
        sd = ctx.number(o, "safe_distance", where, positive=True)
        obstacles.append(Obstacle(ctx.vector(o, "center", where, 3), sd,
                                  ctx.number(o, "radius", where, default=0.3 * sd,
                                             positive=True)))

    rob = ctx.table(data, "robot", {"initial_q"}, required=True)
    initial_q = ctx.vector(rob, "initial_q", "robot", 7)

    des = ctx.table(data, "desired", {"q", "displacement"}, required=True)
    if ("q" in des) == ("displacement" in des):
        raise ctx.err("desired", "give exactly one of q = [7 angles] or displacement = "
                      "{ rotation_vector = [...], translation = [...] }")
    if "q" in des:
        desired = DesiredConfig(ctx.vector(des, "q", "desired", 7), None, None)
    else:
        disp = des["displacement"]
        if not isinstance(disp, dict):
            raise ctx.err("desired.displacement", "must be a table")
        ctx.no_unknown(disp, {"rotation_vector", "translation"}, "desired.displacement")
        rv = ctx.vector(disp, "rotation_vector", "desired.displacement", 3)
        if np.linalg.norm(rv) >= np.pi:
            raise ctx.err("desired.displacement.rotation_vector", "norm must be < pi rad")
        desired = DesiredConfig(None, rv, ctx.vector(disp, "translation",
                                                     "desired.displacement", 3))

    planner = _dataclass_table(ctx, data, "planner", PlannerConfig,
                               {"occlusion": ("exact", "paper", "none")})
    _positive_fields(ctx, planner, "planner", ("sigma", "tau", "segment_length"))
    controller = _dataclass_table(ctx, data, "controller", ControllerConfig,
                                  {"interaction": ("current", "desired", "mean")})
    _positive_fields(ctx, controller, "controller",
                     ("gain", "threshold_px", "camera_rate_hz", "time_limit"))
    estimation = _dataclass_table(ctx, data, "estimation", EstimationConfig,
                                  {"interaction": ("current", "desired", "mean")})
    _positive_fields(ctx, estimation, "estimation", ("gain", "max_iterations", "threshold_px"))

    return Scene(path=path, name=name.strip(), description=description, camera=camera,
                 targets=targets, obstacles=tuple(obstacles), initial_q=initial_q,
                 desired=desired, planner=planner, controller=controller,
                 estimation=estimation, sha256=hashlib.sha256(raw).hexdigest())

