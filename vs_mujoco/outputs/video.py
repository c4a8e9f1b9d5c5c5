"""The run video: the annotated hand-camera image beside an external view of the arm, and
under both a live strip (:class:`LiveStrip`): the largest feature error and the smallest FOV
margin against time, the current frame marked.

H.264 (``libx264``, ``yuv420p``, so browsers play it) through imageio-ffmpeg, one video frame
per camera frame at the camera rate. Drawn on the camera image: the measured ellipses
(black), the current desired ellipses (white), the planned centroid tracks (each target's
colour, thin), and a text line with the frame, time, segment and largest feature error.

Composing and encoding run on a background thread (OpenCV's drawing and the pipe to ffmpeg
release the GIL), fed through a short queue, so that the servo loop only hands over its
images; a failure there is raised by the next :meth:`RunVideo.add` or by :meth:`RunVideo.close`.
The video is encoded into a temporary sibling and renamed to ``video.mp4`` only by a close
that succeeds, so a ``video.mp4`` that exists is complete; :meth:`RunVideo.abort` drops it.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.outputs.atomic import (
    is_storage_fault,
    publish,
    storage_error,
    sync_file,
    temporary_sibling,
)
from vs_mujoco.outputs.drawing import draw_ellipse, put_text

__all__ = ["STRIP_HEIGHT", "VIDEO_HEIGHT", "LiveStrip", "RunVideo", "external_size"]

#: video frame height [px]: the camera image is scaled to it, the external view rendered at it.
VIDEO_HEIGHT = 400
#: frames waiting for the encoder thread at most (then add() waits for it).
QUEUE_FRAMES = 16
#: height [px] of the live strip under the two views
STRIP_HEIGHT = 128  # VIDEO_HEIGHT + this: a multiple of 8 (H.264 blocks)


def _nice_ticks(t_max: float) -> list[float]:
    """Round tick values (1, 2 or 5 times a power of ten apart) from 0 to ``t_max``."""
    raw = t_max / 5
    mag = 10.0 ** np.floor(np.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    return [float(v) for v in np.arange(0.0, t_max + 1e-9, step)]


class LiveStrip:
    """Two small plots drawn with OpenCV under the views, one point added per frame:
    the largest feature error [px] (log scale, with the convergence threshold) and the
    smallest FOV margin [px] (0 = a target touches the border, in red) against time [s].

    The time axis spans ``duration`` [s] (the reference's, or a guess) and doubles whenever
    the run outlasts it; the values' axes follow the data. Drawing costs a few polylines.
    """

    def __init__(self, duration: float = 10.0, threshold_px: float = 1.0,
                 height: int = STRIP_HEIGHT):
        self.height = int(height)
        self.t_max = max(float(duration), 1.0)
        self.threshold_px = float(threshold_px)
        self._t: list[float] = []
        self._err: list[float] = []
        self._fov: list[float] = []

    def add(self, t: float, error_px: float, fov_px: float) -> None:
        self._t.append(float(t))
        self._err.append(float(error_px))
        self._fov.append(float(fov_px))
        while self._t[-1] > self.t_max:
            self.t_max *= 2.0

    def draw(self, width: int) -> np.ndarray:
        """The strip, (height, width, 3) uint8 RGB (``width``: the video frame's)."""
        img = np.full((self.height, width, 3), 24, np.uint8)
        half = width // 2
        t = np.asarray(self._t)
        err = np.asarray(self._err)
        fov = np.asarray(self._fov)
        lerr = np.log10(np.clip(err, 0.1, None))
        fin = np.isfinite(err)
        hi = max(float(np.max(lerr[fin])) if fin.any() else 2.0, 1.0) + 0.1
        self._panel(img, 0, half, t, lerr, (-1.0, hi), "largest feature error [px, log]",
                    [(np.log10(self.threshold_px), (90, 200, 90))],
                    lambda v: f"{10 ** v:g}", [-1.0, 0.0, 1.0, 2.0, 3.0])
        ff = np.isfinite(fov)
        lo = min(float(np.min(fov[ff])) if ff.any() else 0.0, 0.0) - 5.0
        top = max(float(np.max(fov[ff])) if ff.any() else 50.0, 20.0) * 1.1
        step = 10.0 ** np.floor(np.log10(max(top - lo, 1.0)))
        ticks = list(np.arange(np.ceil(lo / step) * step, top, step))
        self._panel(img, half, width - half, t, fov, (lo, top),
                    "smallest FOV margin [px]", [(0.0, (230, 60, 60))],
                    lambda v: f"{v + 0.0:g}",
                    ticks)
        return img

    def _panel(self, img: np.ndarray, x0: int, w: int, t: np.ndarray, y: np.ndarray,
               yr: tuple[float, float], title: str,
               hlines: list[tuple[float, tuple[int, int, int]]], fmt: Callable[[float], str],
               ticks: list[float]) -> None:
        """One plot of ``y`` (N,) against ``t`` (N,) [s] in the columns ``x0``..``x0 + w`` of
        ``img``, its values clipped to ``yr``; ``hlines``: (level, RGB) horizontal lines,
        ``ticks`` labelled with ``fmt``."""
        import cv2

        left, right, top, bottom = x0 + 46, x0 + w - 10, 20, self.height - 22
        cv2.rectangle(img, (left, top), (right, bottom), (90, 90, 90), 1)
        cv2.putText(img, title, (left, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (230, 230, 230), 1,
                    cv2.LINE_AA)
        cv2.putText(img, "t [s]", (right - 30, self.height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                    (200, 200, 200), 1, cv2.LINE_AA)

        def px(tt: ArrayLike, yy: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
            u = left + (right - left) * np.asarray(tt) / self.t_max
            v = bottom - (bottom - top) * (np.asarray(yy) - yr[0]) / (yr[1] - yr[0])
            return u, v

        for tk in ticks:
            if yr[0] <= tk <= yr[1]:
                _, v = px(0.0, tk)
                cv2.putText(img, fmt(tk), (x0 + 4, int(v) + 4), cv2.FONT_HERSHEY_SIMPLEX,
                            0.35, (200, 200, 200), 1, cv2.LINE_AA)
                cv2.line(img, (left - 3, int(v)), (left, int(v)), (200, 200, 200), 1)
        for tk in _nice_ticks(self.t_max):
            u, _ = px(tk, 0.0)
            if u > right - 40:  # the axis label "t [s]" is there
                continue
            cv2.putText(img, f"{tk:g}", (int(u) - 6, bottom + 13), cv2.FONT_HERSHEY_SIMPLEX,
                        0.35, (200, 200, 200), 1, cv2.LINE_AA)
        for level, col in hlines:
            if yr[0] <= level <= yr[1]:
                _, v = px(0.0, level)
                cv2.line(img, (left, int(v)), (right, int(v)), col, 1, cv2.LINE_AA)
        ok = np.isfinite(y)
        if ok.sum() >= 1:
            u, v = px(t[ok], np.clip(y[ok], yr[0], yr[1]))
            pts = np.stack([u, v], -1)
            cv2.polylines(img, [np.round(pts * 16).astype(np.int32)], False, (255, 255, 255),
                          1, cv2.LINE_AA, 4)
            cv2.circle(img, (int(round(u[-1] * 16)), int(round(v[-1] * 16))), 3 * 16,
                       (255, 200, 0), -1, cv2.LINE_AA, 4)
        if len(t):
            u, _ = px(t[-1], 0.0)
            cv2.line(img, (int(u), top), (int(u), bottom), (255, 200, 0), 1)


def external_size(height: int = VIDEO_HEIGHT) -> tuple[int, int]:
    """(w, h) of the external view rendered for the video (4:3)."""
    return (4 * height // 3, height)


class RunVideo:
    """Writes ``video.mp4`` frame by frame (closed by :meth:`close`, also on failure).

    With ``background`` (default) the frames are composed and encoded on a thread of their
    own; the arrays handed to :meth:`add` must not be changed afterwards.
    """

    def __init__(self, path: Path, fps: float, height: int = VIDEO_HEIGHT,
                 background: bool = True, on_close: Callable[[], None] | None = None,
                 strip: LiveStrip | None = None, external_caption: str = "",
                 point_map: Callable[[np.ndarray], np.ndarray] | None = None,
                 sink: Callable[[np.ndarray], None] | None = None):
        import imageio.v2 as iio2

        self.path = Path(path)
        self.height = height
        #: what ffmpeg writes into; renamed to ``path`` by a :meth:`close` that succeeds
        self.tmp = temporary_sibling(self.path, keep_suffix=True)
        try:
            self._w = iio2.get_writer(str(self.tmp), fps=fps, codec="libx264", quality=6,
                                      pixelformat="yuv420p", macro_block_size=8,
                                      ffmpeg_log_level="fatal",
                                      # one encoder thread: the same file for less CPU,
                                      # and a core left to the render
                                      output_params=["-preset", "veryfast", "-threads", "1"])
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        self.frames = 0
        self._on_close = on_close  # run on the thread that composed the frames
        self.strip = strip  # fed and drawn on the composing thread
        self.external_caption = external_caption  # written on the external view
        #: maps the overlays' (undistorted) pixels into the camera image (lens distortion)
        self.point_map = point_map
        #: also handed every composed frame (H, W, 3) uint8, before it is encoded
        self.sink = sink
        self._last_external: np.ndarray | None = None
        self._error: BaseException | None = None
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._queue = queue.Queue(maxsize=QUEUE_FRAMES)
            self._thread = threading.Thread(target=self._work, name="vs-mujoco-video",
                                            daemon=True)
            self._thread.start()

    def add(self, camera: np.ndarray | Callable[[], np.ndarray],
            external: np.ndarray | Callable[[], np.ndarray] | None,
            measured: list[Ellipse | None], desired: list[Ellipse], tracks: list[np.ndarray],
            colors: Sequence[Sequence[float]], text: str,
            point: tuple[float, float, float] | None = None) -> None:
        """Compose and append one frame (all ellipses and tracks in camera pixels), now or on
        the encoder thread. ``camera``: the camera image, or a function that renders it (on
        the encoder thread). ``external``: the external view, a function that renders it (on
        the encoder thread), or None to repeat the last one. ``point``: (t [s], largest
        error [px], smallest FOV margin [px]) added to the live strip, if there is one.

        Raises:
            Exception: the encoder thread's exception, if an earlier frame failed there.
        """
        self._raise()
        args = (camera, external, list(measured), desired, tracks, colors, text, point)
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

    def _write(self, camera: np.ndarray | Callable[[], np.ndarray],
               external: np.ndarray | Callable[[], np.ndarray] | None,
               measured: list[Ellipse | None], desired: list[Ellipse], tracks: list[np.ndarray],
               colors: Sequence[Sequence[float]], text: str,
               point: tuple[float, float, float] | None = None) -> None:
        import cv2

        if callable(camera):
            camera = camera()
        if callable(external):
            external = external()
        if external is None:
            external = self._last_external
        if external is None:
            raise InvalidArgumentError("RunVideo.add: external is None on the first frame; "
                                       "pass the external view (an image or a function that "
                                       "renders it) with the first frame")
        self._last_external = external

        h = self.height
        # the camera image scaled to the video's height first (bilinear: far cheaper than
        # area averaging, the largest cost of a frame at 800 x 600), the overlays drawn
        # at that scale (pixel centres mapped: x' = (x + 0.5) s - 0.5)
        s = h / camera.shape[0]
        img = (camera.copy() if camera.shape[0] == h else
               cv2.resize(camera, (int(round(camera.shape[1] * s)), h),
                          interpolation=cv2.INTER_LINEAR))
        pm0 = self.point_map

        def pm(p: np.ndarray) -> np.ndarray:
            return ((p if pm0 is None else pm0(p)) + 0.5) * s - 0.5

        for tr, c in zip(tracks, colors, strict=True):
            col = tuple(int(255 * x) for x in c)
            tr = pm(np.asarray(tr, dtype=float)) if len(tr) else np.zeros((0, 2))
            cv2.polylines(img, [np.round(tr).astype(np.int32)], False, col, 1, cv2.LINE_AA)
        for e in desired:
            draw_ellipse(img, e, (255, 255, 255), 1, pm)
        for m in measured:
            if m is not None:
                draw_ellipse(img, m, (0, 0, 0), 2, pm)
        ext = external
        if ext.shape[0] != h:
            ext = cv2.resize(ext, (int(round(ext.shape[1] * h / ext.shape[0])), h),
                             interpolation=cv2.INTER_AREA)
        put_text(img, text, (8, 18))  # after scaling, so the text stays readable
        put_text(img, "black: measured  white: desired s*  thin: planned", (8, 38))
        if self.external_caption:
            ext = ext.copy()
            put_text(ext, self.external_caption, (8, 18))
        frame = np.concatenate([img, ext], axis=1)
        if self.strip is not None:
            if point is not None:
                self.strip.add(*point)
            frame = np.concatenate([frame, self.strip.draw(frame.shape[1])], axis=0)
        pad_h, pad_w = (-frame.shape[0]) % 8, (-frame.shape[1]) % 8
        if pad_h or pad_w:
            frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)))
        if self.sink is not None:
            self.sink(frame)
        self._w.append_data(frame)
        self.frames += 1

    def close(self) -> None:
        """Encode the frames still queued, close the file and move it to ``path`` (synced
        first: a video that exists is complete); on any failure the partial file is removed
        and the failure raised (a full disk as
        :class:`~vs_mujoco.exceptions.StorageError`)."""
        try:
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
            sync_file(self.tmp)
            publish(self.tmp, self.path)
        except Exception as e:
            self.tmp.unlink(missing_ok=True)
            if is_storage_fault(e):
                raise storage_error(self.path, e, self.path.name) from e
            raise
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise

    def abort(self) -> None:
        """Stop after a failure: drop the frames still queued, close the encoder and remove
        the partial file (nothing is raised; ``path`` is not written)."""
        if self._thread is not None and self._queue is not None:
            self._error = self._error or RuntimeError("aborted")  # the thread skips the rest
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        else:
            with contextlib.suppress(BaseException):
                self._close_hook()
        with contextlib.suppress(BaseException):
            self._w.close()
        self.tmp.unlink(missing_ok=True)
