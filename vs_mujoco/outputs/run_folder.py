"""The writers of a run: :func:`~vs_mujoco.pipeline.run.run_pipeline`'s result to files.

:func:`run_scene` runs the pipeline with a video/progress observer and writes, into its output
folder, ``result.json``, ``trajectory.npz``, ``plan.json`` (planned runs), ``estimate.json``,
``video.mp4`` and ``figures/*.png`` (schemas in the documentation): one function per file.
Whatever the run's end, the files of the stages it reached are written: the record first, the
figures last (a figure that fails is listed in ``warnings``; a signal while they are drawn
skips the rest).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.targets import ellipse_margin_px, ellipses_along
from vs_mujoco.outputs.jsonio import write_json
from vs_mujoco.perception.extraction import STATUSES, Detection
from vs_mujoco.perception.sensor import image_point_map
from vs_mujoco.pipeline.estimate import EstimateReport
from vs_mujoco.pipeline.run import RunResult, run_pipeline
from vs_mujoco.pipeline.strategies import Strategy
from vs_mujoco.planning.plan import Plan
from vs_mujoco.planning.scene_planner import planning_problem
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo import signals
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.decorations import (
    EXECUTED_RGBA,
    EXECUTED_WIDTH,
    PLANNED_RGBA,
    PLANNED_WIDTH,
    Polyline,
    frustum_polylines,
    thin,
)
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import Views

__all__ = ["RunVideoObserver", "figure_groups", "run_scene", "write_estimate", "write_plan",
           "write_result", "write_trajectory"]

#: the external view in the video is re-rendered every this many camera frames (it costs as
#: much as the camera image; the arm moves little in one frame).
EXTERNAL_EVERY = 2
#: the legend of the external view's decorations
EXTERNAL_CAPTION = "orange: planned path  blue: executed  yellow: camera view"


def run_scene(scene: Scene, kin: Kinematics, views: Views, out: Path, *,
              strategy: str | Strategy = "planned", seed: int | None = None, video: bool = True,
              progress: bool = True, figures: bool = True) -> RunResult:
    """Run the scenario (:func:`~vs_mujoco.pipeline.run.run_pipeline`) and write its outputs into
    ``out`` (an existing, empty folder); ``figures=False`` leaves out the figures/ folder."""
    out = Path(out)
    if figures:
        (out / "figures").mkdir(parents=True, exist_ok=True)
    observer = RunVideoObserver(scene, out / "video.mp4" if video else None, progress)
    result = run_pipeline(scene, strategy=strategy, seed=seed,
                          kin=kin, views=views, observer=observer)
    with signals.deferred():
        return write_outputs(result, scene, views, out, figures=figures)


def write_outputs(result: RunResult, scene: Scene, views: Views, out: Path, *,
                  figures: bool = True) -> RunResult:
    """Every file of a run into ``out`` (without the figures unless ``figures``); returns the
    result with the writers' warnings."""
    warnings = list(result.record.warnings)
    intr_est = scene.camera.intrinsics_estimate
    if result.estimate is not None:
        write_estimate(out / "estimate.json", scene, result.estimate)
    if result.plan is not None and result.straight is not None:
        write_plan(out / "plan.json", scene, result.plan, result.straight, intr_est)
    if result.loop is not None:
        try:
            write_trajectory(out / "trajectory.npz", result)
        except Exception as e:
            warnings.append(f"trajectory.npz: {type(e).__name__}: {e}")
    record = result.record.replace(warnings=tuple(warnings))
    write_result(out / "result.json", record.to_dict())
    interrupted = False
    for name, draw in (figure_groups(result, scene, views, out / "figures") if figures else ()):
        # a signal while the figures are drawn skips the rest of them (poll() forgets it)
        interrupted = interrupted or signals.poll() is not None
        if interrupted:
            warnings.append(f"{name} figures skipped: interrupted")
            continue
        try:
            draw()
        except Exception as e:
            warnings.append(f"{name} figures: {type(e).__name__}: {e}")
    if len(warnings) != len(record.warnings):
        record = record.replace(warnings=tuple(warnings))
        write_result(out / "result.json", record.to_dict())
    return dataclasses.replace(result, record=record)


