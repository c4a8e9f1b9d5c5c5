"""The environment's spaces, observation, reward and per-step info
(:class:`vs_mujoco.envs.visual_servo.VisualServoEnv`).

Observation (a ``Dict``; pixel coordinates of the *estimated* intrinsics, the pixels the
controller aims at). Its arrays have room for ``slots`` targets of ``per_target`` features
each (a family's scenes have 2 or 3 rings: 3 slots); the slots past the scene's targets are 0
and ``present`` says which hold one:

- ``image``: the camera image (H, W, 3) uint8 (left out with ``image=False``);
- ``features_px``: (F,) the measured features the controller has at this frame (after the
  sensor's latency), 0 where none (NaN-free);
- ``present``: (T,) 1 for each slot that holds a target;
- ``measured``: (T,) 1 for each target whose features are in ``features_px``;
- ``desired_px``: (F,) the desired features (the measured desired view);
- ``target_status``: (T,) each target's extraction status this frame, an index into
  :data:`~vs_mujoco.perception.extraction.STATUSES` (0: ``ok``);
- ``q``, ``qdot``: (n,) the n arm joints' positions [rad] and velocities [rad/s];
- ``reference_px``: (F,) the features the strategy's reference tracks now (only with
  ``reference=True``).

Reward per step (the weights in :class:`RewardWeights`)::

    r = -w.error * min(e / D, 1) - w.lost * n_lost / T + w.converged * [converged]

with e the largest measured feature error [px] to the desired features (1 x D when no
measurement arrived), D the image diagonal [px], n_lost the targets not cleanly extracted
this frame, and the bonus once, on the step that ends with ``converged``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import pose_error
from vs_mujoco.geometry.targets import ellipse_margin_px
from vs_mujoco.perception.extraction import STATUSES
from vs_mujoco.servo.stepper import ServoStepper

__all__ = ["RewardWeights", "feature_error_px", "fov_margin_px", "observation", "observation_space",
           "per_target_features", "reward", "step_info"]


@dataclass(frozen=True)
class RewardWeights:
    """The reward's weights: ``error`` on the normalised feature error, ``lost`` on the
    fraction of targets lost or occluded, ``converged`` the bonus on convergence."""

    error: float = 1.0
    lost: float = 1.0
    converged: float = 10.0


def _box(n: int) -> gym.spaces.Box:
    return gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)


def observation_space(height: int, width: int, per_target: int, n_targets: int, *,
                      image: bool, reference: bool, n_joints: int) -> gym.spaces.Dict:
    """The observation space for an image of ``height`` x ``width`` px, ``n_targets``
    target slots of ``per_target`` features and an arm of ``n_joints`` joints."""
    n_features = per_target * n_targets
    parts: dict[str, gym.spaces.Space] = {
        "features_px": _box(n_features), "measured": gym.spaces.MultiBinary(n_targets),
        "present": gym.spaces.MultiBinary(n_targets),
        "desired_px": _box(n_features),
        "target_status": gym.spaces.MultiDiscrete([len(STATUSES)] * n_targets),
        "q": _box(n_joints), "qdot": _box(n_joints)}
    if image:
        parts["image"] = gym.spaces.Box(0, 255, (height, width, 3), np.uint8)
    if reference:
        parts["reference_px"] = _box(n_features)
    return gym.spaces.Dict(parts)


def per_target_features(layout: FeatureLayout) -> int:
    """The most features one target of ``layout`` has."""
    return int(np.max(np.bincount(layout.target_index))) if layout.size else 0


def _slotted(values: np.ndarray, layout: FeatureLayout, per_target: int,
             n_targets: int) -> np.ndarray:
    """(n_targets * per_target,) ``values`` (F,) per target in its slot, 0 elsewhere."""
    out = np.zeros(n_targets * per_target)
    for i in range(int(np.max(layout.target_index)) + 1 if layout.size else 0):
        v = values[layout.target_index == i]
        out[i * per_target:i * per_target + len(v)] = v
    return out


def observation(stepper: ServoStepper, qdot: np.ndarray, *, per_target: int, n_targets: int,
                image: bool, reference: bool) -> dict[str, np.ndarray]:
    """The observation of the stepper's current frame (``qdot`` (n,): the joint velocities
    then) in ``n_targets`` slots of ``per_target`` features."""
    ctx, fr = stepper.ctx, stepper.frame
    layout, intr = ctx.layout, ctx.intr_est

    def slots(v: np.ndarray) -> np.ndarray:
        return _slotted(v, layout, per_target, n_targets)

    def per_slot(v: list[int]) -> np.ndarray:
        return np.array(v + [0] * (n_targets - len(v)), dtype=np.int64)

    s_px = layout.to_pixels(fr.s, intr)
    finite = np.isfinite(s_px)
    obs = {"features_px": slots(np.where(finite, s_px, 0.0)),
           "measured": per_slot([int(np.all(finite[layout.target_index == i]))
                                 for i in range(len(fr.dets))]).astype(np.int8),
           "present": per_slot([1] * len(fr.dets)).astype(np.int8),
           "desired_px": slots(layout.to_pixels(stepper.state.tracker.ref.features[-1], intr)),
           "target_status": per_slot([STATUSES.index(d.status) for d in fr.dets]),
           "q": np.array(fr.q, dtype=np.float64), "qdot": np.array(qdot, dtype=np.float64)}
    if image:
        obs["image"] = np.ascontiguousarray(fr.img, dtype=np.uint8)
    if reference:
        obs["reference_px"] = slots(layout.to_pixels(fr.s_star, intr))
    return obs


def feature_error_px(stepper: ServoStepper) -> float:
    """The largest error [px] of the current frame's measured features to the desired ones
    (NaN: none measured)."""
    ctx, fr = stepper.ctx, stepper.frame
    if not np.all(np.isfinite(fr.s)):
        return float("nan")
    final = stepper.state.tracker.ref.features[-1]
    return float(np.max(np.abs(ctx.layout.pixel_error(fr.s, final, ctx.intr_est))))


def reward(stepper: ServoStepper, weights: RewardWeights, converged: bool) -> float:
    """The step's reward (see the module docstring) at the stepper's current frame."""
    cam = stepper.ctx.scene.camera.intrinsics
    diagonal = float(np.hypot(cam.width, cam.height))
    e = feature_error_px(stepper)
    e_norm = 1.0 if not np.isfinite(e) else min(e / diagonal, 1.0)
    dets = stepper.frame.dets
    lost = sum(not d.ok for d in dets) / max(len(dets), 1)
    return float(-weights.error * e_norm - weights.lost * lost
                 + (weights.converged if converged else 0.0))


def fov_margin_px(stepper: ServoStepper) -> float:
    """The smallest margin [px] of the current frame's measured ellipses to the image border
    (< 0: cut; NaN: a target without an ellipse), as the video's strip shows it."""
    intr = stepper.ctx.scene.camera.intrinsics
    m = [ellipse_margin_px(d.ellipse_px, intr) if d.ellipse_px is not None else np.nan
         for d in stepper.frame.dets]
    return float(np.min(m)) if m else float("nan")


