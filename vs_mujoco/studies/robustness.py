"""The robustness study: which elliptical features servo best under noise,
distortion, latency and miscalibration.

A *condition* is one imperfection at one level (:data:`IMPERFECTIONS`), added to a scene as
written (its own feature noise included, except on the ``feature_noise`` axis, which sets
it). Each (scene, condition, feature set, strategy) is one run of
:func:`vs_mujoco.pipeline.run.run_pipeline`; the study writes, under its folder,

* ``scenes/<scene>/<condition>__<features>.toml``: the scene each run used (replay any run
  with ``vs-mujoco run`` on it; ``--no-plan`` for the classical one),
* ``runs/<scene>/<condition>/<features>/<strategy>.json``: the run's row (written last and
  atomically: a finished run is skipped when the study is run again, so it is resumable, and a
  kill leaves a row complete or absent),
* ``study.json`` (every row, and the aggregate per imperfection, level, feature set and
  strategy: successes with their 95 % Wilson interval, median final pose error, median time
  to converge), ``study.md`` and ``robustness.png`` (one panel per imperfection, one line per
  feature set and strategy).

Success is the sweep's (:func:`vs_mujoco.studies.sweep.run_success`): converged, with every target
kept in the image, no sphere images touching and the joints inside their limits on every
frame.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.outputs.atomic import remove_temporaries, write_text
from vs_mujoco.outputs.jsonio import write_json
from vs_mujoco.scene.fields import toml_value
from vs_mujoco.servo.records import Tracking

__all__ = ["FEATURE_CHOICES", "IMPERFECTIONS", "STRATEGIES", "Condition", "RunTask", "conditions",
           "headline_markdown", "run_task", "scene_variant", "summarise", "study_figure",
           "study_markdown"]

#: the feature sets compared: name -> the [features] table
FEATURE_CHOICES: dict[str, dict[str, str]] = {
    "paper": {"circle": "extremes", "sphere": "inv_m00"},
    "moments": {"circle": "moments", "sphere": "moments"},
}
#: (label, strategy of run_pipeline)
STRATEGIES = (("planned", "planned"), ("classical", "ibvs"))


def _hand_eye(deg: float) -> dict:
    """A hand-eye error of ``deg`` degrees about the (1, 1, 1) axis, with 1 mm of
    translation along x per degree."""
    r = np.deg2rad(deg) * np.ones(3) / np.sqrt(3.0)
    return {"hand_eye_error": {"rotation_vector": [float(v) for v in r],
                               "translation": [1e-3 * deg, 0.0, 0.0]}}


#: imperfection -> (unit, levels (the first is none), levels of --quick, the [camera] fields
#: of a level). Distortion: k1 alone (barrel); on the quick scene's 88 x 75 deg camera
#: k1 = -0.06 moves the image corners by 19 px, and below about -0.09 the model folds over
#: within the image (refused by the loader).
IMPERFECTIONS: dict[str, tuple[str, tuple[float, ...], tuple[float, ...],
                               Callable[[float], dict]]] = {
    "feature_noise": ("px (uniform half-width)", (0.0, 1.0, 2.0, 4.0), (0.0, 2.0),
                      lambda v: {"feature_noise_px": v}),
    "image_noise": ("grey levels (std)", (0.0, 3.0, 6.0, 10.0), (0.0, 10.0),
                    lambda v: {"image_noise_sigma": v}),
    "blur": ("px (std)", (0.0, 0.5, 1.0, 1.5), (0.0, 1.0),
             lambda v: {"blur_px": v}),
    "distortion_known": ("k1 (estimated exactly)", (0.0, -0.03, -0.06, -0.08), (0.0, -0.06),
                         lambda v: {"distortion": [v, 0.0, 0.0, 0.0, 0.0]}),
    "distortion_ignored": ("k1 (estimate 0)", (0.0, -0.01, -0.03, -0.06), (0.0, -0.03),
                           lambda v: {"distortion": [v, 0.0, 0.0, 0.0, 0.0],
                                      "distortion_estimate": [0.0] * 5}),
    "latency": ("frames", (0.0, 2.0, 4.0, 8.0), (0.0, 4.0),
                lambda v: {"latency_frames": int(v)}),
    "drops": ("probability", (0.0, 0.2, 0.4, 0.6), (0.0, 0.4),
              lambda v: {"drop_probability": v}),
    "hand_eye": ("deg (and 1 mm per deg)", (0.0, 2.0, 5.0, 10.0), (0.0, 5.0), _hand_eye),
    # a remedy rather than an imperfection: the desired view averaged over more images
    "desired_frames": ("images averaged", (1.0, 4.0, 16.0), (1.0, 8.0),
                       lambda v: {"desired_frames": int(v)}),
}


def _as_written(name: str) -> float | None:
    """The level of an axis that is the scene as written (the shared baseline), or None for
    feature noise, whose every level sets the scene's own."""
    return None if name == "feature_noise" else IMPERFECTIONS[name][1][0]


