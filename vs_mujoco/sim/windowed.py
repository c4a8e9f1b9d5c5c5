"""Windowed renders of the hand camera: only the image boxes the extraction reads.

Two routes (:data:`WINDOW_ROUTES`, the scene's ``camera.render_window``; ``"full"`` renders
the full frame only).

``"exact"``, each pixel equal, bit for bit, to the full frame's: the full frame's viewport
and projection are kept, so the vertex arithmetic (the
projection, the viewport transform, the rasteriser's fixed-point snap) is the full frame's;
the offscreen framebuffer is shrunk (``mjr_resizeOffscreen``) to the smallest one anchored at
OpenGL's window origin (the image's bottom-left corner) that holds the box. Rasterisation,
the clear and the fragment work stop at the framebuffer's edges, and only the box is read
back. A narrowed frustum, or a viewport shifted by the box's corner, changes the vertex
arithmetic and flips single edge pixels; this route does not (measured against the full
frame's crop in ``tests/sim/test_windowed.py``).

``"frustum"``: the GL camera's frustum narrowed to the box (:func:`narrow_frustum`) and the
box rendered into a viewport of its own size at the framebuffer's origin. Only the box's
pixels are cleared and shaded, wherever it lies; the vertex arithmetic differs from the full
frame's, so single edge pixels may flip (what that does to the detections: the same
statuses, the centroids within :data:`FRUSTUM_BOUND_PX`, tested on every frame of the paper
scenes; the second moments move too, by more where one is near zero).

Each call draws only the geoms that may show in its box (the caller's ``keep``: targets and
obstacles whose bounding sphere misses the box's frustum are left out; exact, as the scene
casts no shadows and has no reflections).

The cost of a render call is modelled as a fixed part, a part per framebuffer pixel
(cleared and shaded: the anchored area ``x1 * (H - y0)`` under ``"exact"``, the box's area
under ``"frustum"``, each rounded up to whole tiles) and a part per target or obstacle geom
drawn; :func:`choose_boxes` picks, per frame, one union box, one box per window, or the
full frame, whichever the model says is cheapest. ``scripts/benchmark.py`` measures the
three parts (its ``render_cost`` section).

Boxes are (x0, y0, x1, y1), image px (row 0 at the top), half-open.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.perception.windows import Box, union_box
from vs_mujoco.scene.settings import RENDER_WINDOWS

__all__ = ["CALL_COST_PX", "FRUSTUM_BOUND_PX", "FRUSTUM_CALL_COST_PX", "FRUSTUM_GEOM_COST_PX",
           "GEOM_COST_PX", "KEEP_AREA_FACTOR",
           "RENDER_KINDS", "SOFTWARE_RENDERERS", "TILE_PX", "WINDOW_ROUTES", "CameraFrame",
           "RenderCost", "WindowRenderer", "anchored_area_px", "choose_boxes",
           "framebuffer_size", "frustum_normals", "is_software_renderer", "narrow_frustum",
           "render_cost_px", "renderer_strings", "viewport_area_px"]

#: the routes of a windowed render (the scene's ``camera.render_window``): bit for bit the
#: full frame's; through a narrowed frustum; the full frame only
WINDOW_ROUTES = RENDER_WINDOWS
#: llvmpipe's tile [px]: framebuffer sizes are rounded up to it
TILE_PX = 64
#: a framebuffer is kept for a smaller box while its area is at most this many times the
#: box's framebuffer (:func:`framebuffer_size`)
KEEP_AREA_FACTOR = 1.5
#: the fixed cost of one render call of the ``"exact"`` route (scene upload, state set-up,
#: the clear, the floor's vertex work), in the cost of framebuffer pixels; fitted by
#: ``scripts/benchmark.py``'s ``render_cost`` section (800 x 600, Mesa llvmpipe, 2 cores)
CALL_COST_PX = 50_000
#: the cost of one target or obstacle geom that shows in an ``"exact"`` call's box (its
#: vertex work and its pixels: the fit's term per geom drawn), in framebuffer pixels
GEOM_COST_PX = 30_000
#: the same two for the ``"frustum"`` route (same fit)
FRUSTUM_CALL_COST_PX = 57_000
FRUSTUM_GEOM_COST_PX = 70_000
#: the largest change [px] the ``"frustum"`` route makes to an ellipse's centroid against the
#: full frame's detection, on every frame of the paper scenes (``tests/sim/test_windowed.py``);
#: the statuses are the same
FRUSTUM_BOUND_PX = 0.02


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


def _whole_tiles(n: int, limit: int) -> int:
    """``n`` [px] rounded up to a whole number of :data:`TILE_PX`, at most ``limit``."""
    return min(limit, -(-n // TILE_PX) * TILE_PX)


def framebuffer_size(box: Box, shape: tuple[int, ...]) -> tuple[int, int]:
    """(width, height) [px] of the framebuffer a windowed render of ``box`` uses in an image
    of ``shape`` (H, W, ...): from the image's bottom-left corner (OpenGL's origin) to the
    box's top-right one, ``x1`` by ``H - y0``, each rounded up to a whole number of
    :data:`TILE_PX` (fewer reallocations as the box moves) and at most the image's."""
    H, W = int(shape[0]), int(shape[1])
    return _whole_tiles(int(box[2]), W), _whole_tiles(H - int(box[1]), H)