def write_result(path: Path, record: dict) -> None:
    """result.json."""
    write_json(path, record)


def write_estimate(path: Path, scene: Scene, rep: EstimateReport) -> None:
    """estimate.json: the VVS estimate against the truth, every start."""
    write_json(path, {"scene": scene.name, **rep.to_dict()})


def write_plan(path: Path, scene: Scene, plan: Plan, straight: Plan, intr: Intrinsics, *,
               displacement_from: str = "estimate") -> None:
    """plan.json: the plan (segments, constraints, binding) and the straight path's
    evaluation (g*, feasibility, binding constraints, length). ``displacement_from``: the
    plan's end is the VVS ``estimate`` or the ``truth``."""
    write_json(path, {"scene": scene.name, "displacement_from": displacement_from,
                      **plan.to_dict(intr),
                      "straight": {"g_star": straight.g_star, "feasible": straight.feasible,
                                   "binding": [c.to_dict() for c in straight.binding],
                                   "path_length_m": straight.length_m}})


def write_trajectory(path: Path, result: RunResult) -> None:
    """trajectory.npz: the loop's per-frame record with its labels (read with numpy alone)."""
    if result.loop is None or result.estimate is None:
        raise InvalidArgumentError("write_trajectory needs a run whose loop started")
    arrays: dict[str, Any] = {
        **result.loop.record, "feature_names": np.array(result.estimate.layout.names),
        "target_names": np.array([t.name for t in result.estimate.model]),
        "status_codes": np.array(STATUSES)}
    np.savez_compressed(path, **arrays)


def figure_groups(result: RunResult, scene: Scene, views: Views,
                  fig: Path) -> list[tuple[str, Callable[[], object]]]:
    """The run's figures as (group name, draw) pairs, drawn in this order into ``fig``: the
    estimate's, the plan's (planned runs) and the servoed image trajectories."""
    from vs_mujoco.outputs.figures import estimate_figures, plan_figures

    intr_est = scene.camera.intrinsics_estimate
    rep, plan, straight = result.estimate, result.plan, result.straight
    out: list[tuple[str, Callable[[], object]]] = []
    if rep is not None:
        out.append(("estimate", lambda: estimate_figures(scene.name, rep, intr_est, fig)))
    if rep is not None and plan is not None and straight is not None:
        obstacles = planning_problem(scene, rep.model, views).obstacles
        out.append(("plan", lambda: plan_figures(scene.name, rep.model, obstacles,
                                                 straight, plan, intr_est, fig)))
    if result.loop is not None and result.loop.frames:
        out.append(("servo", lambda: servo_figures(scene, result, fig)))
    return out