@dataclass(frozen=True)
class Condition:
    """One imperfection at one level (its first level: the scene as written)."""

    imperfection: str
    level: float

    @property
    def name(self) -> str:
        return f"{self.imperfection}={self.level:g}"

    def camera_fields(self) -> dict:
        """The [camera] fields that set it (none at the level of the scene as written)."""
        if self.imperfection == "none" or self.level == _as_written(self.imperfection):
            return {}
        return IMPERFECTIONS[self.imperfection][3](self.level)


def conditions(quick: bool = False, only: list[str] | None = None) -> list[Condition]:
    """Every condition of the study: one shared baseline (``none``: the scene as written),
    then each imperfection at its other levels (feature noise at all of its levels)."""
    out = [Condition("none", 0.0)]
    for name, (_, levels, quick_levels, _) in IMPERFECTIONS.items():
        if only and name not in only:
            continue
        for v in quick_levels if quick else levels:
            if v != _as_written(name):
                out.append(Condition(name, v))
    return out


def scene_variant(text: str, camera: dict, features: dict[str, str]) -> str:
    """A scene file's text with fields set in its [camera] table and a [features] table
    added (none when ``features`` is empty; the base scenes have none of these fields).

    Raises:
        InvalidArgumentError: the text has no [camera] table, already sets one of the
            ``camera`` fields (other than ``feature_noise_px``, which is replaced), or already
            has a [features] table.
    """
    lines = text.splitlines()
    try:
        i = next(k for k, ln in enumerate(lines) if ln.strip() == "[camera]")
    except StopIteration:
        raise InvalidArgumentError("scene_variant: the scene text has no [camera] table; add "
                                   "one (the study sets its fields there)") from None
    keys = {ln.split("=")[0].strip() for ln in lines[i + 1:] if "=" in ln}
    if any(k in keys for k in camera if k != "feature_noise_px"):
        raise InvalidArgumentError(f"scene_variant: the scene already sets one of "
                                   f"{sorted(camera)}; remove it from the scene file (the "
                                   "study sets it)")
    if camera.get("feature_noise_px") is not None:  # replace the scene's own
        lines = [ln for ln in lines if ln.split("=")[0].strip() != "feature_noise_px"]
        i = next(k for k, ln in enumerate(lines) if ln.strip() == "[camera]")
    new = [f"{k} = {toml_value(v)}" for k, v in camera.items()]
    lines = lines[:i + 1] + new + lines[i + 1:]
    if any(ln.strip() == "[features]" for ln in lines):
        raise InvalidArgumentError("scene_variant: the scene already has a [features] table; "
                                   "remove it from the scene file (the study sets the "
                                   "features)")
    if features:
        lines += ["", "[features]"] + [f"{k} = {toml_value(v)}" for k, v in features.items()]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class RunTask:
    """One run of the study."""

    out: str
    scene: str  # name
    scene_text: str
    condition: Condition
    features: str
    strategy: str  # label of STRATEGIES


def _row_path(t: RunTask) -> Path:
    return (Path(t.out) / "runs" / t.scene / t.condition.name / t.features
            / f"{t.strategy}.json")


