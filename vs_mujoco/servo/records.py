"""Typed records of a run: its :class:`Status`, its :class:`Margins` and :class:`PoseError`, and
the :class:`RunRecord` that ``result.json`` is written from (schema: docs/guide/outputs.md).

Everything that reads a run's outcome (the CLI, :mod:`vs_mujoco.studies.compare`,
:mod:`vs_mujoco.studies.sweep`) reads these typed fields; :meth:`RunRecord.to_dict` and
:meth:`RunRecord.from_dict` are the only places that know the JSON keys.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from vs_mujoco.geometry.frames import matrix_to_rotvec, pose_error, transform_from_rotvec

__all__ = ["LOOP_FIELDS", "EstimateSummary", "Margins", "PlanSummary", "PoseError", "RunRecord",
           "Status", "Tracking"]


class Status(StrEnum):
    """How a run ended (a ``str``: ``Status.CONVERGED == "converged"``)."""

    CONVERGED = "converged"
    TARGET_LOST = "target_lost"
    TIMEOUT = "timeout"
    DIVERGED = "diverged"
    INTERRUPTED = "interrupted"
    ERROR = "error"
    INFEASIBLE_PLAN = "infeasible_plan"
    ESTIMATION_FAILED = "estimation_failed"

    @property
    def success(self) -> bool:
        """Only ``converged`` is a success."""
        return self is Status.CONVERGED


@dataclass(frozen=True)
class Margins:
    """Smallest margins over every executed frame (None: not applicable).

    Attributes:
        fov_px: measured ellipse extremes to the image border [px] (< 0: cut).
        occlusion_gap_px: measured gap between sphere images [px] (< 0: overlap).
        target_depth_m: nearest target surface point's depth (true pose) [m].
        obstacle_distance_m: camera to the nearest obstacle [m].
        joint_limit_rad: nearest joint limit [rad].
        jacobian_smin: smallest singular value of the camera Jacobian (the arm's distance to a
            singular configuration; the controller damps below 0.04).
    """

    fov_px: float | None = None
    occlusion_gap_px: float | None = None
    target_depth_m: float | None = None
    obstacle_distance_m: float | None = None
    joint_limit_rad: float | None = None
    jacobian_smin: float | None = None


@dataclass(frozen=True)
class PoseError:
    """Camera pose error against the true desired pose: translation [m], rotation [rad]."""

    translation_m: float
    rotation_rad: float

    @property
    def rotation_deg(self) -> float:
        return float(np.rad2deg(self.rotation_rad))


@dataclass(frozen=True)
class Tracking:
    """How the executed camera path (true poses) followed the tracked one (``tracking`` in
    result.json; :func:`vs_mujoco.pipeline.run.tracking_metrics`). A field is None, and absent
    from the JSON, where it does not apply (no frame ran; no tracked path).

    Attributes:
        time_to_converge_s: simulated time at the converged frame [s] (None unless converged;
            always written).
        executed_path_length_m: length of the executed camera path [m].
        smoothed_path_length_m: its length after a ``smoothing_frames`` moving average [m].
        smoothing_frames: the moving average's width [frames].
        max_deviation_m, rms_deviation_m: largest and RMS distance of the camera to the
            tracked path [m].
        max_deviation_rad: largest rotation from the nearest path sample's [rad].
        estimate_end_error_m: distance of the path's end (the estimate) to the true desired
            camera position [m].
        path_length_m: length of the tracked path [m].
    """

    time_to_converge_s: float | None = None
    executed_path_length_m: float | None = None
    smoothed_path_length_m: float | None = None
    smoothing_frames: int | None = None
    max_deviation_m: float | None = None
    rms_deviation_m: float | None = None
    max_deviation_rad: float | None = None
    estimate_end_error_m: float | None = None
    path_length_m: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON record: ``time_to_converge_s`` always, the other fields where they apply."""
        d = dataclasses.asdict(self)
        return {k: v for k, v in d.items() if v is not None or k == "time_to_converge_s"}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Tracking:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass(frozen=True, eq=False)
