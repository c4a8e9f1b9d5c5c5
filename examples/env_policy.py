"""A policy in the Gymnasium environment on a hard scene family; prints the success rate.

    python examples/env_policy.py --family rotation --kind circles --seed 9400 --episodes 5

The policy is proportional: ``gain`` times the twist of the loop's own IBVS law
(``info["law_twist"]``), so 1.0 is classical IBVS and smaller gains approach more slowly.
``--policy random`` samples the action space instead. Success is the episode's status.
"""

import argparse

import gymnasium as gym
import numpy as np

import vs_mujoco.envs  # noqa: F401 -- registers vs_mujoco/VisualServo-v0

ap = argparse.ArgumentParser(description="a policy on a hard scene family")
ap.add_argument("--family", default="rotation")
ap.add_argument("--kind", default="circles")
ap.add_argument("--seed", type=int, default=9400, help="the first scene seed")
ap.add_argument("--episodes", type=int, default=5)
ap.add_argument("--policy", choices=("proportional", "random"), default="proportional")
ap.add_argument("--gain", type=float, default=0.7)
args = ap.parse_args()

env = gym.make("vs_mujoco/VisualServo-v0", family=args.family, kind=args.kind,
               seed=args.seed, image=False)
successes = 0
for episode in range(args.episodes):
    obs, info = env.reset(seed=args.seed + episode)
    done = False
    while not done:
        if args.policy == "random":
            action = env.action_space.sample()
        else:
            action = args.gain * np.asarray(info["law_twist"])
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    successes += info["status"] == "converged"
    print(f"seed {args.seed + episode}: {info['status']} after {info['frame']} frames")
env.close()
print(f"success rate: {successes}/{args.episodes} ({100 * successes / args.episodes:.0f} %)")
