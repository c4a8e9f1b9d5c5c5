"""The three strategies on the same scene and seed: the planned path, classical IBVS
(``baseline``) and the unplanned straight camera path (``straight``)."""

from __future__ import annotations

from pathlib import Path

from vs_mujoco.exceptions import InvalidArgumentError, StorageError
from vs_mujoco.geometry.targets import ellipses_along
from vs_mujoco.outputs.atomic import atomic_file
from vs_mujoco.outputs.jsonio import write_json
from vs_mujoco.outputs.outdir import write_marker
from vs_mujoco.outputs.run_folder import run_scene
from vs_mujoco.pipeline.run import RunResult
from vs_mujoco.pipeline.strategies import resolve_strategy
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo.records import Margins, Tracking
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import Views
from vs_mujoco.studies.tasks import stop_if_storage_failed

__all__ = ["COLUMNS", "compare_runs", "format_table"]

COLUMNS = ("run", "status", "final_error_px", "min_fov_px", "min_occlusion_gap_px",
           "time_to_converge_s", "path_length_m", "smoothed_path_length_m", "max_deviation_m")
#: (folder, strategy), in the table's order
#: (label, strategy) of the runs compared by default: the label names the run's folder and
#: its row (classical IBVS is the ``baseline``)
RUNS = (("planned", "planned"), ("baseline", "ibvs"), ("straight", "straight"))


def runs_for(strategies: list[str] | tuple[str, ...] | None) -> tuple[tuple[str, str], ...]:
    """(label, strategy) for each named strategy (a built-in name or ``package.module:Name``,
    :func:`~vs_mujoco.pipeline.strategies.resolve_strategy`); :data:`RUNS` for None.

    Raises:
        InvalidArgumentError: an unknown strategy, or two that share a label.
    """
    if not strategies:
        return RUNS
    builtin = {s: label for label, s in RUNS}
    runs = tuple((builtin.get(s) or resolve_strategy(s).name, s) for s in strategies)
    labels = [label for label, _ in runs]
    if len(set(labels)) < len(labels):
        raise InvalidArgumentError(f"strategies {list(strategies)} share a name: each run needs "
                                   "its own (they name the runs' folders)")
    for label in labels:
        if not label or "/" in label or label.startswith("."):
            raise InvalidArgumentError(f"strategy name {label!r} cannot name a folder")
    return runs
_NAMES = {"planned": "the planned path", "ibvs": "classical IBVS",
          "straight": "the straight camera path", "pbvs": "PBVS"}


def strategy_name(strategy: str) -> str:
    """How tables and legends name a strategy (a user's by its own name)."""
    return _NAMES.get(strategy, strategy)


def _row(label: str, result: RunResult) -> dict:
    r = result.record
    m = r.min_margins or Margins()
    tr = r.tracking or Tracking()
    return {"run": label, "strategy": r.strategy, "status": str(r.status),
            "message": r.message, "final_error_px": r.final_error_px, "min_fov_px": m.fov_px,
            "min_occlusion_gap_px": m.occlusion_gap_px,
            "time_to_converge_s": tr.time_to_converge_s,
            "path_length_m": r.executed_path_length_m,
            "smoothed_path_length_m": tr.smoothed_path_length_m,
            "max_deviation_m": tr.max_deviation_m}


def compare_runs(scene: Scene, kin: Kinematics, views: Views, out: Path, *,
                 seed: int | None = None, video: bool = True, progress: bool = True,
                 runs: tuple[tuple[str, str], ...] = RUNS) -> list[dict]:
    """Run the strategies of ``runs`` ((label, strategy) pairs; by default the three into
    ``out/planned``, ``out/baseline`` (classical IBVS) and ``out/straight``) into
    ``out/<label>``; write compare.json and compare.png. Returns the table rows in the order of
    ``runs``."""
    out = Path(out)
    outcomes = {}
    for label, strategy in runs:
        (out / label).mkdir(parents=True, exist_ok=True)
        outcomes[label] = run_scene(scene, kin, views, out / label, strategy=strategy,
                                    seed=seed, video=video, progress=progress)
        write_marker(out / label, "run")
        stop_if_storage_failed(outcomes[label].record)  # the next runs would meet it too
    rows = [_row(k, v) for k, v in outcomes.items()]
    warnings = []
    for name, draw in (("compare.png", lambda: _figure(scene, outcomes, out / "compare.png")),
                       ("paths_3d.png", lambda: paths_3d(scene, views, outcomes,
                                                         out / "paths_3d.png"))):
        try:
            draw()
        except StorageError:
            raise
        except Exception as e:  # a figure is a by-product: the table is the result
            warnings.append(f"{name}: {type(e).__name__}: {(str(e).splitlines() or [''])[0]}")
    write_json(out / "compare.json", {
        "scene": scene.name, "seed": seed, "rows": rows, "warnings": warnings,
        "path_length": "executed camera path length (true poses), raw and smoothed",
        "max_deviation": "largest distance of the camera to the path it tracked"})
    return rows


