"""The loop's end decisions: divergence is an error that grew, bounded by the image size and
the first frame's error (:func:`vs_mujoco.servo.decision.divergence_bound_px`)."""

from __future__ import annotations

from collections import deque
from types import SimpleNamespace

import numpy as np
import pytest

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.servo.decision import control_frame, divergence_bound_px
from vs_mujoco.servo.records import Status


@pytest.mark.parametrize(("w", "h", "e0", "bound"), [
    (320, 240, 10.0, 400.0),      # the diagonal of a 3-4-5 triangle, 80 px a side
    (800, 600, 635.0, 1270.0),    # a start beyond half the diagonal: twice the start
    (800, 600, 406.0, 1000.0),
])
def test_divergence_bound_is_the_diagonal_or_twice_the_first_error(w, h, e0, bound):
    """Analytic values: the 320 x 240 and 800 x 600 diagonals are 400 and 1000 px."""
    assert divergence_bound_px(w, h, e0) == pytest.approx(bound)


@pytest.mark.parametrize("args", [(0, 240, 1.0), (320, 240, float("nan")), (320, 240, -1.0)])
def test_divergence_bound_refuses_bad_input(args):
    with pytest.raises(ValueError, match="divergence bound"):
        divergence_bound_px(*args)


class _Tracker:
    """A tracker that passes nothing and never reaches its final row."""
    final = False

    def pass_segments(self, s, err, layout, intr, window):
        return err


def _frame(ctx, st, emax: float) -> Status | None:
    """One decision on an error whose largest entry is ``emax`` px; the time limit ends every
    frame that does not diverge, so the status says which check ended it."""
    st.err = np.array([emax, -0.5 * emax])
    cmd, _ = control_frame(ctx, st, SimpleNamespace(now=1e9, dt_next=0.1, s=None), [], [])
    st.frame += 1
    return cmd.status


def test_a_large_first_error_does_not_diverge_but_its_growth_does():
    """At 800 x 600 a first error of 635 px (beyond the old absolute 400 px) goes on; the run
    diverges only once the error grows past twice that (1270 px), not at 1100 px."""
    intr = Intrinsics(600.0, 600.0, 399.5, 299.5, 800, 600)
    ctx = SimpleNamespace(layout=None, intr_est=intr,
                          cfg=SimpleNamespace(threshold_px=1.0, time_limit=1.0))
    st = SimpleNamespace(err=None, tracker=_Tracker(), window=deque(maxlen=5), frame=0,
                         err0_px=None)
    assert _frame(ctx, st, 635.0) is Status.TIMEOUT
    assert st.err0_px == 635.0
    assert _frame(ctx, st, 1100.0) is Status.TIMEOUT
    assert _frame(ctx, st, 1300.0) is Status.DIVERGED


def test_a_small_first_error_diverges_past_the_diagonal():
    """At 320 x 240 with a 30 px start the bound is the 400 px diagonal."""
    intr = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)
    ctx = SimpleNamespace(layout=None, intr_est=intr,
                          cfg=SimpleNamespace(threshold_px=1.0, time_limit=1.0))
    st = SimpleNamespace(err=None, tracker=_Tracker(), window=deque(maxlen=5), frame=0,
                         err0_px=None)
    assert _frame(ctx, st, 30.0) is Status.TIMEOUT
    assert _frame(ctx, st, 399.0) is Status.TIMEOUT
    assert _frame(ctx, st, 401.0) is Status.DIVERGED
