"""The writers of a run: :func:`~vs_mujoco.pipeline.run.run_pipeline`'s result to files.

:func:`run_scene` runs the pipeline with a video/progress observer and writes, into its output
folder, ``result.json``, ``trajectory.npz``, ``plan.json`` (planned runs), ``estimate.json``,
``video.mp4`` and ``figures/*.png`` (schemas in the documentation): one function per file.

Only the record is essential. ``result.json`` is written before the run starts (status
``error``, stage ``output``: what a reader finds if the process dies or the disk fills before
the end), again as soon as the run has ended, and last with the writers' warnings. Every other
output is a by-product: a video, file or figure that fails is named in ``warnings`` and the
run, and the other files, go on. Every file is written aside and renamed into place
(:mod:`vs_mujoco.outputs.atomic`). A storage fault (disk full, I/O error) in any output ends
the record as ``error`` with stage ``output`` and a message naming the file and the free
space; the other outputs are still tried (each failure named). A signal while the figures are
drawn skips the rest.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, StorageError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import invert_transform
from vs_mujoco.geometry.targets import ellipses_along
from vs_mujoco.outputs.atomic import atomic_file, first_line, is_storage_fault, storage_error
from vs_mujoco.outputs.jsonio import json_default, write_json
from vs_mujoco.outputs.run_video import RunVideoObserver
from vs_mujoco.perception.extraction import STATUSES
from vs_mujoco.pipeline.estimate import EstimateReport
from vs_mujoco.pipeline.run import RunResult, initial_record, run_pipeline
from vs_mujoco.pipeline.strategies import Strategy
from vs_mujoco.planning.plan import Plan
from vs_mujoco.planning.scene_planner import planning_problem
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo import signals
from vs_mujoco.servo.records import RunRecord, Status
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import Views

__all__ = ["PENDING_MESSAGE", "RunVideoObserver", "figure_groups", "run_scene", "write_estimate",
           "write_extra", "write_outputs", "write_plan", "write_result", "write_trajectory"]



#: the message of the record written before the run (what a reader finds if it never ended)
PENDING_MESSAGE = ("the run's end was not recorded: the process stopped, or result.json could "
                   "not be written again (disk full?), before the run ended")


def run_scene(scene: Scene, kin: Kinematics, views: Views, out: Path, *,
              strategy: str | Strategy = "planned", seed: int | None = None, video: bool = True,
              progress: bool = True, figures: bool = True) -> RunResult:
    """Run the scenario (:func:`~vs_mujoco.pipeline.run.run_pipeline`) and write its outputs into
    ``out`` (an existing, empty folder); ``figures=False`` leaves out the figures/ folder.

    Raises:
        StorageError: result.json could not be written (before the run: nothing ran; at its
            end: the record written before it says ``error``, stage ``output``).
    """
    out = Path(out)
    pending = initial_record(scene, strategy, seed).replace(stage="output",
                                                            message=PENDING_MESSAGE)
    write_result(out / "result.json", pending.to_dict())  # the record first
    if figures:
        (out / "figures").mkdir(parents=True, exist_ok=True)
    observer = RunVideoObserver(scene, out / "video.mp4" if video else None, progress)
    result = run_pipeline(scene, strategy=strategy, seed=seed,
                          kin=kin, views=views, observer=observer)
    with signals.deferred():
        return write_outputs(result, scene, views, out, figures=figures,
                             warnings=observer.warnings, fault=observer.fault)


class _Writers:
    """The optional outputs of :func:`write_outputs`: each written or named in ``warnings``
    (``fault``: the first storage fault; the later outputs are still tried, the partial files
    of the failed ones removed, so what space there is still holds what fits)."""

    def __init__(self, out: Path, warnings: list[str], fault: StorageError | None):
        self.out, self.warnings, self.fault = out, warnings, fault

    def attempt(self, name: str, write: Callable[[], object]) -> None:
        try:
            write()
        except Exception as e:  # an output is a by-product: say which and why, go on
            if is_storage_fault(e):
                fault = storage_error(self.out / name, e, self._name(e, name))
                self.fault = self.fault or fault
                self.warnings.append(str(fault))
            else:
                self.warnings.append(f"{name}: {type(e).__name__}: {first_line(e)}")

    def _name(self, e: BaseException, default: str) -> str:
        """The failed file as the user will find it: relative to the run's folder."""
        try:
            return str(Path(getattr(e, "path", "") or "").relative_to(self.out))
        except ValueError:
            return default

    def record(self, rec: RunRecord) -> RunRecord:
        """``rec`` with the warnings, and after a storage fault: status ``error``, stage
        ``output``, the fault's message (and how the run itself ended)."""
        rec = rec.replace(warnings=tuple(self.warnings))
        if self.fault is None:
            return rec
        ended = f"; the run itself ended {rec.status}" + (f" ({rec.message})" if rec.message
                                                           else "")
        return rec.replace(status=Status.ERROR, stage="output", message=f"{self.fault}{ended}")


