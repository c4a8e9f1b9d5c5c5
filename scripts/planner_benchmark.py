"""Planning time and results on both paper scenes. Prints numbers; writes nothing.

Plans from the true displacement (the planner alone), N repeats each, wall time per plan on
this machine, with the straight path's and the plan's g*, binding constraints and length.

    python scripts/planner_benchmark.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.targets import targets_in_frame
from vs_mujoco.planning.optimize import evaluate_path, plan_path
from vs_mujoco.planning.scene_planner import planning_problem
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.views import resolve_views

ROOT = Path(__file__).resolve().parent.parent
PAPER = {"two_circles": "path_length 36.6011 cm, 183 segments of 0.2 cm (straight line)",
         "three_spheres": "path_length 36.1924 cm, 25 segments of 1.4477 cm"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    for name in ("two_circles", "three_spheres"):
        scene = load_scene(ROOT / "scenes" / f"{name}.toml")
        views = resolve_views(scene)
        model = targets_in_frame(scene.targets, views.T_world_initial)
        prob = planning_problem(scene, model, views)
        T = views.T_initial_desired
        tau = 1 if scene.planner.straight_line else scene.planner.tau
        straight = evaluate_path(PolynomialPath(T, scene.planner.sigma, tau), prob)
        times = []
        for i in range(a.repeats):
            t0 = time.perf_counter()
            plan = plan_path(T, prob, np.random.default_rng(i))
            times.append(time.perf_counter() - t0)
        print(f"{name}: straight g* = {straight.g_star:.4f}, binding "
              f"{[c.name for c in straight.binding if c.poly_min is None]}")
        print(f"  planned g* = {plan.g_star:.4f}, feasible {plan.feasible}, "
              f"{plan.evaluations} evaluations, length {100 * plan.length_m:.2f} cm "
              f"({plan.length_m:.4f} m), num_seg {plan.num_seg}   [paper: {PAPER[name]}]")
        print(f"  planning time over {a.repeats} runs: median {np.median(times):.3f} s, "
              f"max {np.max(times):.3f} s")


if __name__ == "__main__":
    main()