def anchored_area_px(box: Box, shape: tuple[int, ...]) -> int:
    """The pixels a windowed render of ``box`` clears and shades: the area of its
    :func:`framebuffer_size`."""
    w, h = framebuffer_size(box, shape)
    return w * h


def viewport_area_px(box: Box, shape: tuple[int, ...]) -> int:
    """The pixels a ``"frustum"`` render of ``box`` clears and shades: its width and height,
    each rounded up to whole tiles and at most the image's of ``shape`` (H, W, ...)."""
    H, W = int(shape[0]), int(shape[1])
    return (_whole_tiles(int(box[2]) - int(box[0]), W)
            * _whole_tiles(int(box[3]) - int(box[1]), H))


@dataclass(frozen=True)
class RenderCost:
    """The cost model of one render call: ``call_px`` + ``geom_px`` per target or obstacle
    geom drawn + one per pixel cleared and shaded (the route's area: :func:`anchored_area_px`
    for ``"exact"``, :func:`viewport_area_px` for ``"frustum"``); pixel units."""

    call_px: float = CALL_COST_PX
    geom_px: float = GEOM_COST_PX
    route: str = "exact"

    @classmethod
    def for_route(cls, route: str) -> RenderCost:
        """The fitted costs of ``route`` (``"exact"`` or ``"frustum"``)."""
        if route == "frustum":
            return cls(FRUSTUM_CALL_COST_PX, FRUSTUM_GEOM_COST_PX, route)
        return cls(CALL_COST_PX, GEOM_COST_PX, route)

    def area(self, box: Box, shape: tuple[int, ...]) -> int:
        return (viewport_area_px if self.route == "frustum" else anchored_area_px)(box, shape)


def render_cost_px(boxes: Sequence[Box], shape: tuple[int, ...],
                   call_cost_px: float | RenderCost = CALL_COST_PX,
                   geoms: Sequence[int] | None = None) -> float:
    """The modelled cost of rendering ``boxes`` one call each in an image of ``shape``:
    ``len(boxes)`` calls, the geoms drawn in each (``geoms``, one count per box; none by
    default) and their areas (:class:`RenderCost`; a number is the call cost of the
    ``"exact"`` route without a geom cost), in pixel units."""
    cost = (call_cost_px if isinstance(call_cost_px, RenderCost)
            else RenderCost(float(call_cost_px), 0.0))
    n_geoms = sum(geoms) if geoms is not None else 0
    return (len(boxes) * cost.call_px + n_geoms * cost.geom_px
            + sum(cost.area(b, shape) for b in boxes))


def choose_boxes(windows: Sequence[Box], shape: tuple[int, ...],
                 call_cost_px: float | RenderCost = CALL_COST_PX,
                 geoms_in: Any = None) -> list[Box] | None:
    """The boxes to render for the extraction's ``windows`` (one per target; repeats shared)
    in an image of ``shape`` (H, W, ...): the union of the distinct windows, or each of them,
    whichever :func:`render_cost_px` says is cheaper (the union on a tie); None (render the
    full frame) when the full frame costs no more than that. ``geoms_in(box)`` counts the
    target and obstacle geoms a call for ``box`` draws (None: the geom cost is left out)."""
    H, W = int(shape[0]), int(shape[1])
    distinct: list[Box] = list(dict.fromkeys(
        (int(b[0]), int(b[1]), int(b[2]), int(b[3])) for b in windows))
    if not distinct:
        return None

    def cost(boxes: list[Box]) -> float:
        counts = None if geoms_in is None else [int(geoms_in(b)) for b in boxes]
        return render_cost_px(boxes, shape, call_cost_px, counts)

    union = [union_box(distinct)]
    best, best_cost = union, cost(union)
    if len(distinct) > 1:
        each = cost(distinct)
        if each < best_cost:
            best, best_cost = distinct, each
    if cost([(0, 0, W, H)]) <= best_cost:
        return None
    return best


def narrow_frustum(camera: Any, box: Box, shape: tuple[int, ...]) -> None:
    """Narrow a GL camera (``mujoco.MjvGLCamera``, as ``update_scene`` set it for the whole
    image of ``shape`` (H, W, ...)) to the image box ``box``, in place: the near-plane
    rectangle of the box's pixels, so that a viewport of the box's size shows them. GL's
    rows run from the bottom: the box's rows y0..y1 are GL's H - y1..H - y0."""
    H, W = int(shape[0]), int(shape[1])
    x0, y0, x1, y1 = box
    left = camera.frustum_center - camera.frustum_width
    right = camera.frustum_center + camera.frustum_width
    bottom, top = camera.frustum_bottom, camera.frustum_top
    sx, sy = (right - left) / W, (top - bottom) / H
    lo_x, hi_x = left + x0 * sx, left + x1 * sx
    camera.frustum_center = 0.5 * (lo_x + hi_x)
    camera.frustum_width = 0.5 * (hi_x - lo_x)
    camera.frustum_bottom, camera.frustum_top = bottom + (H - y1) * sy, bottom + (H - y0) * sy


