"""The planner's arm-awareness: the arm's reach as a planning constraint
(:func:`arm_reach`), whether the arm can follow a planned camera path and execute it
(:func:`check_reachable`, :func:`arm_follows`), and the other joint configurations tried at
the path's end when it cannot (:func:`arm_end_candidates`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import UnreachablePoseError
from vs_mujoco.geometry.frames import invert_transform, matrix_to_rotvec
from vs_mujoco.planning.execution_check import dry_run
from vs_mujoco.planning.plan import Plan
from vs_mujoco.planning.reach import Reach
from vs_mujoco.planning.trajectory import time_law
from vs_mujoco.scene.settings import ControllerConfig
from vs_mujoco.servo.control import SINGULAR_REGION
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import Views

__all__ = ["ARM_END_RANDOM", "CONTINUATION", "END_EXCUSE_M", "END_EXCUSE_RAD",
           "REACH_MARGIN_M", "ArmChain", "EndCandidates", "arm_end_candidates", "arm_follows",
           "arm_reach", "check_reachable"]

#: the planner keeps the wrist point this far [m] inside the arm's reach (the numerical
#: maximum, Kinematics.wrist_reach_m), or as far as the path's ends are where they are closer
REACH_MARGIN_M = 0.02

#: the end configurations to try for an end pose (4, 4, world): (name, q (n,) [rad]) each, as
#: :func:`arm_end_candidates` gives them
EndCandidates = Callable[[np.ndarray], list[tuple[str, np.ndarray]]]


def arm_reach(kin: Kinematics, views: Views, T_estimate: np.ndarray) -> Reach:
    """The arm's reach in F0 for the planner: the shoulder and the wrist point
    (:meth:`Kinematics.wrist_in_camera`), radius ``wrist_reach_m - REACH_MARGIN_M``, widened to
    5 mm beyond the path's ends where they lie farther (the ends are given: the arm took the
    initial view, and the estimated end is the VVS's, see END_EXCUSE_M)."""
    T = invert_transform(views.T_world_initial)
    r = Reach(T[:3, :3] @ kin.shoulder() + T[:3, 3], kin.wrist_in_camera(),
              kin.wrist_reach_m() - REACH_MARGIN_M)
    ends = max(r.distance(np.eye(4)), r.distance(T_estimate))
    return Reach(r.shoulder, r.wrist_in_camera, max(r.radius, ends + 0.005))


#: path points this close to the planned end (position [m] and rotation [rad]) are not
#: required reachable: the planned end is the VVS estimate, several cm from the desired view
#: on random scenes, and beyond the arm's reach there the final convergence on the measured
#: view takes over; the desired view itself was taken by the arm. Without the excuse the
#: check refuses paths the arm does follow to convergence, at points a few cm and degrees from
#: a planned end several cm off the desired view.
END_EXCUSE_M = 0.1
END_EXCUSE_RAD = 0.2


def check_reachable(plan: Plan, kin: Kinematics, views: Views, max_checks: int = 40,
                    limit_margin: float = 0.02) -> tuple[bool, str]:
    """Whether the arm can execute the planned camera poses: IK at up to ``max_checks`` evenly
    spaced segment ends before the last, ``limit_margin`` inside the joint limits (the
    controller's margin), away from singular configurations: the first solution, over the
    seeds of :meth:`Kinematics.branch_seeds` (the interpolation between the two views'
    configurations, the previous solution, ...), that is not within ``SINGULAR_REGION / 2``
    of a singularity (smallest singular value of the camera Jacobian). The desired view itself
    must lie outside the controller's damped region (``SINGULAR_REGION``): there the arm
    cannot follow the commanded twist, and the run would time out."""
    s_end = kin.jacobian_smin(views.q_desired)
    if s_end < SINGULAR_REGION:
        return False, (f"the desired view needs the arm near a singular configuration "
                       f"(smallest singular value of the camera Jacobian {s_end:.3f} < "
                       f"{SINGULAR_REGION}): it cannot follow a twist precisely there")
    # the last end, and the ends within END_EXCUSE_M / END_EXCUSE_RAD of it, are left out: the
    # desired view was taken by the arm, so it is reachable, and the planned end is only the
    # *estimate* of it (which can sit just past a joint limit)
    idx = np.unique(np.linspace(0, plan.num_seg, min(plan.num_seg, max_checks) + 1).round()
                    .astype(int))[:-1]
    q = views.q_initial
    end = plan.poses[-1]
    for i in idx:
        D = invert_transform(plan.poses[i]) @ end
        if np.linalg.norm(D[:3, 3]) <= END_EXCUSE_M and \
                np.linalg.norm(matrix_to_rotvec(D[:3, :3])) <= END_EXCUSE_RAD:
            continue  # within the estimate's error of the planned end (see END_EXCUSE_M)
        T = views.T_world_initial @ plan.poses[i]
        try:
            seeds = kin.branch_seeds(q, float(plan.w[i]), views.q_initial, views.q_desired)
            qi, si, err = kin.solve_ik_branch(T, seeds,
                                              limit_margin=limit_margin,
                                              smin_min=0.5 * SINGULAR_REGION)
        except UnreachablePoseError as e:
            return False, f"segment end {i} (w = {plan.w[i]:.3f}): {e}"
        if si < 0.5 * SINGULAR_REGION:
            return False, f"segment end {i} (w = {plan.w[i]:.3f}): {err}"
        q = qi
    return True, ""


