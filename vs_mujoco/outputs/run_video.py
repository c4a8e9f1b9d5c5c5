"""The run's video and progress display, fed by the servo loop (:class:`RunVideoObserver`).

Both are by-products of the run: a failure drops that output (its partial file removed) with a
warning, and the run goes on to its own end (:mod:`vs_mujoco.outputs.run_folder` writes the
record with those warnings).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.exceptions import StorageError
from vs_mujoco.geometry.targets import ellipse_margin_px
from vs_mujoco.outputs.atomic import disk_full, first_line, is_storage_fault, storage_error
from vs_mujoco.perception.extraction import Detection
from vs_mujoco.perception.sensor import image_point_map
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.camera_view import CameraView
from vs_mujoco.sim.decorations import (
    EXECUTED_RGBA,
    EXECUTED_WIDTH,
    PLANNED_RGBA,
    PLANNED_WIDTH,
    Polyline,
    frustum_polylines,
    thin,
)
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.windowed import RENDER_KINDS

__all__ = ["EXTERNAL_CAPTION", "EXTERNAL_EVERY", "RunVideoObserver"]

#: the external view in the video is re-rendered every this many camera frames (it costs as
#: much as the camera image; the arm moves little in one frame).
EXTERNAL_EVERY = 2
#: the legend of the external view's decorations
EXTERNAL_CAPTION = "orange: planned path  blue: executed  yellow: camera view"


class RunVideoObserver:
    """The run's video (camera image with the measured and desired ellipses beside an
    external view) and its progress bar, fed by the servo loop (a
    :class:`~vs_mujoco.pipeline.run.LoopObserver`).

    Neither ever stops the run: a failure (the external view, the encoder, a full disk)
    drops that output, removes its partial file, and is named in ``warnings``; a storage
    fault is also kept in ``fault`` (:func:`write_outputs` ends the record with it).
    """

    def __init__(self, scene: Scene, video: Path | None, progress: bool):
        self.scene = scene
        self.video_path = video
        self.show_progress = progress
        self.warnings: list[str] = []
        self.fault: StorageError | None = None
        self._writer: Any = None
        self._bar: Any = None
        self._started = False

    def _drop(self, what: str, e: BaseException) -> None:
        """Stop writing ``what`` ("video.mp4" or "progress") after ``e``, and say so (a full
        disk is judged, and its free space read, before the partial video is removed)."""
        path = self.video_path or Path(what)
        full = what == "video.mp4" and disk_full(path, e)
        if full and not is_storage_fault(e):  # ffmpeg died on the full disk (a broken pipe)
            e = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        fault = storage_error(path, e, what) if full else None
        if what == "video.mp4" and self._writer is not None:
            writer, self._writer = self._writer, None
            writer.abort()
        if what == "progress":
            self._bar = None
        if fault is not None:
            self.fault = self.fault or fault
            self.warnings.append(str(fault))
        else:
            self.warnings.append(f"{what} not written: {type(e).__name__}: {first_line(e)}")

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
            try:
                self._writer = self._open_video(sim, ref, self.video_path)
            except Exception as e:
                self._drop("video.mp4", e)
        if self.show_progress:
            from vs_mujoco.outputs.progress import progress_bar

            try:
                self._bar = progress_bar(ref.num_seg, f"{self.scene.name} servo (reference)",
                                         "row")
            except Exception as e:
                self._drop("progress", e)

    def _open_video(self, sim: Simulation, ref: Reference, path: Path) -> Any:
        from vs_mujoco.outputs.video import VIDEO_HEIGHT, LiveStrip, RunVideo, external_size

        self._view = sim.external_view(external_size(VIDEO_HEIGHT))
        self._camera = CameraView(self.scene)
        duration = 1.25 * float(ref.t[-1]) if ref.t is not None else 10.0
        strip = LiveStrip(duration=duration, threshold_px=self.scene.controller.threshold_px)

        def close_views() -> None:
            self._view.close()
            self._camera.close()

        # the external view, and the hand camera's full frame where the loop rendered its
        # search windows only, are rendered on the video's thread from a copy of the joints
        return RunVideo(path, self.scene.controller.camera_rate_hz, on_close=close_views,
                        strip=strip, external_caption=EXTERNAL_CAPTION,
                        point_map=image_point_map(self.scene.camera))

    def frame(self, k: int, image: np.ndarray, detections: list[Detection], row: dict) -> None:
        if self._writer is None:
            return
        try:
            self._add_frame(k, image, detections, row)
        except Exception as e:
            self._drop("video.mp4", e)

    def _add_frame(self, k: int, image: np.ndarray, detections: list[Detection],
                   row: dict) -> None:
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
        camera: np.ndarray | Callable[[], np.ndarray] = image
        if row.get("render_kind") == RENDER_KINDS.index("windows"):  # not the full frame
            qpos_now = self.sim.data.qpos.copy()
            camera = lambda view=self._camera, q=qpos_now: view.render(q)  # noqa: E731
        self._writer.add(camera, external, [d.ellipse_px for d in detections],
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
            try:
                self._bar.update(segment - self._bar.n)
            except Exception as e:
                self._drop("progress", e)

    def close(self) -> None:
        """Finish the video (moved into place only if complete) and the progress bar."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.close()  # removes its partial file on failure
            except Exception as e:
                self._drop("video.mp4", e)
        if self._bar is not None:
            bar, self._bar = self._bar, None
            try:
                bar.close()
            except Exception as e:
                self._drop("progress", e)