class PlanSummary:
    """The plan's summary in result.json (``plan``; the whole plan is in plan.json).

    Attributes:
        b, d: the path's free coefficients (eq. 20): (sigma - 1, 4) quaternion and (tau - 1, 3)
            translation coefficients.
        g_star: the smallest normalised margin over constraints and w (> 0: every margin held).
        feasible: whether the plan was certified feasible.
        path_length_m: the planned camera path's length [m].
        num_seg: the number of segments the path is tracked in.
        planning_time_s: wall time of the planning [s].
        binding: names of the constraints at the smallest margin.
        notes: what the planner did beyond the optimisation (fallbacks, refusals).
        arm_end: the other joint configuration (7,) [rad] the arm is led to at the path's end,
            or None.
        arm_continuation: whether the arm's joints follow the path by continuation.
    """

    b: np.ndarray
    d: np.ndarray
    g_star: float
    feasible: bool
    path_length_m: float
    num_seg: int
    planning_time_s: float
    binding: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    arm_end: tuple[float, ...] | None = None
    arm_continuation: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The JSON record (the keys of result.json's ``plan``)."""
        return {"b": self.b, "d": self.d, "g_star": self.g_star,
                "feasible": self.feasible, "path_length_m": self.path_length_m,
                "num_seg": self.num_seg, "planning_time_s": self.planning_time_s,
                "binding": list(self.binding), "notes": list(self.notes),
                "arm_end": None if self.arm_end is None else list(self.arm_end),
                "arm_continuation": self.arm_continuation}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlanSummary:
        arm_end = d.get("arm_end")
        return cls(np.asarray(d["b"], dtype=float), np.asarray(d["d"], dtype=float),
                   d["g_star"], d["feasible"],
                   d["path_length_m"], d["num_seg"], d["planning_time_s"],
                   tuple(d.get("binding") or ()), tuple(d.get("notes") or ()),
                   None if arm_end is None else tuple(arm_end),
                   bool(d.get("arm_continuation", False)))


def _pose_dict(T: np.ndarray) -> dict[str, Any]:
    return {"rotation_vector": matrix_to_rotvec(T[:3, :3]), "translation_m": T[:3, 3],
            "translation_cm": 100 * T[:3, 3]}


def _pose_of(d: dict[str, Any]) -> np.ndarray:
    return transform_from_rotvec(np.asarray(d["rotation_vector"], dtype=float),
                                 np.asarray(d["translation_m"], dtype=float))


@dataclass(frozen=True, eq=False)
class EstimateSummary:
    """The VVS estimate of a run (``estimate`` in result.json; estimate.json adds the
    per-start list). Poses are (4, 4) transforms of the desired camera frame in the initial
    one, F0 (OpenCV axes, m).

    Attributes:
        T_estimated: the estimated displacement.
        T_true: the true displacement (from the simulation; for reporting only).
        iterations, converged, stop: the best VVS run's iterations, whether it converged and
            why it stopped.
        final_residual_px: its final feature residual [px].
        noise_px, seed: the feature noise half-width [px] and its seed.
        intrinsics: which K normalised the features (``"estimate"`` or ``"true"``).
        ambiguous: whether other poses explain the image within the VVS threshold.
        choice: why the returned candidate is not the VVS's best one ("" when it is).
        sigma_t_m, sigma_r_rad: the linearised 1-sigma uncertainty of the camera centre [m]
            and rotation [rad] at the estimate (None where the features do not fix the pose).
        candidates: (pose, residual [px]) of each candidate, the returned one first.
    """

    T_estimated: np.ndarray
    T_true: np.ndarray
    iterations: int
    converged: bool
    stop: str
    final_residual_px: float
    noise_px: float
    seed: int
    intrinsics: str = "estimate"
    ambiguous: bool = False
    choice: str = ""
    sigma_t_m: float | None = None
    sigma_r_rad: float | None = None
    candidates: tuple[tuple[np.ndarray, float], ...] = ()

    @property
    def error(self) -> tuple[float, float]:
        """(translation error [m], rotation error [rad]) of the estimate."""
        return pose_error(self.T_estimated, self.T_true)

    def to_dict(self) -> dict[str, Any]:
        """The JSON record (the keys of result.json's ``estimate``)."""
        T, Tt = self.T_estimated, self.T_true
        dt, dr = self.error
        return {
            "estimated": _pose_dict(T), "true": _pose_dict(Tt),
            "difference": {
                "rotation_vector": matrix_to_rotvec(T[:3, :3]) - matrix_to_rotvec(Tt[:3, :3]),
                "translation_m": T[:3, 3] - Tt[:3, 3],
                "translation_error_m": dt, "rotation_error_rad": dr,
                "rotation_error_deg": float(np.rad2deg(dr))},
            "iterations": self.iterations, "converged": self.converged, "stop": self.stop,
            "final_residual_px": self.final_residual_px, "noise_px": self.noise_px,
            "seed": self.seed, "intrinsics": self.intrinsics, "ambiguous": self.ambiguous,
            "choice": self.choice,
            "uncertainty": None if self.sigma_t_m is None or self.sigma_r_rad is None else {
                "sigma_t_m": self.sigma_t_m, "sigma_t_cm": 100 * self.sigma_t_m,
                "sigma_r_rad": self.sigma_r_rad,
                "sigma_r_deg": float(np.rad2deg(self.sigma_r_rad))},
            "candidates": [{"rotation_vector": matrix_to_rotvec(c[:3, :3]),
                            "translation_m": c[:3, 3], "residual_px": r,
                            "error_to_true": dict(zip(("translation_m", "rotation_rad"),
                                                      pose_error(c, Tt), strict=True))}
                           for c, r in self.candidates]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EstimateSummary:
        """Read a record back (poses from their rotation vectors and translations)."""
        u = d.get("uncertainty")
        return cls(_pose_of(d["estimated"]), _pose_of(d["true"]), d["iterations"],
                   d["converged"], d["stop"], d["final_residual_px"], d["noise_px"], d["seed"],
                   d.get("intrinsics", "estimate"), d.get("ambiguous", False),
                   d.get("choice", ""), None if u is None else u["sigma_t_m"],
                   None if u is None else u["sigma_r_rad"],
                   tuple((_pose_of(c), c["residual_px"]) for c in d.get("candidates", ())))


#: result.json keys that exist only once the servo loop ran (None before)
LOOP_FIELDS = ("frames", "simulated_time_s", "loop_wall_time_s", "executed_path_length_m",
               "loop_rate_hz", "stage_ms_per_frame", "final_error_px", "final_error_frame",
               "final_pose_error", "min_margins", "converged", "end_frame", "braking_frames",
               "last_command_rad_s", "renderer")


@dataclass(frozen=True)
class RunRecord:
    """What a run did: the ``result.json`` record, as typed fields.

    Attributes:
        scene, scene_file, scene_sha256, version, seed, strategy: what ran (``no_plan`` in
            result.json is ``strategy == "ibvs"``).
        status, message, stage: how it ended, why, and in which stage (``estimation``,
            ``planning``, ``servoing``).
        estimate: the estimate.json record without its per-start list (None if not reached).
        plan: the plan's summary (None with ``no_plan`` or if not reached).
        warnings: outputs that could not be written.
        frames ... last_command_rad_s: the loop's outcome (None if the loop did not run); see
            the result.json table of docs/guide/outputs.md.
        wall_time_s: the whole run's wall time [s].
        tracking: how the executed path followed the tracked one
            (:func:`vs_mujoco.pipeline.run.tracking_metrics`; None if the loop did not run).
        renderer: the hand camera's OpenGL ``vendor``, ``renderer`` and ``version`` strings
            (None if the loop did not run).
    """

    scene: str
    scene_file: str
    scene_sha256: str
    version: str
    seed: int
    strategy: str
    status: Status
    message: str = ""
    stage: str | None = None
    estimate: EstimateSummary | None = None
    plan: PlanSummary | None = None
    warnings: tuple[str, ...] = ()
    frames: int | None = None
    simulated_time_s: float | None = None
    loop_wall_time_s: float | None = None
    executed_path_length_m: float | None = None
    loop_rate_hz: float | None = None
    stage_ms_per_frame: dict[str, float] | None = None
    final_error_px: float | None = None
    final_error_frame: int | None = None
    final_pose_error: PoseError | None = None
    min_margins: Margins | None = None
    converged: bool = False
    end_frame: int | None = None
    braking_frames: int | None = None
    last_command_rad_s: tuple[float, ...] | None = None
    wall_time_s: float | None = None
    tracking: Tracking | None = None
    renderer: dict[str, str] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return Status(self.status).success

    @property
    def no_plan(self) -> bool:
        """Classical IBVS, no plan (the ``ibvs`` strategy)."""
        return self.strategy == "ibvs"

    def replace(self, **changes: Any) -> RunRecord:
        """A copy with some fields changed (the record is frozen)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The result.json record (plain JSON types; numpy values allowed)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}
        d["no_plan"] = self.no_plan
        d["status"] = str(self.status)
        d["warnings"] = list(self.warnings)
        d["final_pose_error"] = (dataclasses.asdict(self.final_pose_error)
                                 if self.final_pose_error is not None else None)
        d["min_margins"] = (dataclasses.asdict(self.min_margins)
                            if self.min_margins is not None else None)
        d["estimate"] = self.estimate.to_dict() if self.estimate is not None else None
        d["plan"] = self.plan.to_dict() if self.plan is not None else None
        d["tracking"] = self.tracking.to_dict() if self.tracking is not None else None
        if self.last_command_rad_s is not None:
            d["last_command_rad_s"] = [float(x) for x in self.last_command_rad_s]
        if self.renderer is not None:
            d["renderer"] = dict(self.renderer)
        d.update(self.extra)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RunRecord:
        """Read a result.json record back (unknown keys go to ``extra``)."""
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        kw = {k: v for k, v in d.items() if k in names}
        kw["status"] = Status(d["status"])
        if "strategy" not in d:  # written before the strategies
            kw["strategy"] = "ibvs" if d.get("no_plan") else "planned"
        kw["warnings"] = tuple(d.get("warnings") or ())
        if d.get("final_pose_error") is not None:
            kw["final_pose_error"] = PoseError(**d["final_pose_error"])
        if d.get("min_margins") is not None:
            kw["min_margins"] = Margins(**d["min_margins"])
        if d.get("estimate") is not None:
            kw["estimate"] = EstimateSummary.from_dict(d["estimate"])
        if d.get("plan") is not None:
            kw["plan"] = PlanSummary.from_dict(d["plan"])
        if d.get("tracking") is not None:
            kw["tracking"] = Tracking.from_dict(d["tracking"])
        if d.get("last_command_rad_s") is not None:
            kw["last_command_rad_s"] = tuple(d["last_command_rad_s"])
        return cls(**kw, extra={k: v for k, v in d.items()
                                if k not in names and k != "no_plan"})