#: other configurations at the path's end for the time law's IK chain, tried in this order
#: when the arm does not execute the plan on the desired view's: IK at the planned end seeded
#: at the desired view's configuration with a joint turned, as the robot's description's
#: ``end_turns`` say (the Panda: joint 7, then joint 5, by one or two radians, the joints a
#: large camera roll holds at their margins), then ARM_END_RANDOM seeded random
#: configurations. A plan refused on the desired view's branch, with those joints held, can
#: execute on another branch.
ARM_END_RANDOM = 4


def arm_end_candidates(kin: Kinematics, views: Views, T_end: np.ndarray,
                       limit_margin: float = 0.05) -> list[tuple[str, np.ndarray]]:
    """Configurations (name, q (n,) [rad]) placing the camera at ``T_end`` (4, 4, world), on
    other branches than the desired view's: IK from the seeds of the description's
    ``end_turns`` and
    ``ARM_END_RANDOM`` (deterministic), ``limit_margin`` inside the limits, outside the
    controller's damped region, each at least 0.1 rad (norm) from the desired view's and from
    the others."""
    seeds = []
    for j, turn in kin.robot.end_turns:
        q = np.array(views.q_desired, dtype=float)
        q[j] += turn
        seeds.append((f"joint {j + 1} {turn:+.3g} rad", q))
    rng = np.random.default_rng(0xA4E)
    seeds += [(f"random {k}", kin.q_lower + rng.uniform(size=kin.nq) * (kin.q_upper - kin.q_lower))
              for k in range(ARM_END_RANDOM)]
    out: list[tuple[str, np.ndarray]] = []
    for name, seed in seeds:
        try:
            q = kin.solve_ik(T_end, seed, limit_margin=limit_margin)
        except UnreachablePoseError:
            continue
        if kin.jacobian_smin(q) < SINGULAR_REGION:
            continue
        if all(np.linalg.norm(q - o) > 0.1 for o in [views.q_desired, *(c for _, c in out)]):
            out.append((f"from the desired view's with {name}", q))
    return out


#: the name :func:`arm_follows` gives the chain by continuation (the plan's arm_continuation)
CONTINUATION = "the arm's joint path by continuation from its start"


@dataclass(frozen=True)
class ArmChain:
    """Another IK chain than the default one, on which the arm executes a plan
    (:func:`arm_follows`).

    Attributes:
        name: what the chain is, for the plan's notes.
        q_end: (n,) [rad] the configuration the chain is led to at the path's end
            (``Plan.arm_end``); None for the chain by continuation from the arm's start
            (``Plan.arm_continuation``).
    """

    name: str
    q_end: np.ndarray | None = None

    @property
    def continuation(self) -> bool:
        """Whether this is the chain by continuation."""
        return self.q_end is None


def arm_follows(plan: Plan, kin: Kinematics, views: Views, cfg: ControllerConfig,
                execution: bool = False, end_candidates: EndCandidates | None = None
                ) -> tuple[bool, str, ArmChain | None]:
    """Whether the arm can execute ``plan``: every checked pose reachable away from the limits
    and singular configurations (:func:`check_reachable`) and, with ``execution`` and the
    trajectory tracker, the plan executed kinematically under the loop's joint command, timed
    by its time law, following the path and settling on the desired view
    (:func:`vs_mujoco.planning.execution_check.dry_run`, ``T_world_final`` the believed desired
    view; ``planner.check_execution``, on by default: a plan can pass the first check and
    still stall the arm). The time law's IK chains are executed in turn, the first that the
    arm executes taken: the chain by continuation from the arm's start
    (:meth:`Kinematics.follow_poses`; name ``CONTINUATION``), where it reaches the path's end;
    the chain seeded towards the desired view's configuration; the chain towards each of
    :func:`arm_end_candidates` (``end_candidates``: the same, given the end pose (4, 4,
    world), e.g. memoised over the paths of one task). The continuation comes first: it is
    the arm's own branch, so the joint command's null space, drawn to the chain's posture,
    adds almost no self-motion. The seeded chain moves along the self-motion towards the
    desired view's configuration (and can jump between branches): drawn to it, the
    self-motion takes the joints' velocity and acceleration from the camera's motion, the
    camera falls behind and off the path, and where the plan has little image margin a
    target is lost. The seeded chain stays for the paths the continuation cannot follow
    (a joint ridden into its limit on a large roll, another branch needed).
    Returns (ok, why not on the seeded chain where a chain after it is taken or none is
    ("" otherwise), None for the seeded chain or the other :class:`ArmChain` on which the arm
    executes it)."""
    ok, why = check_reachable(plan, kin, views)
    if not ok or not execution or cfg.tracking != "trajectory":
        return ok, why, None

    def executes(q_end: np.ndarray, continuation: bool = False) -> tuple[bool, str]:
        law = time_law(plan.path, cfg, kin, views.T_world_initial, views.q_initial,
                       q_hint=q_end, continuation=continuation)
        if continuation and not law.continuation:
            return False, "the arm cannot follow the path by continuation"
        run = dry_run(plan.path, law, kin, views.T_world_initial, views.q_initial, cfg,
                      T_world_final=views.T_world_desired)
        return run.reached, run.reason()

    if executes(views.q_desired, continuation=True)[0]:
        return True, "", ArmChain(CONTINUATION)
    ok, why = executes(views.q_desired)
    if ok:
        return True, "", None
    ends = end_candidates or (lambda T: arm_end_candidates(kin, views, T))
    for name, q in ends(views.T_world_initial @ plan.poses[-1]):
        if executes(q)[0]:
            return True, why, ArmChain(name, q)
    return False, why, None
