"""Environment steps per second of ``vs_mujoco/VisualServo-v0`` at 320 x 240 (the quick
scene): features only and with the camera image, one environment and
``gymnasium.vector.AsyncVectorEnv`` over ``--processes`` processes. Prints a markdown table;
no test asserts a time.

Each configuration is reset once (not timed: the VVS estimate and the strategy's reference),
then stepped ``--steps`` times under the loop's own law (``info["law_twist"]``; an episode
that ends is reset, and that reset is timed with the steps). The time is the wall time of
the steps: render, extraction, the law, the joint command and the physics of each frame.

    python scripts/env_benchmark.py [--steps 200] [--processes 2] [--scene scenes/quick.toml]
"""

from __future__ import annotations

import argparse
import platform
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

from vs_mujoco.envs import VisualServoEnv

ROOT = Path(__file__).resolve().parents[1]


def _single(scene: Path, image: bool, steps: int) -> float:
    """Steps per second of one environment."""
    env = VisualServoEnv(scene, image=image)
    _, info = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, info = env.step(info["law_twist"])
        if term or trunc:
            _, info = env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def _vector(scene: Path, image: bool, steps: int, processes: int) -> float:
    """Environment steps per second (all processes together) of an AsyncVectorEnv."""
    envs = gym.vector.AsyncVectorEnv([partial(VisualServoEnv, scene, image=image)] * processes,
                                     context="spawn")
    try:
        _, infos = envs.reset(seed=list(range(processes)))
        t0 = time.perf_counter()
        for _ in range(steps):
            # the next-step autoreset: a finished sub-environment's next step is its reset
            _, _, _, _, infos = envs.step(np.nan_to_num(infos["law_twist"]))
        return processes * steps / (time.perf_counter() - t0)
    finally:
        envs.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="steps per configuration")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--scene", type=Path, default=ROOT / "scenes" / "quick.toml")
    args = ap.parse_args()
    print(f"{platform.machine()}, {platform.python_version()}; scene {args.scene.name}, "
          f"{args.steps} steps per configuration\n")
    print("| configuration | features only (steps/s) | with images (steps/s) |")
    print("|---|---|---|")
    rows = [("1 environment", lambda image: _single(args.scene, image, args.steps)),
            (f"AsyncVectorEnv, {args.processes} processes",
             lambda image: _vector(args.scene, image, args.steps, args.processes))]
    for name, run in rows:
        print(f"| {name} | {run(False):.1f} | {run(True):.1f} |", flush=True)


if __name__ == "__main__":
    main()