def write_outputs(result: RunResult, scene: Scene, views: Views, out: Path, *,
                  figures: bool = True, warnings: list[str] | tuple[str, ...] = (),
                  fault: StorageError | None = None) -> RunResult:
    """Every file of a run into ``out`` (without the figures unless ``figures``): result.json
    first, then estimate.json, plan.json, trajectory.npz and the figures, then result.json
    again if anything failed. ``warnings``, ``fault``: the video's (the observer's). Returns the
    result with the writers' warnings (and a storage fault's status, see the module).

    Raises:
        StorageError: result.json could not be written.
    """
    w = _Writers(out, [*result.record.warnings, *warnings], fault)
    record = w.record(result.record)
    write_result(out / "result.json", record.to_dict())
    intr_est = scene.camera.intrinsics_estimate
    rep, plan, straight = result.estimate, result.plan, result.straight
    if rep is not None:
        w.attempt("estimate.json", lambda: write_estimate(out / "estimate.json", scene, rep))
    if plan is not None and straight is not None:
        w.attempt("plan.json", lambda: write_plan(out / "plan.json", scene, plan, straight,
                                                  intr_est))
    if result.loop is not None:
        w.attempt("trajectory.npz", lambda: write_trajectory(out / "trajectory.npz", result))
    interrupted = False
    for name, draw in (figure_groups(result, scene, views, out / "figures") if figures else ()):
        # a signal while the figures are drawn skips the rest of them (poll() forgets it)
        interrupted = interrupted or signals.poll() is not None
        if interrupted:
            w.warnings.append(f"{name} figures skipped: interrupted")
            continue
        w.attempt(f"{name} figures", draw)
    final = w.record(result.record)
    if (final.warnings, final.status) != (record.warnings, record.status):
        write_result(out / "result.json", final.to_dict())
    return dataclasses.replace(result, record=final)


def write_extra(result: RunResult, out: Path, name: str,
                write: Callable[[], object]) -> RunResult:
    """One more output after :func:`write_outputs` (the rerun recording, index.html): written,
    or named in the warnings of ``out/result.json`` (rewritten), a storage fault ending the
    record as there; skipped after an earlier storage fault. Returns the result with it."""
    rec = result.record
    w = _Writers(out, list(rec.warnings), None)
    if rec.status == Status.ERROR and rec.stage == "output":
        return result  # the record stands as it is: the storage failed under it
    w.attempt(name, write)
    if len(w.warnings) == len(rec.warnings):
        return result
    final = w.record(rec)
    write_result(out / "result.json", final.to_dict())
    return dataclasses.replace(result, record=final)


def write_result(path: Path, record: dict) -> None:
    """result.json, atomically (:func:`~vs_mujoco.outputs.jsonio.write_json`). Where the disk
    is too full for a second copy beside the first, the record is written over the previous
    one in place (the one file ever written in place, and only then: how the run ended must
    reach the disk).

    Raises:
        StorageError: not even that could be written (the previous result.json stands).
    """
    path = Path(path)
    try:
        write_json(path, record)
    except StorageError as e:
        if not path.is_file():
            raise storage_error(path, e, path.name) from None
        text = json.dumps(record, indent=2, default=json_default).encode() + b"\n"
        try:
            with open(path, "r+b") as f:  # over the old blocks first, then cut to length
                f.write(text)
                f.truncate()
                f.flush()
                os.fsync(f.fileno())
        except OSError as e2:
            raise storage_error(path, e2, path.name) from None


