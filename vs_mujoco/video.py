"""The run video: the annotated hand-camera image beside an external view of the arm.

H.264 (``libx264``, ``yuv420p``, so browsers play it) through imageio-ffmpeg, one video frame
per camera frame at the camera rate. Drawn on the camera image: the measured ellipses
(black), the current desired ellipses (white), the planned centroid tracks (each target's
colour, thin), and a text line with the frame, time, segment and largest feature error.

Composing and encoding run on a background thread (OpenCV's drawing and the pipe to ffmpeg
release the GIL), fed through a short queue, so that the servo loop only hands over its
images; a failure there is raised by the next :meth:`RunVideo.add` or by :meth:`RunVideo.close`.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .drawing import draw_ellipse, put_text
from .projection import Ellipse

__all__ = ["VIDEO_HEIGHT", "RunVideo", "external_size"]

#: video frame height [px]: the camera image is scaled to it, the external view rendered at it.
VIDEO_HEIGHT = 400
#: frames waiting for the encoder thread at most (then add() waits for it).
QUEUE_FRAMES = 16


def external_size(height: int = VIDEO_HEIGHT) -> tuple[int, int]:
    """(w, h) of the external view rendered for the video (4:3)."""
    return (4 * height // 3, height)


class RunVideo:
    """Writes ``video.mp4`` frame by frame (closed by :meth:`close`, also on failure).

    With ``background`` (default) the frames are composed and encoded on a thread of their
    own; the arrays handed to :meth:`add` must not be changed afterwards.
    """

    def __init__(self, path: Path, fps: float, height: int = VIDEO_HEIGHT,
                 background: bool = True, on_close: Callable[[], None] | None = None):
        import imageio.v2 as iio2

        self.path = Path(path)
        self.height = height
        self._w = iio2.get_writer(str(self.path), fps=fps, codec="libx264", quality=6,
                                  pixelformat="yuv420p", macro_block_size=8,
                                  ffmpeg_log_level="error",
                                  output_params=["-preset", "veryfast"])
        self.frames = 0
        self._on_close = on_close  # run on the thread that composed the frames
        self._last_external: np.ndarray | None = None
        self._error: BaseException | None = None
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._queue = queue.Queue(maxsize=QUEUE_FRAMES)
            self._thread = threading.Thread(target=self._work, name="vs-mujoco-video",
                                            daemon=True)
            self._thread.start()

    def add(self, camera: np.ndarray, external: np.ndarray | Callable[[], np.ndarray] | None,
            measured: list[Ellipse | None], desired: list[Ellipse], tracks: list[np.ndarray],
            colors, text: str) -> None:
        """Compose and append one frame (all ellipses and tracks in camera pixels), now or on
        the encoder thread. ``external``: the external view, a function that renders it (on
        the encoder thread), or None to repeat the last one.

        Raises:
            the encoder thread's exception, if an earlier frame failed there.
        """
        self._raise()
        args = (camera, external, list(measured), desired, tracks, colors, text)
        if self._queue is None:
            self._write(*args)
        else:
            self._queue.put(args)

    def _work(self) -> None:
        assert self._queue is not None
        while True:
            args = self._queue.get()
            if args is None:
                self._close_hook()
                return
            if self._error is None:
                try:
                    self._write(*args)
                except BaseException as e:  # handed to the loop's thread by add() / close()
                    self._error = e

    def _close_hook(self) -> None:
        if self._on_close is not None:
            try:
                self._on_close()
            except BaseException as e:
                self._error = self._error or e
            self._on_close = None

    def _raise(self) -> None:
        if self._error is not None:
            e, self._error = self._error, None
            raise e

    def _write(self, camera: np.ndarray, external, measured: list[Ellipse | None],
               desired: list[Ellipse], tracks: list[np.ndarray], colors, text: str) -> None:
        import cv2

        if callable(external):
            external = external()
        if external is None:
            external = self._last_external
        if external is None:
            raise ValueError("the first video frame needs an external view")
        self._last_external = external

        img = camera.copy()
        # drawn at full resolution, then scaled
        for tr, c in zip(tracks, colors, strict=True):
            col = tuple(int(255 * x) for x in c)
            cv2.polylines(img, [np.round(tr).astype(np.int32)], False, col, 1, cv2.LINE_AA)
        for e in desired:
            draw_ellipse(img, e, (255, 255, 255), 1)
        for m in measured:
            if m is not None:
                draw_ellipse(img, m, (0, 0, 0), 2)
        h = self.height
        ext = external
        if ext.shape[0] != h:
            ext = cv2.resize(ext, (int(round(ext.shape[1] * h / ext.shape[0])), h),
                             interpolation=cv2.INTER_AREA)
        if img.shape[0] != h:
            img = cv2.resize(img, (int(round(img.shape[1] * h / img.shape[0])), h),
                             interpolation=cv2.INTER_AREA)
        put_text(img, text, (8, 18))  # after scaling, so the text stays readable
        put_text(img, "black: measured  white: desired s*  thin: planned", (8, 38))
        frame = np.concatenate([img, ext], axis=1)
        pad = (-frame.shape[1]) % 8
        if pad:
            frame = np.pad(frame, ((0, 0), (0, pad), (0, 0)))
        self._w.append_data(frame)
        self.frames += 1

    def close(self) -> None:
        """Encode the frames still queued, close the file; raises an encoder failure."""
        try:
            if self._thread is not None and self._queue is not None:
                self._queue.put(None)
                self._thread.join()
                self._thread = None
            else:
                self._close_hook()
        finally:
            self._w.close()
        self._raise()