def run_task(t: RunTask) -> dict:
    """Run one cell (or read its row back if it is finished) and return its row."""
    from vs_mujoco.pipeline.run import run_pipeline
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.studies.sweep import run_success, stop_if_interrupted
    from vs_mujoco.studies.tasks import read_row

    done = _row_path(t)
    finished = read_row(done, dict)
    if finished is not None:
        return finished
    remove_temporaries(done.parent)  # a killed attempt's half row
    sdir = Path(t.out) / "scenes" / t.scene
    sdir.mkdir(parents=True, exist_ok=True)
    path = sdir / f"{t.condition.name}__{t.features}.toml"
    if not path.is_file():
        write_text(path, scene_variant(t.scene_text, t.condition.camera_fields(),
                                      FEATURE_CHOICES[t.features]))
    scene = load_scene(path)
    r = run_pipeline(scene, strategy=dict(STRATEGIES)[t.strategy]).record
    stop_if_interrupted(r)  # not a result: no row, the rerun runs it again
    ok, why = run_success(r)
    pe = r.final_pose_error
    row = {"scene": t.scene, "imperfection": t.condition.imperfection,
           "level": t.condition.level, "features": t.features, "strategy": t.strategy,
           "status": str(r.status), "success": ok, "failure": why,
           "pose_error_m": pe.translation_m if pe else None,
           "pose_error_deg": pe.rotation_deg if pe else None,
           "time_to_converge_s": (r.tracking or Tracking()).time_to_converge_s if ok else None,
           "final_error_px": r.final_error_px, "frames": r.frames,
           "scene_file": str(path.relative_to(Path(t.out)))}
    done.parent.mkdir(parents=True, exist_ok=True)
    write_json(done, row)
    return json.loads(done.read_text())


def run_tasks(tasks: list[RunTask], jobs: int, on_done: Callable[[dict], None] | None = None
              ) -> list[dict]:
    """Every task, in ``jobs`` spawned processes (:func:`vs_mujoco.studies.sweep.map_tasks`), with
    ``on_done`` called on each row as it comes."""
    from vs_mujoco.studies.tasks import map_tasks

    rows: list[dict] = []
    for row in map_tasks(run_task, tasks, jobs):
        rows.append(row)
        if on_done:
            on_done(row)
    return rows


def summarise(rows: list[dict]) -> dict:
    """Per imperfection, level, feature set and strategy: runs, successes, the 95 % Wilson
    interval, failures by cause, median pose error (successful runs) and median time to
    converge. The baseline (``none``) is the first level of every imperfection but feature
    noise."""
    from vs_mujoco.studies.sweep import outcomes, wilson_interval

    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["imperfection"], r["level"], r["features"], r["strategy"]),
                         []).append(r)
    out: dict[str, Any] = {}
    for name, (unit, _, _, _) in IMPERFECTIONS.items():
        base = _as_written(name)
        levels = sorted({lv for (im, lv, _, _) in cells if im == name}
                        | ({base} if base is not None else set()), key=abs)
        entry: dict[str, Any] = {"unit": unit, "levels": levels, "series": {}}
        for fs in FEATURE_CHOICES:
            for st, _ in STRATEGIES:
                pts = []
                for lv in levels:
                    rs = (cells.get(("none", 0.0, fs, st), []) if lv == base
                          else cells.get((name, lv, fs, st), []))
                    if not rs:
                        continue
                    ok, causes, med = outcomes(rs)
                    pts.append({"level": lv, "runs": len(rs), "success": len(ok),
                                "success_rate": len(ok) / len(rs),
                                "interval_95": list(wilson_interval(len(ok), len(rs))),
                                "failures": causes,
                                "median_pose_error_m": med("pose_error_m"),
                                "median_pose_error_deg": med("pose_error_deg"),
                                "median_time_to_converge_s": med("time_to_converge_s")})
                entry["series"][f"{fs}/{st}"] = pts
        out[name] = entry
    return out


