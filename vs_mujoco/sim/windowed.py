"""Windowed renders of the hand camera: only the image boxes the extraction reads, each pixel
equal, bit for bit, to the full frame's.

The route: the full frame's viewport and projection are kept, so the vertex arithmetic (the
projection, the viewport transform, the rasteriser's fixed-point snap) is the full frame's;
the offscreen framebuffer is shrunk (``mjr_resizeOffscreen``) to the smallest one anchored at
OpenGL's window origin (the image's bottom-left corner) that holds the box. Rasterisation,
the clear and the fragment work stop at the framebuffer's edges, and only the box is read
back. A narrowed frustum, or a viewport shifted by the box's corner, changes the vertex
arithmetic and flips single edge pixels; this route does not (measured against the full
frame's crop in ``tests/sim/test_windowed.py``).

The cost of a render call is modelled as a fixed part plus a part per framebuffer pixel
(cleared and shaded: the anchored area ``x1 * (H - y0)``, rounded up to whole tiles);
:func:`choose_boxes` picks, per frame, one union box, one box per window, or the full frame,
whichever the model says is cheapest. ``scripts/benchmark.py`` measures both parts (its
``windowed`` section).

Boxes are (x0, y0, x1, y1), image px (row 0 at the top), half-open.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.perception.windows import Box, union_box

__all__ = ["CALL_COST_PX", "KEEP_AREA_FACTOR", "RENDER_KINDS", "SOFTWARE_RENDERERS",
           "TILE_PX", "CameraFrame", "WindowRenderer", "anchored_area_px", "choose_boxes",
           "framebuffer_size", "frustum_normals", "is_software_renderer", "render_cost_px",
           "renderer_strings"]

#: llvmpipe's tile [px]: framebuffer sizes are rounded up to it
TILE_PX = 64
#: a framebuffer is kept for a smaller box while its area is at most this many times the
#: box's framebuffer (:func:`framebuffer_size`)
KEEP_AREA_FACTOR = 1.5
#: the fixed cost of one render call (scene upload, state set-up, vertex work of every drawn
#: geom), in the cost of framebuffer pixels: about 1.2 ms against about 14 ns per pixel
#: (800 x 600, Mesa llvmpipe, 2 cores)
CALL_COST_PX = 80_000


def frustum_normals(intr: Intrinsics, grow_px: float = 2.0, box: Box | None = None
                    ) -> np.ndarray:
    """Inward normals (5, 3), OpenCV camera frame, of the planes through the camera centre
    bounding what the image of ``intr`` (or its ``box``: image px, half-open) can show, its
    edges grown by ``grow_px``, and of z = 0. Pixel x covers [x - 0.5, x + 0.5]."""
    x0, y0, x1, y1 = (0, 0, intr.width, intr.height) if box is None else box
    u0 = (x0 - 0.5 - grow_px - intr.cx) / intr.fx
    u1 = (x1 - 0.5 + grow_px - intr.cx) / intr.fx
    v0 = (y0 - 0.5 - grow_px - intr.cy) / intr.fy
    v1 = (y1 - 0.5 + grow_px - intr.cy) / intr.fy
    return np.array([[1.0, 0.0, -u0], [-1.0, 0.0, u1], [0.0, 1.0, -v0], [0.0, -1.0, v1],
                     [0.0, 0.0, 1.0]])


def framebuffer_size(box: Box, shape: tuple[int, ...]) -> tuple[int, int]:
    """(width, height) [px] of the framebuffer a windowed render of ``box`` uses in an image
    of ``shape`` (H, W, ...): from the image's bottom-left corner (OpenGL's origin) to the
    box's top-right one, ``x1`` by ``H - y0``, each rounded up to a whole number of
    :data:`TILE_PX` (fewer reallocations as the box moves) and at most the image's."""
    H, W = int(shape[0]), int(shape[1])
    w, h = int(box[2]), H - int(box[1])
    return min(W, -(-w // TILE_PX) * TILE_PX), min(H, -(-h // TILE_PX) * TILE_PX)


def anchored_area_px(box: Box, shape: tuple[int, ...]) -> int:
    """The pixels a windowed render of ``box`` clears and shades: the area of its
    :func:`framebuffer_size`."""
    w, h = framebuffer_size(box, shape)
    return w * h


def render_cost_px(boxes: Sequence[Box], shape: tuple[int, ...],
                   call_cost_px: float = CALL_COST_PX) -> float:
    """The modelled cost of rendering ``boxes`` one call each in an image of ``shape``:
    ``len(boxes) * call_cost_px`` plus their anchored areas (:func:`anchored_area_px`), in
    pixel units."""
    return len(boxes) * float(call_cost_px) + sum(anchored_area_px(b, shape) for b in boxes)


def choose_boxes(windows: Sequence[Box], shape: tuple[int, ...],
                 call_cost_px: float = CALL_COST_PX) -> list[Box] | None:
    """The boxes to render for the extraction's ``windows`` (one per target; repeats shared)
    in an image of ``shape`` (H, W, ...): the union of the distinct windows, or each of them,
    whichever :func:`render_cost_px` says is cheaper (the union on a tie); None (render the
    full frame) when the full frame costs no more than that."""
    H, W = int(shape[0]), int(shape[1])
    distinct: list[Box] = list(dict.fromkeys(
        (int(b[0]), int(b[1]), int(b[2]), int(b[3])) for b in windows))
    if not distinct:
        return None
    union = [union_box(distinct)]
    best = union
    if len(distinct) > 1 and render_cost_px(distinct, shape, call_cost_px) < render_cost_px(
            union, shape, call_cost_px):
        best = distinct
    if render_cost_px([(0, 0, W, H)], shape, call_cost_px) <= render_cost_px(
            best, shape, call_cost_px):
        return None
    return best


@dataclass
class WindowRenderer:
    """Windowed renders with a ``mujoco.Renderer`` (its GL context, its scene, its size).

    The renderer's offscreen framebuffer is shrunk for each box and restored (to the model's
    ``offwidth`` x ``offheight``) by :meth:`restore` before any full render.
    """

    renderer: Any
    full_size: tuple[int, int]  # the model's offscreen buffer (offwidth, offheight)
    _size: tuple[int, int] | None = None

    def render(self, boxes: Sequence[Box], out: np.ndarray) -> int:
        """Render each box of ``boxes`` (after ``update_scene``) into ``out`` (H, W, 3) uint8
        at its place (row 0 at the top); the other pixels are left as they are. Returns the
        number of pixels read back."""
        import mujoco

        r = self.renderer
        ctx = r._mjr_context
        if r._gl_context:
            r._gl_context.make_current()
        H, W = r.height, r.width
        full = mujoco.MjrRect(0, 0, W, H)
        read = 0
        for x0, y0, x1, y1 in boxes:
            self._fit(framebuffer_size((x0, y0, x1, y1), (H, W)))
            mujoco.mjr_render(full, r.scene, ctx)
            w, h = x1 - x0, y1 - y0
            buf = np.empty((h, w, 3), np.uint8)
            mujoco.mjr_readPixels(buf, None, mujoco.MjrRect(x0, H - y1, w, h), ctx)
            out[y0:y1, x0:x1] = buf[::-1]
            read += w * h
        return read

    def restore(self) -> None:
        """The full offscreen framebuffer again (before a full render)."""
        if self._size is not None:
            if self.renderer._gl_context:
                self.renderer._gl_context.make_current()
            self._resize(self.full_size)
            self._size = None

    def _fit(self, need: tuple[int, int]) -> None:
        """A framebuffer holding ``need`` (width, height): the current one if it does and is
        at most :data:`KEEP_AREA_FACTOR` times as large (a reallocation costs more than the
        extra pixels), else one of ``need``'s size."""
        have = self._size or self.full_size
        if not (have[0] >= need[0] and have[1] >= need[1]
                and have[0] * have[1] <= KEEP_AREA_FACTOR * need[0] * need[1]):
            self._resize(need)

    def _resize(self, size: tuple[int, int]) -> None:
        import mujoco

        if size != self._size:
            ctx = self.renderer._mjr_context
            mujoco.mjr_resizeOffscreen(int(size[0]), int(size[1]), ctx)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, ctx)
            self._size = size


#: what a frame's image was rendered as (the record's ``render_kind`` is an index here):
#: the full frame; the windows only; the windows, then the full frame for the extraction's
#: whole-image search (a target missing from its window or reaching its edge)
RENDER_KINDS = ("full", "windows", "windows_then_full")


@dataclass
class CameraFrame:
    """One hand-camera image as the loop gets it.

    Attributes:
        image: (H, W, 3) uint8 RGB; after a windowed render only the boxes hold the frame's
            pixels (the rest is zero) until :meth:`full` is called.
        kind: one of :data:`RENDER_KINDS`.
        rendered_px: pixels rendered and read back for this frame.
        boxes: the boxes rendered (empty: the full frame only).
        render_full: renders the full frame (the simulation's ``render_camera``).
    """

    image: np.ndarray
    kind: str
    rendered_px: int
    boxes: tuple[Box, ...] = ()
    render_full: Any = None

    def full(self) -> np.ndarray:
        """The full frame (rendered now if the image is windowed; then ``kind`` says so)."""
        if self.kind == "windows":
            self.image = self.render_full()
            self.kind = "windows_then_full"
            self.rendered_px += int(self.image.shape[0] * self.image.shape[1])
        return self.image


def renderer_strings(renderer: Any) -> dict[str, str]:
    """The OpenGL ``vendor``, ``renderer`` and ``version`` strings of a ``mujoco.Renderer``'s
    context (PyOpenGL, a dependency of mujoco's Python package); "unknown" where they cannot
    be read."""
    out = dict.fromkeys(("vendor", "renderer", "version"), "unknown")
    try:
        from OpenGL import GL

        if renderer._gl_context:
            renderer._gl_context.make_current()
        for k, name in (("vendor", GL.GL_VENDOR), ("renderer", GL.GL_RENDERER),
                        ("version", GL.GL_VERSION)):
            s = GL.glGetString(name)
            if s:
                out[k] = s.decode(errors="replace")
    except Exception:  # no PyOpenGL, or a backend it cannot query: say unknown
        pass
    return out


#: renderer names of software rasterisers (lower case)
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "swiftshader", "software")


def is_software_renderer(strings: dict[str, str]) -> bool:
    """Whether the GL ``renderer`` string names a CPU rasteriser (Mesa llvmpipe, ...)."""
    return any(s in strings.get("renderer", "").lower() for s in SOFTWARE_RENDERERS)
