"""Annotations on camera images (outputs/drawing.py), read back from the pixels: where an
ellipse is drawn against its analytic outline, where the extreme points' crosses are, and
the text's outline."""

import numpy as np

from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.outputs.drawing import draw_ellipse, draw_extremes, put_text

E = Ellipse.from_axes(80.3, 60.7, 40.0, 22.0, np.radians(30.0), units="px")


def _distance_to_outline(xs, ys, e, n=5000):
    """Each pixel's distance [px] to a dense sampling of the ellipse's outline (brute force,
    from the parametric form written out: centre + R(angle) diag(a, b) (cos t, sin t))."""
    a, b = e.semi_axes
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(e.angle), np.sin(e.angle)
    px = e.xc + c * a * np.cos(t) - s * b * np.sin(t)
    py = e.yc + s * a * np.cos(t) + c * b * np.sin(t)
    d = np.hypot(xs[:, None] - px[None], ys[:, None] - py[None])
    return d.min(axis=1), np.stack([px, py], -1)


def test_the_drawn_ellipse_lies_on_its_outline():
    """Every drawn pixel (anti-aliased: any non-zero one) is within 1.5 px of the outline
    (a 1-px line, its anti-aliased fringe, sub-pixel placement), and the outline passes
    within 1 px of a drawn pixel all the way round; a point_map shifting by (+12, -5) moves
    the drawing by exactly that."""
    img = np.zeros((130, 170, 3), np.uint8)
    draw_ellipse(img, E, (255, 255, 255))
    ys, xs = np.nonzero(img[..., 0])
    d, outline = _distance_to_outline(xs.astype(float), ys.astype(float), E)
    assert d.max() < 1.5, d.max()
    strong = img[ys, xs, 0] > 128
    lit = np.stack([xs[strong], ys[strong]], -1).astype(float)
    gap = np.min(np.hypot(*(outline[::50, None, :] - lit[None]).transpose(2, 0, 1)), axis=1)
    assert gap.max() < 1.0, gap.max()
    shifted = np.zeros_like(img)
    draw_ellipse(shifted, E, (255, 255, 255), point_map=lambda p: p + [12.0, -5.0])
    ref = np.zeros_like(img)
    ref[:-5, 12:] = img[5:, :-12]
    np.testing.assert_array_equal(shifted, ref)


def test_the_extreme_points_are_marked():
    """Crosses at (Xmax, Yc), (Xmin, Yc), (Xc, Ymax), (Xc, Ymin) of eq. (14) (xc +- sqrt(mu20),
    yc +- sqrt(mu02)) and at the centre: each cross's centre pixel lit, and no pixel lit
    more than 4 px (the 7-px marker's half size, anti-aliased) from one of them."""
    img = np.zeros((130, 170, 3), np.uint8)
    draw_extremes(img, E, (0, 255, 0))
    sx, sy = np.sqrt(E.mu20), np.sqrt(E.mu02)
    pts = np.array([(E.xc + sx, E.yc), (E.xc - sx, E.yc), (E.xc, E.yc + sy),
                    (E.xc, E.yc - sy), (E.xc, E.yc)])
    for u, v in np.round(pts).astype(int):
        assert img[v, u, 1] > 200 and img[v, u, 0] == 0
    ys, xs = np.nonzero(img[..., 1])
    d = np.min(np.hypot(xs[:, None] - np.round(pts[:, 0]), ys[:, None] - np.round(pts[:, 1])),
               axis=1)
    assert d.max() <= 4.0 * np.sqrt(2)
    assert len(xs) >= 5 * 13  # five crosses of two 7-px strokes (less the shared centre)


def test_text_in_its_colour_with_a_dark_outline():
    """The text's own pixels in its colour; around them, black where the background was
    grey (the one-pixel outline at every offset)."""
    img = np.full((40, 200, 3), 128, np.uint8)
    put_text(img, "frame 12", (10, 25), (255, 0, 0))
    red = (img[..., 0] == 255) & (img[..., 1] == 0)
    black = np.all(img == 0, axis=-1)
    assert red.sum() > 20 and black.sum() > red.sum()
    ys, xs = np.nonzero(red)
    assert xs.min() > 5 and xs.max() < 110 and ys.min() > 10 and ys.max() < 30
    changed = np.any(img != 128, axis=-1)
    cy, cx = np.nonzero(changed)
    assert cx.min() >= 8 and cy.max() <= 28  # nothing drawn far from the text's box