def headline_markdown(summary: dict) -> str:
    """One row per imperfection and level, one column per feature set and strategy: the
    successes out of the runs and the median final pose error of the successful ones."""
    keys = [f"{fs}/{st}" for st, _ in STRATEGIES for fs in FEATURE_CHOICES]
    lines = ["| imperfection | level | " + " | ".join(keys) + " |",
             "|---|---|" + "---|" * len(keys)]
    for name, e in summary.items():
        for lv in e["levels"]:
            cells = []
            for key in keys:
                p = next((p for p in e["series"].get(key, []) if p["level"] == lv), None)
                if p is None:
                    cells.append("-")
                    continue
                pe = p["median_pose_error_m"]
                cells.append(f"{p['success']}/{p['runs']}" + ("" if pe is None else
                                                             f", {1000 * pe:.1f} mm"))
            lines.append(f"| {name} ({e['unit']}) | {lv:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def study_markdown(summary: dict, scenes: list[str]) -> str:
    """The aggregate as markdown: one table per imperfection."""
    def f(v: float | None, fmt: str) -> str:
        return "-" if v is None else fmt.format(v)

    lines = [f"Scenes ({len(scenes)}): {', '.join(scenes)}", "",
             "Successes / runs and the median final pose error of the successful runs:", "",
             headline_markdown(summary), ""]
    for name, e in summary.items():
        lines += [f"### {name} ({e['unit']})", "",
                  "| level | features / strategy | success (95 % interval) | failures | median "
                  "pose error | median time to converge |", "|---|---|---|---|---|---|"]
        for lv in e["levels"]:
            for key, pts in e["series"].items():
                for p in pts:
                    if p["level"] != lv:
                        continue
                    lo, hi = p["interval_95"]
                    causes = ", ".join(f"{k} {v}" for k, v in sorted(p["failures"].items()))
                    pe = p["median_pose_error_m"]
                    lines.append(
                        f"| {lv:g} | {key} | {p['success']}/{p['runs']} ({100 * lo:.0f}-"
                        f"{100 * hi:.0f} %) | {causes or '-'} | "
                        f"{f(None if pe is None else 1000 * pe, '{:.1f} mm')}, "
                        f"{f(p['median_pose_error_deg'], '{:.2f} deg')} | "
                        f"{f(p['median_time_to_converge_s'], '{:.2f} s')} |")
        lines.append("")
    return "\n".join(lines)


def study_figure(summary: dict, png: Path, title: str) -> Path:
    """One column per imperfection: success rate (95 % Wilson interval) on top, median final
    pose error [mm] of the successful runs below; one line per feature set and strategy (set
    a little apart in x, so that equal values stay visible)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

    fig, axes = plt.subplots(2, len(names), figsize=(2.6 * len(names) + 1.0, 5.6),
                             squeeze=False, sharey="row")
    styles = {"paper/planned": ("C0", "-", "o"), "paper/classical": ("C0", "--", "s"),
              "moments/planned": ("C3", "-", "o"), "moments/classical": ("C3", "--", "s")}
    for j, name in enumerate(names):
        e = summary[name]
        top, bot = axes[0, j], axes[1, j]
        span = max(e["levels"]) - min(e["levels"]) if e["levels"] else 1.0
        for k, (key, pts) in enumerate(e["series"].items()):
            if not pts:
                continue
            c, ls, mk = styles.get(key, ("k", "-", "."))
            # the series side by side (equal rates would hide one another)
            dx = (k - 1.5) * 0.015 * (span or 1.0)
            # distortion: the barrel's strength -k1, growing to the right like the others
            x = np.array([p["level"] for p in pts]) * (-1 if name.startswith("distortion")
                                                        else 1) + dx
            y = np.array([100 * p["success_rate"] for p in pts])
            lo = np.array([100 * p["interval_95"][0] for p in pts])
            hi = np.array([100 * p["interval_95"][1] for p in pts])
            top.errorbar(x, y, yerr=[y - lo, hi - y], color=c, ls=ls, marker=mk, ms=4,
                         capsize=2, lw=1.2, label=key)
            pe = [np.nan if p["median_pose_error_m"] is None else 1000 * p["median_pose_error_m"]
                  for p in pts]
            bot.plot(x, pe, color=c, ls=ls, marker=mk, ms=4, lw=1.2, label=key)
        top.set_title(name.replace("_", " "), fontsize=9)
        top.set_ylim(-5, 105)
        top.grid(alpha=0.3)
        bot.set_yscale("log")
        bot.grid(alpha=0.3, which="both")
        bot.set_xlabel(("-" + e["unit"]) if name.startswith("distortion") else e["unit"],
                       fontsize=8)
        bot.yaxis.set_major_locator(FixedLocator([0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100,
                                                  200, 500, 1000]))
        bot.yaxis.set_major_formatter(ScalarFormatter())
        bot.yaxis.set_minor_formatter(NullFormatter())
        if j == 0:
            top.set_ylabel("success [%] (95 % interval)", fontsize=8)
            bot.set_ylabel("median final pose error [mm]", fontsize=8)
        for ax in (top, bot):
            ax.tick_params(labelsize=7)
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    from vs_mujoco.outputs.figures import save_figure

    return save_figure(fig, Path(png), dpi=110, tight=False)
