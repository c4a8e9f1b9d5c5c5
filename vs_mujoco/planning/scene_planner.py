"""A scene's planning task: the planning problem from the scene and the estimate
(:func:`planning_problem`), and the plan the arm can follow (:func:`plan_scene`: the optimised
path, the straight one, or a re-planned one).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Obstacle, Target
from vs_mujoco.planning.arm import arm_end_candidates, arm_follows, arm_reach
from vs_mujoco.planning.optimize import evaluate_path, plan_path
from vs_mujoco.planning.plan import Plan
from vs_mujoco.planning.problem import Problem
from vs_mujoco.planning.reach import Reach
from vs_mujoco.scene.settings import Scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import Views

__all__ = ["IK_REPLANS", "plan_scene", "planning_problem"]


def planning_problem(scene: Scene, model: tuple[Target, ...], views: Views,
                     reach: Reach | None = None) -> Problem:
    """The planner's input: the model in F0, the scene's obstacles moved into F0 (from the
    initial camera pose, as the model is), the estimated intrinsics, the planner settings,
    and the arm's reach (:func:`~vs_mujoco.planning.arm.arm_reach`) if given."""
    T = invert_transform(views.T_world_initial)
    obstacles = tuple(Obstacle(T[:3, :3] @ o.center + T[:3, 3], o.safe_distance, o.radius)
                      for o in scene.obstacles)
    return Problem(tuple(model), obstacles, scene.camera.intrinsics_estimate, scene.planner,
                   scene.features, reach)


#: feasible paths re-planned from random starts when the arm cannot follow the first one
IK_REPLANS = 4


def plan_scene(scene: Scene, model: tuple[Target, ...], views: Views, T_estimate: np.ndarray,
               kin: Kinematics | None = None,
               rng: np.random.Generator | None = None) -> tuple[Plan, Plan]:
    """The straight (b = d = 0) evaluation and the planned path from F0 to ``T_estimate``.

    The IK check (``planner.check_ik``, :func:`~vs_mujoco.planning.arm.arm_follows`): when
    the arm cannot follow the plan, the straight path is taken if it keeps every image
    constraint and the arm can follow it; else up to ``IK_REPLANS`` other feasible paths are
    planned from random starts and the first the arm can follow is taken (noted); else the
    plan is marked infeasible, with a note saying where.
    """
    reach = arm_reach(kin, views, T_estimate) if scene.planner.check_ik and kin is not None \
        else None
    prob = planning_problem(scene, model, views, reach)
    straight = evaluate_path(PolynomialPath(T_estimate, scene.planner.sigma,
                                            1 if scene.planner.straight_line else
                                            scene.planner.tau), prob)
    plan = plan_path(T_estimate, prob, rng)
    if scene.planner.check_ik and kin is not None and plan.feasible:
        found: dict[bytes, list[tuple[str, np.ndarray]]] = {}

        def ends(T_end: np.ndarray) -> list[tuple[str, np.ndarray]]:
            """arm_end_candidates, once per end pose: every path here ends at T_estimate"""
            key = T_end.tobytes()
            if key not in found:
                found[key] = arm_end_candidates(kin, views, T_end)
            return found[key]

        def follows(p: Plan) -> tuple[bool, str, Plan]:
            """(ok, why not, p with its other end configuration where it needs one)"""
            ok, why, end = arm_follows(p, kin, views, scene.controller,
                                       scene.planner.check_execution, ends)
            if end is not None and end.continuation:
                p = replace(p, arm_continuation=True)
            elif end is not None:
                p = replace(p, arm_end=end.q_end, notes=(
                    *p.notes, f"the arm's joints are led to another configuration at the "
                    f"path's end ({end.name}), on which it executes the path; on the chain "
                    f"towards the desired view's, {why}"))
            return ok, why, p

        ok, why, plan = follows(plan)
        tried = 0
        if not ok and straight.feasible:
            s_ok, _, s_plan = follows(straight)
            if s_ok:  # the unplanned path keeps the image constraints too, the arm follows it
                plan, ok = replace(s_plan, notes=(
                    *s_plan.notes, f"the straight path (b = d = 0) is taken: it keeps every "
                    f"image constraint and the arm can follow it, the optimised path not "
                    f"({why})")), True
        while not ok and tried < IK_REPLANS:  # another feasible path, from a random start
            tried += 1
            other = plan_path(T_estimate, prob, np.random.default_rng([tried, 0x1C]),
                              random_first=True)
            if not other.feasible:
                continue
            o_ok, _, other = follows(other)
            if o_ok:
                plan, ok = replace(other, notes=(*other.notes, f"re-planned {tried} time(s): "
                                                 f"the arm could not follow the first path "
                                                 f"({why})")), True
        if not ok:
            plan = replace(plan, feasible=False,
                           notes=(*plan.notes, f"unreachable by the arm: {why}"
                                  + (f" (and {tried} re-planned paths)" if tried else "")))
    return straight, plan