def write_estimate(path: Path, scene: Scene, rep: EstimateReport) -> None:
    """estimate.json: the VVS estimate against the truth, every start."""
    write_json(path, {"scene": scene.name, **rep.to_dict()})


def write_plan(path: Path, scene: Scene, plan: Plan, straight: Plan, intr: Intrinsics, *,
               displacement_from: str = "estimate") -> None:
    """plan.json: the plan (segments, constraints, binding) and the straight path's
    evaluation (g*, feasibility, binding constraints, length). ``displacement_from``: the
    plan's end is the VVS ``estimate`` or the ``truth``."""
    write_json(path, {"scene": scene.name, "displacement_from": displacement_from,
                      **plan.to_dict(intr),
                      "straight": {"g_star": straight.g_star, "feasible": straight.feasible,
                                   "binding": [c.to_dict() for c in straight.binding],
                                   "path_length_m": straight.length_m}})


def write_trajectory(path: Path, result: RunResult) -> None:
    """trajectory.npz: the loop's per-frame record with its labels (read with numpy alone)."""
    if result.loop is None or result.estimate is None:
        raise InvalidArgumentError("write_trajectory needs a run whose loop started")
    arrays: dict[str, Any] = {
        **result.loop.record, "feature_names": np.array(result.estimate.layout.names),
        "target_names": np.array([t.name for t in result.estimate.model]),
        "status_codes": np.array(STATUSES)}
    with atomic_file(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def figure_groups(result: RunResult, scene: Scene, views: Views,
                  fig: Path) -> list[tuple[str, Callable[[], object]]]:
    """The run's figures as (group name, draw) pairs, drawn in this order into ``fig``: the
    estimate's, the plan's (planned runs) and the servoed image trajectories."""
    from vs_mujoco.outputs.figures import estimate_figures, plan_figures

    intr_est = scene.camera.intrinsics_estimate
    rep, plan, straight = result.estimate, result.plan, result.straight
    out: list[tuple[str, Callable[[], object]]] = []
    if rep is not None:
        out.append(("estimate", lambda: estimate_figures(scene.name, rep, intr_est, fig)))
    if rep is not None and plan is not None and straight is not None:
        obstacles = planning_problem(scene, rep.model, views).obstacles
        out.append(("plan", lambda: plan_figures(scene.name, rep.model, obstacles,
                                                 straight, plan, intr_est, fig)))
    if result.loop is not None and result.loop.frames:
        out.append(("servo", lambda: servo_figures(scene, result, fig)))
    return out


def servo_figures(scene: Scene, result: RunResult, fig: Path) -> None:
    """servo_pose.png and servo_image.png: the executed run (true poses)."""
    from vs_mujoco.outputs.figures import image_tracks_figure, pose_curves_figure

    res = result.loop
    if res is None:
        raise InvalidArgumentError("servo_figures needs a run whose loop started")
    r = res.record
    T0 = invert_transform(r["T_world_camera"][0])
    poses = np.array([T0 @ T for T in r["T_world_camera"]])
    pose_curves_figure(np.arange(len(poses)), poses, "camera frame (iteration)",
                       f"{scene.name}: servoed camera pose in F0 (true, {res.status})",
                       fig / "servo_pose.png")
    intr = scene.camera.intrinsics
    ells = [e for e in ellipses_along(scene.targets, r["T_world_camera"], intr) if e is not None]
    image_tracks_figure({f"servoed ({res.status})": ells}, intr, scene.targets,
                        f"{scene.name}: image trajectories during servoing (true pose)",
                        fig / "servo_image.png", every=max(1, len(ells) // 10))
