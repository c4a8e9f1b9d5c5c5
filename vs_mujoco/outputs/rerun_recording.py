"""A run as a rerun recording (``vs-mujoco run ... --rerun out.rrd``), to scrub through.

Written after the run, from its record (nothing is added to the servo loop): each frame's
hand-camera image is rendered again from the recorded joint angles (the same image the loop
saw: rendering is deterministic), JPEG-compressed. Needs the optional ``rerun-sdk``
(``pip install -e '.[viz]'``); open the file with ``rerun out.rrd`` (the viewer the SDK
installs) or drop it on the web viewer of the same rerun version.

Entities (world frame in metres, z up; camera frame as OpenCV, x right, y down, z forward):

- ``world/targets/<name>``: spheres (ellipsoids) and circles (their outer rim), static;
- ``world/arm/<geom>``: the arm's meshes (visual meshes where converted, else collision
  meshes), static, each posed per frame;
- ``world/camera``: the hand camera's pose per frame and its pinhole (the viewer draws the
  frustum); ``world/camera/image``: its image, with ``.../measured`` (the fitted ellipses),
  ``.../desired`` (the ellipses of the tracked s*) and ``.../planned`` (each target's
  planned centroid track, static) drawn over it, in pixels;
- ``world/planned_path`` (static) and ``world/executed_path`` (the trace so far);
- ``plots/error_px``, ``plots/fov_margin_px``, ``plots/occlusion_gap_px``,
  ``plots/command_scale``, ``plots/joint_velocity/<joint>``: time series.

Timelines: ``frame`` (camera frame index) and ``time`` (simulated seconds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from vs_mujoco.exceptions import DependencyError, InvalidArgumentError
from vs_mujoco.geometry.primitives import Circle
from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.outputs.atomic import atomic_file
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.views import Views

if TYPE_CHECKING:
    from rerun import RecordingStream

    from vs_mujoco.pipeline.run import RunResult

__all__ = ["APPLICATION_ID", "JPEG_QUALITY", "check_rerun_path", "write_rerun"]

APPLICATION_ID = "vs_mujoco"
JPEG_QUALITY = 80
#: points per ellipse outline drawn over the image
OUTLINE_POINTS = 72


def _rerun() -> ModuleType:
    try:
        import rerun as rr
    except ImportError:
        raise DependencyError("--rerun needs the rerun SDK: pip install -e '.[viz]' (or pip "
                              "install rerun-sdk)") from None
    return rr


def check_rerun_path(path: str | Path) -> Path:
    """The recording's path, checked before the run: rerun installed, a ``.rrd`` name, no
    file there already (it is never overwritten), its folder existing.

    Raises:
        DependencyError: rerun-sdk is not installed.
        InvalidArgumentError: the path is unusable (the message says why and what to do).
    """
    _rerun()
    p = Path(path)
    if p.suffix != ".rrd":
        raise InvalidArgumentError(f"--rerun {path}: the recording's name must end in .rrd, "
                                   f"e.g. --rerun {p.with_suffix('.rrd')}")
    if p.exists():
        raise InvalidArgumentError(f"--rerun {path}: the file exists and is not overwritten; "
                                   "choose another name or remove it")
    if not p.parent.is_dir():
        raise InvalidArgumentError(f"--rerun {path}: folder {p.parent} does not exist; create "
                                   "it or choose another path")
    return p


def _strip(e: Ellipse) -> np.ndarray:
    b = e.boundary(OUTLINE_POINTS)
    return np.vstack([b, b[:1]])


def _rgb(c: Sequence[float]) -> list[int]:
    return [int(round(255 * x)) for x in c[:3]]


def write_rerun(path: str | Path, scene: Scene, views: Views, result: RunResult) -> Path:
    """Write the run ``result`` (a :class:`~vs_mujoco.pipeline.run.RunResult` whose loop ran) as
    a rerun recording at ``path``: to a temporary file next to it, then renamed, so an
    interrupted write leaves no partial ``.rrd``. Returns the path.

    Raises:
        DependencyError: rerun-sdk is not installed.
        InvalidArgumentError: the run has no loop record.
    """
    rr = _rerun()
    path = Path(path)
    res = result.loop
    if res is None or not res.frames:
        raise InvalidArgumentError("a rerun recording needs a run whose servo loop ran")
    with atomic_file(path) as tmp:  # a recording that exists is complete
        rec = rr.RecordingStream(APPLICATION_ID,
                                 recording_id=f"{scene.name}-{result.record.seed}")
        try:
            rec.save(str(tmp))
            desired = _log_static(rr, rec, scene, views, result)
            arm = _log_arm_meshes(rr, rec, scene)
            _log_frames(rr, rec, scene, res.record, desired, arm)
            _log_series(rr, rec, res.record, scene.robot.arm_joints)
            rec.flush()
        finally:
            rec.disconnect()
    return path


def _log_static(rr: ModuleType, rec: RecordingStream, scene: Scene, views: Views,
                result: RunResult) -> list[list[Ellipse]] | None:
    """The static entities: the world's axes, the targets, the camera's pinhole, the planned
    path (world frame) and the planned centroid tracks (pixels of the estimated K). Returns
    the desired ellipses per segment end, in pixels (None without a reference)."""
    from vs_mujoco.sim.decorations import PLANNED_RGBA

    intr = scene.camera.intrinsics
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_targets(rr, rec, scene)
    rec.log("world/camera", rr.Pinhole(image_from_camera=intr.matrix,
                                       resolution=[intr.width, intr.height],
                                       camera_xyz=rr.ViewCoordinates.RDF,
                                       image_plane_distance=0.1), static=True)
    if result.tracked_path is not None:
        planned = result.tracked_path.positions_in(views.T_world_initial)
        rec.log("world/planned_path",
                rr.LineStrips3D([planned], colors=[_rgb(PLANNED_RGBA)]), static=True)
    ref = result.reference
    intr_est = scene.camera.intrinsics_estimate
    desired = None
    if ref is not None:
        desired = ref.ellipses_px(intr_est)
        rec.log("world/camera/image/planned",
                rr.LineStrips2D(ref.centroid_tracks_px(intr_est),
                                colors=[_rgb(t.color) for t in scene.targets]),
                static=True)
    return desired


@dataclass(frozen=True)
class _ArmMeshes:
    """The external view's model (``mujoco.MjModel``), a data for its kinematics
    (``mujoco.MjData``) and the ids of the arm's mesh geoms logged under ``world/arm``."""

    model: Any
    data: Any
    geoms: list[int]

    def entity(self, g: int) -> str:
        return f"world/arm/{self.model.geom(g).name or g}"


