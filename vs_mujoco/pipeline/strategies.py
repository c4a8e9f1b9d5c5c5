"""Strategies: from the VVS estimate to what the servo loop tracks.

A strategy is any object with a ``name`` and a ``prepare`` method (:class:`Strategy`). The
pipeline estimates the displacement, hands the strategy a :class:`StrategyTask` (the scene, the
controller's kinematics and views, the estimate) and servos the arm along the
:class:`~vs_mujoco.servo.reference.Reference` of the :class:`Prepared` it returns. Three are
registered: ``planned`` (the paper's planned path), ``ibvs`` (classical IBVS straight to the
desired features), ``straight`` (the unplanned straight camera path, b = d = 0, tracked like
the planned one) and ``pbvs`` (position-based visual servoing to the VVS estimate's pose,
:mod:`vs_mujoco.servo.pbvs`).

A user's own strategy is chosen by its import path, ``package.module:Name`` (on the command
line: ``vs-mujoco run SCENE --strategy package.module:Name``; ``compare`` and ``sweep`` take the
same): ``Name`` is a strategy object, or a class or function that makes one with no argument.
:func:`register_strategy` gives it a short name in this process.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from vs_mujoco.exceptions import InvalidArgumentError, PlanInfeasibleError, ProjectionError
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.pipeline.estimate import EstimateReport
from vs_mujoco.planning.plan import Plan
from vs_mujoco.planning.scene_planner import plan_scene
from vs_mujoco.planning.trajectory import time_law, timed_reference
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo.pbvs import pbvs_reference
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import Views

__all__ = ["BUILTIN", "Prepared", "Strategy", "StrategyTask", "get_strategy",
           "register_strategy", "registered", "resolve_strategy"]


@dataclass(frozen=True)
class StrategyTask:
    """What a strategy is given, after the estimate.

    Attributes:
        scene: the scene (its ``controller`` and ``planner`` settings).
        kin: the kinematics the controller believes (its hand-eye pose).
        views: the initial and desired views as the controller believes them (camera poses
            through ``kin``; world frame).
        views_true: the true views (joint configurations the arm starts at and took the
            desired image from).
        estimate: the VVS estimate: ``estimate.estimate.T`` (4, 4) is the desired camera pose
            in the initial camera frame F0 (OpenCV axes, m); ``estimate.model`` the targets
            in F0, ``estimate.layout`` the features and ``estimate.s_desired`` (F,) the
            measured desired features (normalised with the estimated intrinsics).
    """

    scene: Scene
    kin: Kinematics
    views: Views
    views_true: Views
    estimate: EstimateReport


@dataclass(frozen=True)
class Prepared:
    """A strategy's answer: what the loop tracks, or why the run ends before the loop.

    Attributes:
        reference: the reference the loop tracks (None: the run ends with ``status``).
        tracked_path: the camera path the reference follows, in F0 (for the tracking metrics
            and the drawn planned path; None if there is none).
        plan: the planned path, written to plan.json and summarised in result.json.
        straight: the straight-path evaluation under the same constraints.
        status: the run's status when ``reference`` is None (``infeasible_plan``, ...).
        message: why, with ``status``.
    """

    reference: Reference | None
    tracked_path: PolynomialPath | None = None
    plan: Plan | None = None
    straight: Plan | None = None
    status: Status | None = None
    message: str = ""

    def __post_init__(self) -> None:
        if (self.reference is None) == (self.status is None):
            raise InvalidArgumentError("a prepared strategy gives either a reference to track "
                                       "or the status the run ends with, not both or neither")


@runtime_checkable
class Strategy(Protocol):
    """From the estimate to what the loop tracks."""

    @property
    def name(self) -> str:
        """The strategy's name in result.json's ``strategy`` and in tables."""
        ...

    @property
    def stage(self) -> str:
        """The record's ``stage`` while the strategy prepares ("planning"; "" for none)."""
        ...

    def prepare(self, task: StrategyTask) -> Prepared:
        """The reference to track (or the status the run ends with)."""
        ...


@dataclass(frozen=True)
class Ibvs:
    """Classical IBVS: straight to the measured desired features, the model projected at the
    estimated end pose for the depths and planes of the interaction matrix."""

    name: str = "ibvs"
    stage: str = ""

    def prepare(self, task: StrategyTask) -> Prepared:
        rep = task.estimate
        return Prepared(Reference.straight(rep.estimate.T, rep.model, rep.layout, rep.s_desired),
                        PolynomialPath(rep.estimate.T))


