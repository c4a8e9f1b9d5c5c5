"""The three strategies on the same scene and seed: the planned path, classical IBVS
(``baseline``) and the unplanned straight camera path (``straight``)."""

from __future__ import annotations

from pathlib import Path

from .config import Scene
from .jsonio import write_json
from .outdir import write_marker
from .pipeline import RunResult
from .records import Margins
from .robot import Kinematics
from .run import run_scene
from .targets import ellipses_along
from .views import Views

__all__ = ["COLUMNS", "compare_runs", "format_table"]

COLUMNS = ("run", "status", "final_error_px", "min_fov_px", "min_occlusion_gap_px",
           "time_to_converge_s", "path_length_m", "smoothed_path_length_m", "max_deviation_m")
#: (folder, strategy), in the table's order
RUNS = (("planned", "planned"), ("baseline", "ibvs"), ("straight", "straight"))
_NAMES = {"planned": "the planned path", "ibvs": "classical IBVS",
          "straight": "the straight camera path"}


def _row(label: str, result: RunResult) -> dict:
    r = result.record
    m = r.min_margins or Margins()
    tr = r.tracking or {}
    return {"run": label, "strategy": r.strategy, "status": str(r.status),
            "message": r.message, "final_error_px": r.final_error_px, "min_fov_px": m.fov_px,
            "min_occlusion_gap_px": m.occlusion_gap_px,
            "time_to_converge_s": tr.get("time_to_converge_s"),
            "path_length_m": r.executed_path_length_m,
            "smoothed_path_length_m": tr.get("smoothed_path_length_m"),
            "max_deviation_m": tr.get("max_deviation_m")}


def compare_runs(scene: Scene, kin: Kinematics, views: Views, out: Path, *,
                 seed: int | None = None, video: bool = True, progress: bool = True) -> list[dict]:
    """Run the three strategies into ``out/planned``, ``out/baseline`` (classical IBVS) and
    ``out/straight``; write compare.json and compare.png. Returns the table rows (planned
    first)."""
    out = Path(out)
    outcomes = {}
    for label, strategy in RUNS:
        (out / label).mkdir(parents=True, exist_ok=True)
        outcomes[label] = run_scene(scene, kin, views, out / label, strategy=strategy,
                                    seed=seed, video=video, progress=progress)
        write_marker(out / label, "run")
    rows = [_row(k, v) for k, v in outcomes.items()]
    write_json(out / "compare.json", {
        "scene": scene.name, "seed": seed, "rows": rows,
        "path_length": "executed camera path length (true poses), raw and smoothed",
        "max_deviation": "largest distance of the camera to the path it tracked"})
    _figure(scene, outcomes, out / "compare.png")
    paths_3d(scene, views, outcomes, out / "paths_3d.png")
    return rows


def paths_3d(scene: Scene, views: Views, outcomes: dict[str, RunResult], png: Path,
             size: tuple[int, int] = (960, 720)) -> None:
    """paths_3d.png: the external view with the arm at its initial joints, the planned path
    (orange) and each strategy's executed camera trace in its own colour
    (:data:`~vs_mujoco.decorations.STRATEGY_RGBA`), with a legend."""
    import imageio.v3 as iio

    from .decorations import (
        EXECUTED_WIDTH,
        PLANNED_RGBA,
        PLANNED_WIDTH,
        STRATEGY_RGBA,
        Polyline,
        frustum_polylines,
    )
    from .drawing import put_text
    from .simulation import ExternalView

    deco = [*frustum_polylines(views.T_world_initial, scene.camera.intrinsics)]
    legend = []
    planned = outcomes.get("planned")
    if planned is not None and planned.tracked_path is not None:
        deco.append(Polyline(planned.tracked_path.positions_in(views.T_world_initial),
                             PLANNED_RGBA, PLANNED_WIDTH))
        legend.append(("planned path", PLANNED_RGBA))
    for label, res in outcomes.items():
        if res.loop is None or not res.loop.frames:
            continue
        rgba = STRATEGY_RGBA[res.record.strategy]
        deco.append(Polyline(res.loop.record["T_world_camera"][:, :3, 3], rgba,
                             EXECUTED_WIDTH))
        legend.append((f"{label} ({_NAMES[res.record.strategy]}): {res.status}", rgba))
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
    iio.imwrite(png, img)


def format_table(rows: list[dict]) -> str:
    """The comparison as a plain-text table."""
    def f(v):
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
    from .figures import image_tracks_figure

    intr = scene.camera.intrinsics
    tracks = {}
    for label, res in outcomes.items():
        if res.loop is None or not res.loop.frames:
            continue
        tracks[f"{label} ({_NAMES[res.record.strategy]}): {res.status}"] = [
            e for e in ellipses_along(scene.targets, res.loop.record["T_world_camera"], intr)
            if e is not None]
    if tracks:
        image_tracks_figure(tracks, intr, scene.targets,
                            f"{scene.name}: planned, classical IBVS, straight path (true "
                            "poses)", png,
                            every=None)
