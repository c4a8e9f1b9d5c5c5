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
    return rows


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