def paths_3d(scene: Scene, views: Views, outcomes: dict[str, RunResult], png: Path,
             size: tuple[int, int] = (960, 720)) -> None:
    """paths_3d.png: the external view with the arm at its initial joints, the planned path
    (orange) and each strategy's executed camera trace in its own colour
    (:data:`~vs_mujoco.sim.decorations.STRATEGY_RGBA`), with a legend."""
    import imageio.v3 as iio

    from vs_mujoco.outputs.drawing import put_text
    from vs_mujoco.sim.decorations import (
        EXECUTED_WIDTH,
        OTHER_STRATEGY_RGBA,
        PLANNED_RGBA,
        PLANNED_WIDTH,
        STRATEGY_RGBA,
        Polyline,
        frustum_polylines,
    )
    from vs_mujoco.sim.simulation import ExternalView

    deco = [*frustum_polylines(views.T_world_initial, scene.camera.intrinsics)]
    legend = []
    planned = outcomes.get("planned")
    if planned is not None and planned.tracked_path is not None:
        deco.append(Polyline(planned.tracked_path.positions_in(views.T_world_initial),
                             PLANNED_RGBA, PLANNED_WIDTH))
        legend.append(("planned path", PLANNED_RGBA))
    others = 0
    for label, res in outcomes.items():
        if res.loop is None or not res.loop.frames:
            continue
        rgba = STRATEGY_RGBA.get(res.record.strategy)
        if rgba is None:
            rgba = OTHER_STRATEGY_RGBA[others % len(OTHER_STRATEGY_RGBA)]
            others += 1
        deco.append(Polyline(res.loop.record["T_world_camera"][:, :3, 3], rgba,
                             EXECUTED_WIDTH))
        legend.append((f"{label} ({strategy_name(res.record.strategy)}): {res.status}", rgba))
    view = ExternalView(scene, size)
    try:
        img = view.render_joints(views.q_initial, deco).copy()
    finally:
        view.close()
    import cv2

    put_text(img, f"{scene.name}: camera paths (arm at the start; yellow: initial view)",
             (10, 22))
    # the legend on a light panel, each line in its path's colour
    cv2.rectangle(img, (6, 32), (470, 40 + 22 * len(legend)), (235, 235, 235), -1)
    for i, (text, rgba) in enumerate(legend):
        cv2.putText(img, text, (12, 52 + 22 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    tuple(int(255 * c) for c in rgba[:3]), 1, cv2.LINE_AA)
    with atomic_file(Path(png)) as tmp:
        iio.imwrite(tmp, img, extension=".png")


def format_table(rows: list[dict]) -> str:
    """The comparison as a plain-text table."""
    def f(v: object) -> str:
        if v is None:
            return "-"
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    widths = [max(len(c), *(len(f(r[c])) for r in rows)) for c in COLUMNS]
    lines = ["  ".join(c.ljust(w) for c, w in zip(COLUMNS, widths, strict=True))]
    lines += ["  ".join(f(r[c]).ljust(w) for c, w in zip(COLUMNS, widths, strict=True))
              for r in rows]
    lines += [f"{r['run']}: {r['message']}" for r in rows if r["message"]]
    return "\n".join(lines)


def _figure(scene: Scene, outcomes: dict, png: Path) -> None:
    from vs_mujoco.outputs.figures import image_tracks_figure

    intr = scene.camera.intrinsics
    tracks = {}
    for label, res in outcomes.items():
        if res.loop is None or not res.loop.frames:
            continue
        tracks[f"{label} ({strategy_name(res.record.strategy)}): {res.status}"] = [
            e for e in ellipses_along(scene.targets, res.loop.record["T_world_camera"], intr)
            if e is not None]
    if tracks:
        image_tracks_figure(tracks, intr, scene.targets,
                            f"{scene.name}: planned, classical IBVS, straight path (true "
                            "poses)", png,
                            every=None)