@dataclass(frozen=True)
class Planned:
    """The paper's planned path (``tracked="planned"``), or the straight path under the same
    constraints tracked the same way (``tracked="straight"``)."""

    name: str = "planned"
    stage: str = "planning"
    tracked: str = "planned"

    def prepare(self, task: StrategyTask) -> Prepared:
        scene, rep = task.scene, task.estimate
        try:
            straight, plan = plan_scene(scene, rep.model, task.views, rep.estimate.T, task.kin)
        except PlanInfeasibleError as e:
            return Prepared(None, status=Status.INFEASIBLE_PLAN, message=str(e))
        if self.tracked == "planned" and not plan.feasible:
            return Prepared(None, plan=plan, straight=straight, status=Status.INFEASIBLE_PLAN,
                            message=plan.infeasibility())
        tracked = plan if self.tracked == "planned" else straight
        try:
            if scene.controller.tracking == "trajectory":
                law = time_law(tracked.path, scene.controller, task.kin,
                               task.views.T_world_initial, task.views_true.q_initial,
                               q_hint=task.views_true.q_desired if tracked.arm_end is None
                               else tracked.arm_end,
                               continuation=tracked.arm_continuation)
                ref = timed_reference(tracked.path, law, rep.model, rep.layout, rep.s_desired)
            else:
                ref = Reference.from_plan(tracked, rep.s_desired)
        except ProjectionError as e:  # the path has no image of a target somewhere
            return Prepared(None, tracked.path, plan, straight, Status.INFEASIBLE_PLAN,
                            f"the {self.name} path cannot be tracked: on it, {e}")
        return Prepared(ref, tracked.path, plan, straight)


@dataclass(frozen=True)
class Pbvs:
    """Position-based visual servoing: the camera driven to the VVS estimate's pose by the
    classical PBVS law (translation and theta u, :func:`~vs_mujoco.servo.pbvs.pbvs_twist`, at
    ``controller.gain`` within ``controller.max_camera_speed`` and
    ``max_camera_rotation_speed``), with no image-space constraint: the loop tracks the
    features of that motion with its twist fed forward, then converges to the measured
    desired features. A motion that takes a target behind the camera ends the run with
    ``target_lost`` before the loop."""

    name: str = "pbvs"
    stage: str = ""

    def prepare(self, task: StrategyTask) -> Prepared:
        rep, cfg = task.estimate, task.scene.controller
        try:
            ref = pbvs_reference(rep.estimate.T, rep.model, rep.layout, rep.s_desired, cfg.gain,
                                 cfg.max_camera_speed, cfg.max_camera_rotation_speed)
        except ProjectionError as e:
            return Prepared(None, status=Status.TARGET_LOST,
                            message=f"the PBVS motion takes a target out of view: {e}")
        return Prepared(ref)


#: the strategies every run can name
BUILTIN: dict[str, Strategy] = {
    "planned": Planned(),
    "ibvs": Ibvs(),
    "straight": Planned(name="straight", tracked="straight"),
    "pbvs": Pbvs(),
}
_REGISTRY: dict[str, Strategy] = dict(BUILTIN)


def register_strategy(strategy: Strategy, name: str | None = None) -> Strategy:
    """Make ``strategy`` known by ``name`` (default: its own ``name``) in this process.

    Raises:
        InvalidArgumentError: not a strategy, or the name is taken by a built-in one.
    """
    _check(strategy, repr(strategy))
    key = name or strategy.name
    if key in BUILTIN and BUILTIN[key] is not strategy:
        raise InvalidArgumentError(f"strategy name {key!r} is a built-in strategy's; choose "
                                   "another name")
    _REGISTRY[key] = strategy
    return strategy


def registered() -> tuple[str, ...]:
    """The names :func:`get_strategy` accepts without an import path."""
    return tuple(_REGISTRY)


def _check(obj: object, where: str) -> Strategy:
    if not isinstance(obj, Strategy) or not isinstance(getattr(obj, "name", None), str):
        raise InvalidArgumentError(
            f"{where} is not a strategy: it needs a str attribute 'name', a str attribute "
            "'stage' and a method prepare(task) -> Prepared (vs_mujoco.pipeline.strategies)")
    return obj


def resolve_strategy(spec: str) -> Strategy:
    """The strategy named ``spec``: a registered name, or ``package.module:Name``.

    Raises:
        InvalidArgumentError: unknown name, a module that does not import, a missing
            attribute, or an object that is not a strategy (the message says which).
    """
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if ":" not in spec:
        raise InvalidArgumentError(
            f"unknown strategy {spec!r}: use one of {', '.join(registered())}, or your own as "
            "package.module:Name")
    mod_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as e:
        raise InvalidArgumentError(f"strategy {spec!r}: module {mod_name!r} does not import "
                                   f"({e}); is it on PYTHONPATH or installed?") from None
    obj: object = module
    for part in attr.split("."):
        if not part or not hasattr(obj, part):
            raise InvalidArgumentError(f"strategy {spec!r}: {mod_name!r} has no attribute "
                                       f"{attr!r}")
        obj = getattr(obj, part)
    if isinstance(obj, type) or (callable(obj) and not isinstance(obj, Strategy)):
        factory: Callable[[], object] = obj
        try:
            obj = factory()
        except TypeError as e:
            raise InvalidArgumentError(f"strategy {spec!r} must be made with no argument: "
                                       f"{e}") from None
    return _check(obj, f"strategy {spec!r}")


def get_strategy(spec: str | Strategy) -> Strategy:
    """``spec`` itself when it is a strategy, else :func:`resolve_strategy`."""
    if not isinstance(spec, str):
        return _check(spec, repr(spec))
    return resolve_strategy(spec)
