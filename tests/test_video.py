"""The run video's writer: frames in order from the encoder thread, failures surfaced."""

import numpy as np
import pytest

from vs_mujoco.projection import Ellipse
from vs_mujoco.video import RunVideo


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
    v.add(None, None, [], [], [], [], "a frame that cannot be drawn")  # fails on the thread
    with pytest.raises(AttributeError):
        v.close()
