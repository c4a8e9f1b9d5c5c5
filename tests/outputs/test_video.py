"""The run video's writer: frames in order from the encoder thread, failures surfaced."""

import numpy as np
import pytest

from vs_mujoco.geometry.projection import Ellipse
from vs_mujoco.outputs.video import RunVideo


def _frame(k):
    img = np.zeros((120, 160, 3), np.uint8)
    img[:, :, 0] = 10 * k  # the frame's number in its red level
    return img


@pytest.mark.parametrize("background", [True, False])
def test_frames_arrive_in_order(tmp_path, background):
    import imageio.v3 as iio

    v = RunVideo(tmp_path / "v.mp4", 30.0, height=120, background=background)
    e = Ellipse.from_axes(80.0, 60.0, 20.0, 10.0, 0.2)
    for k in range(20):
        v.add(_frame(k), np.zeros((120, 160, 3), np.uint8), [e], [e], [np.zeros((2, 2))],
              [(1, 0, 0)], f"frame {k}")
    v.close()
    assert v.frames == 20
    frames = iio.imread(tmp_path / "v.mp4")
    assert len(frames) == 20
    red = [float(np.median(f[100:, 20:60, 0])) for f in frames]  # away from text and ellipse
    np.testing.assert_allclose(red, 10 * np.arange(20), atol=6)


def test_an_encoder_failure_is_raised_by_close(tmp_path):
    v = RunVideo(tmp_path / "v.mp4", 30.0, height=120)
    v.add(None, np.zeros((120, 160, 3), np.uint8), [], [], [], [],
          "a frame that cannot be drawn")  # fails on the thread
    with pytest.raises(AttributeError):
        v.close()


def test_external_view_rendered_on_the_encoder_thread(tmp_path, quick_sim):
    """An external view given as a function is rendered on the encoder thread (a renderer of
    its own, made there): the frames equal the main thread's render of the same joints."""
    import threading

    import imageio.v3 as iio

    sim, scene = quick_sim
    view = sim.external_view((160, 120))
    threads = []

    def render(q):
        threads.append(threading.current_thread().name)
        return view.render(q)

    v = RunVideo(tmp_path / "v.mp4", 30.0, height=120, on_close=view.close)
    e = Ellipse.from_axes(80.0, 60.0, 20.0, 10.0, 0.2)
    qpos = sim.data.qpos.copy()
    for k in range(4):
        v.add(_frame(k), (lambda q=qpos: render(q)) if k % 2 == 0 else None, [e], [e],
              [np.zeros((2, 2))], [(1, 0, 0)], f"frame {k}")
    v.close()
    assert threads == ["vs-mujoco-video"] * 2
    main = sim.render_external((160, 120))
    frames = iio.imread(tmp_path / "v.mp4")
    assert len(frames) == 4
    # the right half is the external view (H.264: compare loosely)
    assert np.mean(np.abs(frames[0][:, 160:320].astype(float) - main)) < 6.0


def test_live_strip_marks_the_current_time():
    """The strip's cursor (its brightest yellow column) moves with the last point's time,
    at left + (right - left) t / t_max; t_max doubles when the run outlasts it."""
    from vs_mujoco.outputs.video import STRIP_HEIGHT, LiveStrip

    s = LiveStrip(duration=4.0)
    cols = []
    for k in range(60):
        s.add(0.1 * k, 50.0 * np.exp(-0.1 * k), 20.0 + k)
        if k in (9, 29):
            img = s.draw(800)
            assert img.shape == (STRIP_HEIGHT, 800, 3)
            cursor = np.all(img[60:90, :400] == (255, 200, 0), axis=-1).sum(axis=0)
            cols.append(int(np.argmax(cursor)))
    left, right = 46, 400 - 10
    np.testing.assert_allclose(cols, [left + (right - left) * t / 4.0 for t in (0.9, 2.9)],
                               atol=1.0)
    s.add(4.5, 1.0, 1.0)
    assert s.t_max == 8.0


def test_live_strip_under_the_video(tmp_path):
    import imageio.v3 as iio

    from vs_mujoco.outputs.video import STRIP_HEIGHT, LiveStrip

    v = RunVideo(tmp_path / "v.mp4", 30.0, height=120, strip=LiveStrip())
    for k in range(3):
        v.add(_frame(k), np.zeros((120, 160, 3), np.uint8), [], [], [], [], "x",
              point=(0.1 * k, 10.0, 5.0))
    v.close()
    frames = iio.imread(tmp_path / "v.mp4")
    assert frames.shape[1:3] == (120 + STRIP_HEIGHT, 320)


def test_overlays_land_on_the_scaled_image(tmp_path):
    """A 320 x 240 camera image in a 120 px high video (scale 1/2): the measured ellipse's
    black outline lies where the ellipse's points map ((x + 0.5) s - 0.5), not elsewhere."""
    frames: list = []  # the composed frames, before encoding
    v = RunVideo(tmp_path / "v.mp4", 30.0, height=120, background=False, sink=frames.append)
    cam = np.full((240, 320, 3), 255, np.uint8)
    e = Ellipse.from_axes(200.0, 170.0, 60.0, 30.0, 0.3)  # below the captions
    v.add(cam, np.full((120, 160, 3), 255, np.uint8), [e], [], [], [], "")
    v.close()
    f = frames[0].astype(int)
    s = 0.5
    b = (e.boundary(90) + 0.5) * s - 0.5
    on = [f[int(round(y)), int(round(x))].sum() for x, y in b]
    assert max(on) < 3 * 128, max(on)  # dark on the outline
    # half-way between the centre and the outline, and as far beyond it: white
    c = (np.array([e.xc, e.yc]) + 0.5) * s - 0.5
    for k in (0.5, 1.5):
        p = c + k * (b - c)
        assert min(f[int(round(y)), int(round(x))].sum() for x, y in p) > 3 * 200


def test_a_first_frame_without_an_external_view_is_refused(tmp_path):
    """None repeats the last external view, so the first frame must bring one."""
    from vs_mujoco.exceptions import InvalidArgumentError

    v = RunVideo(tmp_path / "v.mp4", 30.0, height=120, background=False)
    with pytest.raises(InvalidArgumentError, match="external is None on the first frame"):
        v.add(_frame(0), None, [], [], [], [], "no external view")
    v.close()
