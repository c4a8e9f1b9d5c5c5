"""The environment vectorised over processes: gymnasium.vector.AsyncVectorEnv with 2."""

import gymnasium as gym
import numpy as np
from conftest import SCENES

from vs_mujoco.envs import VisualServoEnv

QUICK = SCENES / "quick.toml"


def _make() -> VisualServoEnv:
    return VisualServoEnv(QUICK, image=False)


def test_async_vector_env_runs_each_env_as_alone():
    """Two processes, two noise seeds: each sub-environment's observations are those of the
    environment run alone with its seed, bit for bit, under the law's own twists."""
    envs = gym.vector.AsyncVectorEnv([_make, _make], context="spawn")
    try:
        obs, infos = envs.reset(seed=[5, 6])
        batch = [obs]
        for _ in range(4):
            obs, rewards, term, trunc, infos = envs.step(infos["law_twist"])
            batch.append(obs)
            assert rewards.shape == (2,) and not np.any(term | trunc)
    finally:
        envs.close()
    for i, seed in enumerate((5, 6)):
        env = _make()
        o, info = env.reset(seed=seed)
        alone = [o]
        for _ in range(4):
            o, _, _, _, info = env.step(info["law_twist"])
            alone.append(o)
        env.close()
        for k in ("features_px", "q", "qdot"):
            np.testing.assert_array_equal(np.array([b[k][i] for b in batch]),
                                          np.array([a[k] for a in alone]), err_msg=k)
    assert not np.array_equal(batch[2]["features_px"][0], batch[2]["features_px"][1])
