"""Compatibility module: the planner now lives in the package :mod:`vs_mujoco.planning` (one
module per constraint kind, the shared terms, the problem, certification, optimisation and the
plan). The public names of the former ``planner`` module are re-exported here, so that
``from vs_mujoco.planner import ...`` keeps working; new code imports from
:mod:`vs_mujoco.planning`.
"""

from .planning import (
    GRID,
    INVALID_PX,
    LENGTH_WEIGHT,
    M_SCALE,
    MAX_SEGMENTS,
    OPT_GRID,
    PX_SCALE,
    ConstraintResult,
    Plan,
    Problem,
    build_terms,
    constraint_polynomials,
    evaluate,
    evaluate_path,
    g_star,
    margins,
    plan_path,
    poly_min,
    require_feasible,
)

__all__ = [
    "GRID", "INVALID_PX", "LENGTH_WEIGHT", "MAX_SEGMENTS", "M_SCALE", "OPT_GRID", "PX_SCALE",
    "ConstraintResult", "Plan", "Problem", "build_terms", "constraint_polynomials", "evaluate",
    "evaluate_path", "g_star", "margins", "plan_path", "poly_min", "require_feasible",
]
