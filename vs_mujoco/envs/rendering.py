"""The environment's ``rgb_array`` frames: the run video's composed frame
(:class:`vs_mujoco.outputs.video.RunVideo`) of the current camera frame.

The frame is the one ``vs-mujoco run`` writes into ``video.mp4``: the camera image with the
measured ellipses (black), the reference's (white) and its planned centroid tracks, beside the
external view with the camera's viewing pyramid, above the live strip of the largest error
and the smallest FOV margin. It is composed by the video writer itself, whose encoded file
(in the environment's own temporary folder) is removed when the episode ends.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vs_mujoco.envs.spaces import fov_margin_px
from vs_mujoco.outputs.run_video import EXTERNAL_CAPTION
from vs_mujoco.outputs.video import VIDEO_HEIGHT, LiveStrip, RunVideo, external_size
from vs_mujoco.perception.sensor import image_point_map
from vs_mujoco.servo.stepper import ServoStepper
from vs_mujoco.sim.decorations import frustum_polylines

__all__ = ["FrameComposer"]


class FrameComposer:
    """Composes the video frames of one episode (``folder``: where the writer's file goes,
    removed by :meth:`close`)."""

    def __init__(self, stepper: ServoStepper, folder: Path):
        ctx = stepper.ctx
        scene, ref = ctx.scene, stepper.state.tracker.ref
        self._view = ctx.sim.external_view(external_size(VIDEO_HEIGHT))
        self._frames: list[np.ndarray] = []
        duration = 1.25 * float(ref.t[-1]) if ref.t is not None else 10.0
        self._video = RunVideo(Path(folder) / "render.mp4", scene.controller.camera_rate_hz,
                               background=False,
                               strip=LiveStrip(duration=duration,
                                               threshold_px=scene.controller.threshold_px),
                               external_caption=EXTERNAL_CAPTION,
                               point_map=image_point_map(scene.camera),
                               sink=self._frames.append)
        intr_est = scene.camera.intrinsics_estimate
        self._desired = ref.ellipses_px(intr_est)
        self._tracks = ref.centroid_tracks_px(intr_est)

    def compose(self, stepper: ServoStepper) -> np.ndarray:
        """The composed frame (H, W, 3) uint8 of the stepper's current frame."""
        ctx, st, fr = stepper.ctx, stepper.state, stepper.frame
        scene = ctx.scene
        T = ctx.sim.camera_pose()
        external = self._view.render(ctx.sim.data.qpos.copy(),
                                     frustum_polylines(T, scene.camera.intrinsics))
        err = float(np.max(np.abs(st.err))) if np.all(np.isfinite(st.err)) else float("nan")
        self._video.add(fr.img, external, [d.ellipse_px for d in fr.dets],
                        self._desired[fr.row_k], self._tracks,
                        [t.color for t in scene.targets],
                        f"frame {st.frame}  t = {fr.now:.2f} s  max error {err:.1f} px",
                        point=(fr.now, err, fov_margin_px(stepper)))
        return self._frames.pop()

    def close(self) -> None:
        """Stop the writer and remove its file; free the external view."""
        self._video.abort()
        self._view.close()