def _log_arm_meshes(rr: ModuleType, rec: RecordingStream, scene: Scene) -> _ArmMeshes:
    """The arm's meshes, static (visual meshes where converted, else collision meshes)."""
    import mujoco

    from vs_mujoco.sim.model import ARM_GROUP, VISUAL_GROUP, build_model

    m = build_model(scene, arm_visual=True)  # the external view's model: the arm's meshes
    group = VISUAL_GROUP if np.any(m.geom_group == VISUAL_GROUP) else ARM_GROUP
    arm = _ArmMeshes(m, mujoco.MjData(m),
                     [g for g in range(m.ngeom) if m.geom_group[g] == group
                      and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH])
    for g in arm.geoms:
        mid = m.geom_dataid[g]
        va, vn = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        fa, fn = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        rec.log(arm.entity(g),
                rr.Mesh3D(vertex_positions=m.mesh_vert[va:va + vn],
                          triangle_indices=m.mesh_face[fa:fa + fn],
                          albedo_factor=[*_rgb(m.geom_rgba[g]), 255]), static=True)
    return arm


def _log_frames(rr: ModuleType, rec: RecordingStream, scene: Scene, r: dict[str, np.ndarray],
                desired: list[list[Ellipse]] | None, arm: _ArmMeshes) -> None:
    """Per camera frame of the loop's record ``r``: the arm's and the camera's poses, the
    image rendered again from the recorded joint angles, the measured and desired ellipses
    over it, the executed path so far."""
    import mujoco

    from vs_mujoco.sim.decorations import EXECUTED_RGBA
    from vs_mujoco.sim.simulation import Simulation

    n = len(r["t"])
    trace = r["T_world_camera"][:, :3, 3]
    ellipses = np.asarray(r["ellipses_px"]).reshape(n, len(scene.targets), 5)
    with Simulation(scene) as sim:
        for k in range(n):
            rec.set_time("frame", sequence=k)
            rec.set_time("time", duration=float(r["t"][k]))
            sim.set_q(r["q"][k])
            arm.data.qpos[:] = sim.data.qpos
            mujoco.mj_kinematics(arm.model, arm.data)
            for g in arm.geoms:
                rec.log(arm.entity(g),
                        rr.Transform3D(translation=arm.data.geom_xpos[g],
                                       mat3x3=arm.data.geom_xmat[g].reshape(3, 3)))
            T = r["T_world_camera"][k]
            rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            rec.log("world/camera/image",
                    rr.Image(sim.render_camera()).compress(jpeg_quality=JPEG_QUALITY))
            meas = [Ellipse(float(row[0]), float(row[1]), float(row[2]), float(row[3]),
                            float(row[4]), units="px") if np.all(np.isfinite(row))
                    else None for row in ellipses[k]]
            rec.log("world/camera/image/measured",
                    rr.LineStrips2D([_strip(e) for e in meas if e is not None],
                                    colors=[0, 0, 0]))
            if desired is not None:
                seg = int(r["segment"][k])
                rec.log("world/camera/image/desired",
                        rr.LineStrips2D([_strip(e) for e in desired[seg]],
                                        colors=[255, 255, 255]))
            rec.log("world/executed_path",
                    rr.LineStrips3D([trace[:k + 1]], colors=[_rgb(EXECUTED_RGBA)]))


