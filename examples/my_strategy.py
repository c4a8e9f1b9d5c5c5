"""A strategy of your own, plugged into vs-mujoco by its import path.

Run it from the repository root, with this folder on the Python path::

    PYTHONPATH=examples vs-mujoco run scenes/quick.toml --strategy my_strategy:FeatureLine
    PYTHONPATH=examples vs-mujoco compare scenes/quick.toml --strategy ibvs \\
        --strategy my_strategy:FeatureLine

A strategy has a ``name``, a ``stage`` (the record's stage while it prepares; "" for none) and
``prepare(task) -> Prepared``: from the VVS estimate in ``task.estimate`` to the reference the
servo loop tracks (:mod:`vs_mujoco.pipeline.strategies`).

``FeatureLine`` is IBVS along a straight line in feature space: the reference moves from the
features of the initial view to the measured desired ones in ``segments`` equal steps, and the
loop tracks it segment by segment, as it tracks a planned path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.pipeline.strategies import Prepared, StrategyTask
from vs_mujoco.servo.reference import Reference


@dataclass(frozen=True)
class FeatureLine:
    """IBVS along the straight line from the initial to the desired features."""

    name: str = "feature_line"
    stage: str = ""
    segments: int = 8

    def prepare(self, task: StrategyTask) -> Prepared:
        est = task.estimate
        # the two ends: the model projected at F0 and at the estimated desired pose
        ends = Reference.straight(est.estimate.T, est.model, est.layout, est.s_desired)
        w = np.linspace(0.0, 1.0, self.segments + 1)
        s0, s1 = ends.features
        features = s0 + w[:, None] * (s1 - s0)  # (segments + 1, F), normalised
        # planes and depths for the interaction matrices: the start's, then the end's
        projections = [ends.projections[0]] + [ends.projections[1]] * self.segments
        return Prepared(Reference(features, projections, w, est.layout))
