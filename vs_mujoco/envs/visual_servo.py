"""``VisualServoEnv``: a scene's servo task as a Gymnasium environment.

An episode is one run of the pipeline (:func:`vs_mujoco.pipeline.run.run_pipeline`'s stages):
the VVS estimate, the strategy's reference, then the servo loop one camera frame per
:meth:`VisualServoEnv.step` (:class:`~vs_mujoco.servo.stepper.ServoStepper`). The action
replaces the loop's law: a camera twist [v (m/s), omega (rad/s)] in the camera frame (OpenCV
axes) through the project's joint command, or joint velocities [rad/s]. The loop's own checks
end the episode with its statuses (result.json's): ``terminated`` on ``converged``,
``target_lost``, ``diverged`` (a non-finite or diverging error, a non-finite command: the
joint faults) or ``error``; ``truncated`` on ``timeout`` (the scene's
``controller.time_limit``). The spaces and the reward: :mod:`vs_mujoco.envs.spaces`.

Seeding: with a scene file, ``reset(seed=s)`` sets the run's noise seed (the estimate's; the
loop's is s + 1), by default the scene's ``camera.seed``, as ``vs-mujoco run``; with a family,
``reset(seed=s)`` makes the family's scene of seed s (by default the next one after the last
episode's, starting at the constructor's ``seed``) and runs it with that scene's own noise
seed, as ``vs-mujoco sweep``. The same seed gives the same episode, bit for bit.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from vs_mujoco.envs.rendering import FrameComposer
from vs_mujoco.envs.spaces import (
    RewardWeights,
    observation,
    observation_space,
    per_target_features,
    reward,
    step_info,
)
from vs_mujoco.exceptions import EstimationError, InvalidArgumentError, TargetNotVisibleError
from vs_mujoco.pipeline.estimate import estimate_scene
from vs_mujoco.pipeline.run import believed_kinematics, loop_summary
from vs_mujoco.pipeline.strategies import Strategy, StrategyTask, get_strategy
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.scene.settings import Scene, layout_for
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.stepper import ServoStepper
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import Views, resolve_views

__all__ = ["ACTIONS", "MAX_TARGETS", "VisualServoEnv"]

#: the action kinds: a camera twist (6,) or joint velocities (n,), one per arm joint
ACTIONS = ("twist", "joint_velocities")
#: the target slots of a family's observation: its scenes have at most 3 targets
MAX_TARGETS = 3


class VisualServoEnv(gym.Env):
    """A scene's servo task, one camera frame per step.

    Args:
        scene: a scene file (or a loaded :class:`~vs_mujoco.scene.settings.Scene`); or None
            with ``family``.
        family, kind, seed: a scene family of :mod:`vs_mujoco.studies.families` (``easy``,
            ``fov``, ``occlusion``, ``rotation``), its target kind and the first scene seed
            (the scene files are written into ``scene_dir``, by default a temporary folder
            removed by :meth:`close`).
        strategy: what the loop tracks and the law's twist aims at (``ibvs``, ``planned``,
            ``straight``, ``pbvs`` or a user's, :mod:`vs_mujoco.pipeline.strategies`).
        action: ``twist`` or ``joint_velocities``.
        image: put the camera image into the observation (False: features only, faster).
        reference: put the reference's current features into the observation.
        reward_weights: the reward's weights.
        render_mode: None or ``rgb_array``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, scene: str | Path | Scene | None = None, *, family: str | None = None,
                 kind: str = "spheres", seed: int = 0, strategy: str | Strategy = "ibvs",
                 action: str = "twist", image: bool = True, reference: bool = False,
                 reward_weights: RewardWeights | None = None, render_mode: str | None = None,
                 scene_dir: str | Path | None = None):
        if (scene is None) == (family is None):
            raise InvalidArgumentError("VisualServoEnv needs a scene or a family, not both "
                                       "or neither")
        if action not in ACTIONS:
            raise InvalidArgumentError(f"action must be one of {', '.join(ACTIONS)}, got "
                                       f"{action!r}")
        if render_mode not in (None, "rgb_array"):
            raise InvalidArgumentError(f"render_mode must be None or 'rgb_array', got "
                                       f"{render_mode!r}")
        self.family, self.kind, self.action_kind = family, kind, action
        self.strategy = get_strategy(strategy)
        self.with_image, self.with_reference, self.render_mode = image, reference, render_mode
        self.weights = reward_weights or RewardWeights()
        self._tmp: tempfile.TemporaryDirectory | None = None
        if family is not None:
            from vs_mujoco.studies.families import check_family

            check_family(family, kind)
            if scene_dir is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="vs_mujoco_env_")
            self._scene_dir = Path(scene_dir or self._tmp.name)  # type: ignore[union-attr]
        self._next_seed, self._scene_seed = seed, seed
        self.scene = scene if isinstance(scene, Scene) else (
            load_scene(scene) if scene is not None else self._family_scene(seed))
        self._sim: Simulation | None = None
        self._composer: FrameComposer | None = None
        self._sim_scene: Scene | None = None
        self.stepper: ServoStepper | None = None
        self._set_spaces(self.scene)

    def _family_scene(self, seed: int) -> Scene:
        from vs_mujoco.studies.families import family_scene

        assert self.family is not None
        return load_scene(family_scene(self.family, self.kind, seed, self._scene_dir))

    def _set_spaces(self, scene: Scene) -> None:
        intr, cfg = scene.camera.intrinsics, scene.controller
        self._per_target = per_target_features(layout_for(scene.targets, scene.features))
        self._slots = len(scene.targets) if self.family is None else MAX_TARGETS
        self.observation_space = observation_space(
            intr.height, intr.width, self._per_target, self._slots,
            image=self.with_image, reference=self.with_reference,
            n_joints=len(scene.robot.arm_joints))
        kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
        if self.action_kind == "twist" and scene.robot.camera_limits is None:
            # no published Cartesian limits: along each camera axis, the largest twist
            # component the joints' velocity limits give at the initial configuration
            hi = np.abs(kin.camera_jacobian(scene.initial_q)) @ kin.v_max
        elif self.action_kind == "twist":
            hi = np.array([cfg.max_camera_speed] * 3 + [cfg.max_camera_rotation_speed] * 3)
        else:
            hi = kin.v_max.astype(float)
        self.action_space = gym.spaces.Box(-hi, hi, dtype=np.float64)

    # -- episodes --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode (see the module docstring for ``seed``); (observation, info)."""
        super().reset(seed=seed)
        if self.family is not None:
            scene_seed = self._next_seed if seed is None else int(seed)
            if scene_seed != self._scene_seed:
                self.scene, self._scene_seed = self._family_scene(scene_seed), scene_seed
            self._next_seed = scene_seed + 1
            noise_seed = self.scene.camera.seed
        else:
            noise_seed = self.scene.camera.seed if seed is None else int(seed)
        if len(self.scene.targets) > self._slots or per_target_features(
                layout_for(self.scene.targets, self.scene.features)) > self._per_target:
            raise InvalidArgumentError(
                f"scene {self.scene.path} has more targets or features per target than the "
                "environment's spaces: make one environment per kind of scene")
        self._start(noise_seed)
        return self._observe(), self._info()

    def _simulation(self) -> Simulation:
        """The simulation of the episode's scene (made once per scene)."""
        if self._sim is None or self._sim_scene is not self.scene:
            if self._sim is not None:
                self._sim.close()
            self._sim, self._sim_scene = Simulation(self.scene), self.scene
        return self._sim

    def _start(self, seed: int) -> None:
        """The run's stages before the loop (:func:`~vs_mujoco.pipeline.run.run_pipeline`'s),
        then the loop's frame 0; a stage that ends the run leaves no stepper and the status."""
        self._close_composer()
        scene, sim = self.scene, self._simulation()
        kin_true = Kinematics(scene.camera.T_hand_camera, scene.robot)
        self.views: Views = resolve_views(scene, kin_true)
        kin, views_ctrl = believed_kinematics(scene, kin_true, self.views)
        self.stepper, self.status, self.message = None, None, ""
        self.result: dict | None = None
        try:
            rep = estimate_scene(scene, sim, self.views, seed=seed, arm=(kin, views_ctrl))
        except (EstimationError, TargetNotVisibleError) as e:
            self.status, self.message = Status.ESTIMATION_FAILED, str(e)
            return
        prep = self.strategy.prepare(StrategyTask(scene, kin, views_ctrl, self.views, rep))
        if prep.reference is None:
            self.status, self.message = prep.status, prep.message
            return
        sim.reset(self.views.q_initial)
        self.stepper = ServoStepper(sim, scene, kin, prep.reference,
                                    prep.reference.layout or rep.layout,
                                    np.random.default_rng(seed + 1))

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Send ``action`` for one camera frame; (observation, reward, terminated,
        truncated, info)."""
        if self.stepper is None:  # the run ended before the loop (see info["status"])
            return self._observe(), 0.0, True, False, self._info()
        if self.stepper.result is not None:
            raise InvalidArgumentError("the episode has ended: call reset()")
        a = np.asarray(action, dtype=float)
        alive = (self.stepper.step(twist=a) if self.action_kind == "twist" else
                 self.stepper.step(joint_velocities=a))
        status = self.stepper.state.status
        converged = status == Status.CONVERGED
        if not alive:
            assert self.stepper.result is not None
            self.result = loop_summary(self.scene, self.views, self.stepper.result)
        r = reward(self.stepper, self.weights, converged)
        return (self._observe(), r, not alive and status != Status.TIMEOUT,
                not alive and status == Status.TIMEOUT, self._info())

    def _observe(self) -> dict[str, np.ndarray]:
        if self.stepper is not None:
            n = len(self.scene.robot.arm_joints)
            return observation(self.stepper, self._sim.qdot if self._sim else np.zeros(n),
                               per_target=self._per_target, n_targets=self._slots,
                               image=self.with_image, reference=self.with_reference)
        space = self.observation_space
        assert isinstance(space, gym.spaces.Dict)
        obs: dict[str, np.ndarray] = {k: np.zeros(s.shape or (), dtype=s.dtype or float)
                                      for k, s in space.spaces.items()}
        if self.with_image and self._sim is not None:
            obs["image"] = self._sim.render_camera()
        return obs

    def _info(self) -> dict:
        """The step's info (:func:`~vs_mujoco.envs.spaces.step_info`), with the loop's
        result.json fields (``frames``, ``final_error_px``, ``min_margins``,
        ``final_pose_error``, ...) under ``result`` once the episode has ended."""
        if self.stepper is None:
            return {"status": None if self.status is None else str(self.status),
                    "message": self.message, "frame": 0}
        info = step_info(self.stepper, self.views.T_world_desired)
        if self.result is not None:
            info["result"] = self.result
        return info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the run video's composed frame of the current camera frame
        (:mod:`vs_mujoco.envs.rendering`); None otherwise or before the loop."""
        if self.render_mode != "rgb_array" or self.stepper is None:
            return None
        if self._composer is None:
            if self._tmp is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="vs_mujoco_env_")
            self._composer = FrameComposer(self.stepper, Path(self._tmp.name))
        return self._composer.compose(self.stepper)

    def _close_composer(self) -> None:
        if self._composer is not None:
            self._composer.close()
            self._composer = None

    def close(self) -> None:
        self._close_composer()
        if self._sim is not None:
            self._sim.close()
            self._sim = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