def _log_targets(rr: ModuleType, rec: RecordingStream, scene: Scene) -> None:
    for t in scene.targets:
        col = _rgb(t.color)
        if isinstance(t, Circle):
            a = np.linspace(0, 2 * np.pi, 129)
            u = np.cross(t.normal, [1.0, 0, 0] if abs(t.normal[0]) < 0.9 else [0, 1.0, 0])
            u /= np.linalg.norm(u)
            v = np.cross(t.normal, u)
            rim = t.center + t.radius * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
            rec.log(f"world/targets/{t.name}", rr.LineStrips3D([rim], colors=[col]),
                    static=True)
        else:
            rec.log(f"world/targets/{t.name}",
                    rr.Ellipsoids3D(centers=[t.center], half_sizes=[[t.radius] * 3],
                                    colors=[col], fill_mode="solid"), static=True)


def _log_series(rr: ModuleType, rec: RecordingStream, r: dict[str, np.ndarray],
                joints: tuple[str, ...]) -> None:
    idx = [rr.TimeColumn("frame", sequence=np.arange(len(r["t"]))),
           rr.TimeColumn("time", duration=np.asarray(r["t"], dtype=float))]
    series = {"plots/error_px": r["error_px"], "plots/fov_margin_px": r["fov_margin_px"],
              "plots/occlusion_gap_px": r["occlusion_gap_px"],
              "plots/command_scale": r["command_scale"]}
    for j, name in enumerate(joints):
        series[f"plots/joint_velocity/{name}"] = r["qdot_cmd"][:, j]
    for entity, values in series.items():
        rr.send_columns(entity, indexes=idx,
                        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
                        recording=rec)
