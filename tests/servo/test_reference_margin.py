"""The trajectory tracker's rate on the image margin (:meth:`Tracker.margin_factor`): the
reference slows where the measured margin falls short of the planned one by more than the
allowance, linearly to MIN_MARGIN_RATE at twice it."""

from __future__ import annotations

import numpy as np
import pytest

from vs_mujoco.scene.settings import ControllerConfig
from vs_mujoco.servo.reference import MIN_MARGIN_RATE, Reference, Tracker


def _tracker(allowance: float = 3.0, margins=(20.0, 20.0, 30.0)) -> Tracker:
    """Three rows at t = 0, 1, 2 s with planned margins ``margins`` [px]."""
    n = len(margins)
    ref = Reference(np.zeros((n, 2)), [[] for _ in range(n)], np.linspace(0, 1, n),
                    t=np.arange(float(n)), rates=np.zeros((n, 2)),
                    margins_px=np.array(margins), margin_allowance_px=allowance)
    return Tracker(ref, ControllerConfig())


@pytest.mark.parametrize(("measured", "factor"), [
    (25.0, 1.0),     # above the plan
    (17.0, 1.0),     # short by the allowance: not yet
    (15.5, 1.0 - (1.0 - MIN_MARGIN_RATE) * 0.5),  # halfway to twice the allowance
    (14.0, MIN_MARGIN_RATE),  # short by twice the allowance
    (-5.0, MIN_MARGIN_RATE),  # far short: the floor, the path still ends
    (float("nan"), 1.0),      # not measured
])
def test_margin_factor_is_linear_between_one_and_two_allowances(measured, factor):
    assert _tracker().margin_factor(measured) == pytest.approx(factor)


def test_the_planned_margin_is_interpolated_in_tau_and_the_rate_scales_tau():
    """At tau = 1.5 s the planned margin is 25 px (between 20 and 30): a measured 19 px is 6
    px short, twice the allowance; advance moves tau by the floor's share of dt."""
    tr = _tracker()
    tr.tau = 1.5
    assert tr.margin_factor(19.0) == pytest.approx(MIN_MARGIN_RATE)
    assert tr.margin_factor(22.0) == pytest.approx(1.0)
    tr.advance(0.1, 0.0, 19.0)
    assert tr.tau == pytest.approx(1.5 + MIN_MARGIN_RATE * 0.1)
    assert tr.rate == pytest.approx(MIN_MARGIN_RATE)


def test_no_slowing_without_planned_margins_or_after_the_path():
    tr = _tracker(allowance=float("inf"))
    assert tr.margin_factor(-100.0) == 1.0
    tr = _tracker()
    tr.tau = 2.0  # the path is done: the final convergence is not slowed
    assert tr.margin_factor(-100.0) == 1.0