#: the attributes of an ``mujoco.MjvGeom`` (copied field by field)
_GEOM_FIELDS = ("type", "dataid", "objtype", "objid", "category", "matid", "texcoord",
                "segid", "size", "pos", "mat", "rgba", "emission", "specular", "shininess",
                "reflectance", "label", "camdist", "modelrbound", "transparent")


def _set_frustum(camera: Any, values: tuple[float, float, float, float]) -> None:
    camera.frustum_center, camera.frustum_width, camera.frustum_bottom, camera.frustum_top = (
        values)


def _copy_geom(dst: Any, src: Any) -> None:
    for name in _GEOM_FIELDS:
        v = getattr(src, name)
        if isinstance(v, np.ndarray):
            getattr(dst, name)[...] = v
        else:
            setattr(dst, name, v)


@dataclass
class WindowRenderer:
    """Windowed renders with a ``mujoco.Renderer`` (its GL context, its scene, its size).

    ``route`` is ``"exact"`` or ``"frustum"`` (:data:`WINDOW_ROUTES`). Under ``"exact"`` the
    renderer's offscreen framebuffer is shrunk for each box and restored (to the model's
    ``offwidth`` x ``offheight``) by :meth:`restore` before any full render.
    """

    renderer: Any
    full_size: tuple[int, int]  # the model's offscreen buffer (offwidth, offheight)
    route: str = "exact"
    _size: tuple[int, int] | None = None

    def render(self, boxes: Sequence[Box], out: np.ndarray,
               keep: Sequence[Sequence[int]] | None = None) -> int:
        """Render each box of ``boxes`` (after ``update_scene``) into ``out`` (H, W, 3) uint8
        at its place (row 0 at the top); the other pixels are left as they are. ``keep``:
        per box, the indices of the scene's geoms its call draws, in order (None: all).
        Returns the number of pixels read back."""
        import mujoco

        r = self.renderer
        ctx = r._mjr_context
        if r._gl_context:
            r._gl_context.make_current()
        H, W = r.height, r.width
        scene = r.scene
        full = mujoco.MjrRect(0, 0, W, H)
        ngeom = scene.ngeom
        if keep is not None and all(len(k) == ngeom for k in keep):
            keep = None  # every call draws every geom: nothing to save and restore
        saved = None if keep is None else [copy.copy(scene.geoms[i]) for i in range(ngeom)]
        cams = [(c.frustum_center, c.frustum_width, c.frustum_bottom, c.frustum_top)
                for c in scene.camera] if self.route == "frustum" else []
        read = 0
        for n, (x0, y0, x1, y1) in enumerate(boxes):
            w, h = x1 - x0, y1 - y0
            if saved is not None and keep is not None:
                self._draw_only(saved, keep[n])
            if self.route == "frustum":
                for c, whole in zip(scene.camera, cams, strict=True):
                    _set_frustum(c, whole)
                    narrow_frustum(c, (x0, y0, x1, y1), (H, W))
                rect = mujoco.MjrRect(0, 0, w, h)
                mujoco.mjr_render(rect, scene, ctx)
            else:
                self._fit(framebuffer_size((x0, y0, x1, y1), (H, W)))
                mujoco.mjr_render(full, scene, ctx)
                rect = mujoco.MjrRect(x0, H - y1, w, h)
            buf = np.empty((h, w, 3), np.uint8)
            mujoco.mjr_readPixels(buf, None, rect, ctx)
            out[y0:y1, x0:x1] = buf[::-1]
            read += w * h
        if saved is not None:
            self._draw_only(saved, range(ngeom))
        for c, whole in zip(scene.camera, cams, strict=False):  # no cams: "exact"
            _set_frustum(c, whole)
        return read

    def _draw_only(self, saved: list[Any], keep: Sequence[int]) -> None:
        """The scene's geoms: those of ``saved`` (copies of all of them) at ``keep``, in
        order, and no others."""
        scene = self.renderer.scene
        for j, i in enumerate(keep):
            _copy_geom(scene.geoms[j], saved[i])
        scene.ngeom = len(keep)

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
        full_render_s: wall time [s] :meth:`full` spent rendering (0 until it renders).
    """

    image: np.ndarray
    kind: str
    rendered_px: int
    boxes: tuple[Box, ...] = ()
    render_full: Any = None
    full_render_s: float = 0.0

    def full(self) -> np.ndarray:
        """The full frame (rendered now if the image is windowed; then ``kind`` says so)."""
        if self.kind == "windows":
            t0 = time.perf_counter()
            self.image = self.render_full()
            self.full_render_s += time.perf_counter() - t0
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