def servo_figures(scene: Scene, result: RunResult, fig: Path) -> None:
    """servo_pose.png and servo_image.png: the executed run (true poses)."""
    from vs_mujoco.outputs.figures import image_tracks_figure, pose_curves_figure

    res = result.loop
    if res is None:
        raise InvalidArgumentError("servo_figures needs a run whose loop started")
    r = res.record
    T0 = invert_transform(r["T_world_camera"][0])
    poses = np.array([T0 @ T for T in r["T_world_camera"]])
    pose_curves_figure(np.arange(len(poses)), poses, "camera frame (iteration)",
                       f"{scene.name}: servoed camera pose in F0 (true, {res.status})",
                       fig / "servo_pose.png")
    intr = scene.camera.intrinsics
    ells = [e for e in ellipses_along(scene.targets, r["T_world_camera"], intr) if e is not None]
    image_tracks_figure({f"servoed ({res.status})": ells}, intr, scene.targets,
                        f"{scene.name}: image trajectories during servoing (true pose)",
                        fig / "servo_image.png", every=max(1, len(ells) // 10))


class RunVideoObserver:
    """The run's video (camera image with the measured and desired ellipses beside an
    external view) and its progress bar, fed by the servo loop (a
    :class:`~vs_mujoco.pipeline.run.LoopObserver`). A failure here ends the run as ``error``."""

    def __init__(self, scene: Scene, video: Path | None, progress: bool):
        self.scene = scene
        self.video_path = video
        self.show_progress = progress
        self._writer: Any = None
        self._bar: Any = None
        self._started = False

    def start(self, sim: Simulation, ref: Reference,
              planned_path: np.ndarray | None = None) -> None:
        self.sim, self.ref = sim, ref
        self._planned = ([] if planned_path is None else
                         [Polyline(thin(planned_path), PLANNED_RGBA, PLANNED_WIDTH)])
        self._trace: list[np.ndarray] = []
        intr_est = self.scene.camera.intrinsics_estimate
        self._desired = ref.ellipses_px(intr_est)
        self._tracks = ref.centroid_tracks_px(intr_est)
        if self.video_path is not None:
            from vs_mujoco.outputs.video import VIDEO_HEIGHT, LiveStrip, RunVideo, external_size

            self._view = sim.external_view(external_size(VIDEO_HEIGHT))
            duration = 1.25 * float(ref.t[-1]) if ref.t is not None else 10.0
            strip = LiveStrip(duration=duration, threshold_px=self.scene.controller.threshold_px)
            # the external view is rendered on the video's thread, from a copy of the joints
            self._writer = RunVideo(self.video_path, self.scene.controller.camera_rate_hz,
                                    on_close=self._view.close, strip=strip,
                                    external_caption=EXTERNAL_CAPTION,
                                    point_map=image_point_map(self.scene.camera))
        if self.show_progress:
            from vs_mujoco.outputs.progress import progress_bar

            self._bar = progress_bar(ref.num_seg, f"{self.scene.name} servo (reference)", "row")

    def frame(self, k: int, image: np.ndarray, detections: list[Detection], row: dict) -> None:
        if self._writer is None:
            return
        T = row["T_world_camera"]
        self._trace.append(T[:3, 3].copy())
        external = None
        if k % EXTERNAL_EVERY == 0 or not self._started:
            qpos = self.sim.data.qpos.copy()
            deco = [*self._planned, *frustum_polylines(T, self.scene.camera.intrinsics)]
            if len(self._trace) > 1:
                deco.append(Polyline(thin(np.array(self._trace)), EXECUTED_RGBA,
                                     EXECUTED_WIDTH))
            external = lambda view=self._view, q=qpos, d=deco: view.render(q, d)  # noqa: E731
            self._started = True
        seg = row["segment"]
        self._writer.add(image, external, [d.ellipse_px for d in detections],
                         self._desired[seg], self._tracks,
                         [t.color for t in self.scene.targets],
                         f"frame {k}  t = {row['t']:.2f} s  {self._where(row)}  "
                         f"max error {row['error_px']:.1f} px",
                         point=(row["t"], row["error_px"], self._fov_margin(detections)))

    def _fov_margin(self, detections: list[Detection]) -> float:
        """The smallest measured FOV margin [px] of the frame's ellipses (NaN: one missed)."""
        intr = self.scene.camera.intrinsics
        m = [ellipse_margin_px(d.ellipse_px, intr) if d.ellipse_px is not None else np.nan
             for d in detections]
        return float(np.min(m)) if m else float("nan")

    def _where(self, row: dict) -> str:
        """Where on the reference the loop is: its time (trajectory) or segment."""
        t = self.ref.t
        if t is not None and self.scene.controller.tracking == "trajectory":
            return f"reference {min(row['reference_time'], t[-1]):.2f}/{t[-1]:.2f} s"
        return f"segment {row['segment']}/{self.ref.num_seg}"

    def progress(self, segment: int, num_seg: int) -> None:
        if self._bar is not None and segment != self._bar.n:
            self._bar.update(segment - self._bar.n)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None
