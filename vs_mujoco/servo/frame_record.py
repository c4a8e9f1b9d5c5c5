"""The servo loop's record: its per-frame fields (:data:`RECORD_FIELDS`), and the arrays the
loop returns, with the evaluation fields computed after the loop
(:func:`vs_mujoco.servo.evaluation.evaluation_fields`).
"""

from __future__ import annotations

import numpy as np

from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo.evaluation import EVALUATION_FIELDS, evaluation_fields
from vs_mujoco.sim.robot import Kinematics

__all__ = ["RECORD_FIELDS", "record_arrays"]

#: Per-frame record: name -> description (N frames, F features, M targets).
RECORD_FIELDS = {
    "t": "(N,) simulated time since the loop started [s]",
    "q": "(N, 7) joint positions [rad]",
    "qdot_cmd": "(N, 7) commanded joint velocities [rad/s]",
    "T_world_camera": "(N, 4, 4) true camera pose, world frame, OpenCV axes (evaluation only)",
    "features_measured_px": "(N, F) the measured features the command used, px (NaN when a "
                            "target is lost or no image arrived)",
    "features_true_px": "(N, F) analytic features from the true pose and true K, px",
    "features_desired_px": "(N, F) the current segment's desired features, px",
    "ellipses_px": "(N, M, 5) the ellipses extracted from this frame's image [xc, yc, mu20, "
                   "mu11, mu02], px (undistorted under lens distortion; NaN: none)",
    "segment": "(N,) index i of the current desired features s_i* (trajectory: the nearest)",
    "reference_time": "(N,) the trajectory reference's time tau [s] (0 in segments mode)",
    "target_status": "(N, M) extraction status code per target, index into STATUSES",
    "error_px": "(N,) largest |measured - desired| feature error [px]",
    "fov_margin_px": "(N,) smallest distance of a measured ellipse to the border [px]",
    "occlusion_gap_px": "(N,) smallest gap between measured sphere images [px] (NaN: < 2)",
    "twist": "(N, 6) commanded camera twist [v (m/s), omega (rad/s)], camera frame",
    "joint_limit_margin": "(N,) smallest distance to a joint limit [rad]",
    "jacobian_smin": "(N,) smallest singular value of the camera Jacobian at q (after the loop)",
    "command_scale": "(N,) factor the joint command was scaled by to meet the limits (when "
                     "it was blended from the previous command instead: the new one's share)",
    "braking": "(N,) True once the run has ended and the arm brakes to rest",
    "capture_frame": "(N,) the frame whose image the command used (camera.latency_frames "
                     "before; -1: no image had arrived, the previous twist was held)",
    "render_kind": "(N,) what was rendered for the frame's image, index into "
                   "sim.windowed.RENDER_KINDS (0 full frame, 1 the search windows alone, 2 "
                   "the windows, then the full frame for a whole-image search)",
    "rendered_px": "(N,) pixels rendered and read back for the frame's image",
}


def record_arrays(rows: dict[str, list], scene: Scene, layout: FeatureLayout,
                  kin: Kinematics) -> dict[str, np.ndarray]:
    """The record as arrays, in the order of :data:`RECORD_FIELDS`, from the loop's rows (one
    list per logged field, one entry per frame) and the evaluation fields computed from them."""
    record = {k: np.array(v) for k, v in rows.items() if k not in EVALUATION_FIELDS}
    record.update(evaluation_fields(record, scene, layout, kin))
    return {k: record[k] for k in RECORD_FIELDS}