def step_info(stepper: ServoStepper, T_world_desired: np.ndarray) -> dict:
    """The step's info (result.json's names): ``status`` (None while the run goes on) and
    ``message``, ``frame``, ``t`` [s], ``error_px`` (the largest error to the tracked
    features, NaN: none), ``final_error_px`` (to the desired ones), ``fov_margin_px``
    (:func:`fov_margin_px`), ``joint_limit_margin`` [rad], ``pose_error`` (the true camera
    pose to the true desired one: ``translation_m``, ``rotation_rad``; evaluation only, never
    in the observation) and ``law_twist`` (6,): the loop's own law's command at this frame."""
    ctx, st, fr = stepper.ctx, stepper.state, stepper.frame
    dt, dr = pose_error(ctx.sim.camera_pose(), T_world_desired)
    err = st.err
    return {"status": None if st.status is None else str(st.status), "message": st.message,
            "frame": st.frame, "t": fr.now,
            "error_px": float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else float("nan"),
            "final_error_px": feature_error_px(stepper),
            "fov_margin_px": fov_margin_px(stepper),
            "joint_limit_margin": float(ctx.kin.limit_margin(fr.q)),
            "pose_error": {"translation_m": dt, "rotation_rad": dr},
            "law_twist": stepper.law_twist}
