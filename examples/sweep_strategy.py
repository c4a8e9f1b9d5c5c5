"""A strategy of your own in ``vs-mujoco sweep``: PBVS with a time limit on its motion.

Run it from the repository root, with this folder on the Python path::

    PYTHONPATH=examples vs-mujoco sweep --family rotation --kind circles --n 10 \\
        --seed 9400 --strategy pbvs --strategy sweep_strategy:BriskPbvs

The sweep runs every named strategy on each generated scene and tabulates them side by side
(``summary.md``, ``sweep.csv``); a user's strategy is named by its import path. ``BriskPbvs``
is the built-in PBVS law at ``factor`` times the scene's controller gain: a faster pose decay,
the same straight camera path.
"""

from __future__ import annotations

from dataclasses import dataclass

from vs_mujoco.exceptions import ProjectionError
from vs_mujoco.pipeline.strategies import Prepared, StrategyTask
from vs_mujoco.servo.pbvs import pbvs_reference
from vs_mujoco.servo.records import Status


@dataclass(frozen=True)
class BriskPbvs:
    """PBVS at ``factor`` times the controller's gain."""

    name: str = "brisk_pbvs"
    stage: str = ""
    factor: float = 2.0

    def prepare(self, task: StrategyTask) -> Prepared:
        est, cfg = task.estimate, task.scene.controller
        try:
            ref = pbvs_reference(est.estimate.T, est.model, est.layout, est.s_desired,
                                 self.factor * cfg.gain, cfg.max_camera_speed,
                                 cfg.max_camera_rotation_speed)
        except ProjectionError as e:  # a target behind the camera on the way
            return Prepared(None, status=Status.TARGET_LOST, message=str(e))
        return Prepared(ref)
