"""The scenes as a Gymnasium environment (needs the ``envs`` extra: ``pip install
vs-mujoco[envs]``).

Importing this package registers :class:`~vs_mujoco.envs.visual_servo.VisualServoEnv` as
``vs_mujoco/VisualServo-v0``::

    import gymnasium, vs_mujoco.envs
    env = gymnasium.make("vs_mujoco/VisualServo-v0", family="occlusion", seed=9400)
"""

import gymnasium as _gym

from vs_mujoco.envs.spaces import RewardWeights
from vs_mujoco.envs.visual_servo import VisualServoEnv

__all__ = ["ENV_ID", "RewardWeights", "VisualServoEnv"]

#: the registered id
ENV_ID = "vs_mujoco/VisualServo-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="vs_mujoco.envs.visual_servo:VisualServoEnv")
