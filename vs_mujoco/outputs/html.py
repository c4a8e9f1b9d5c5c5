"""Static HTML reports of output folders (``vs-mujoco report OUT_DIR``): ``index.html``,
opened from the file system, no server, every link relative.

A folder is reported by what it holds: a run (``result.json``: the result table, the
video, every figure, links to the JSON and NPZ files), a comparison (``compare.json``: its
table and figure, and each strategy's run report) or a sweep (``summary.json`` and
``sweep.csv``: success by strategy with 95 % intervals, the figure, one row per scene with
links to its runs' reports). ``run``, ``compare`` and ``sweep`` write theirs when they end.

An ``index.html`` that this module did not write (it carries :data:`GENERATOR` in a meta
tag) is never overwritten.
"""

from __future__ import annotations

import csv
import json
from html import escape
from pathlib import Path
from urllib.parse import quote

from vs_mujoco import __version__
from vs_mujoco.exceptions import OutputError
from vs_mujoco.outputs.atomic import write_text
from vs_mujoco.outputs.outdir import add_marker_entry

__all__ = ["GENERATOR", "folder_kind", "write_report"]

GENERATOR = "vs-mujoco report"
INDEX = "index.html"
_STYLE = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;
text-align:left;font-size:90%}th{background:#eee}img{max-width:100%;border:1px solid #ddd}
figure{margin:1em 0}figcaption{font-size:90%;color:#555}.bad{color:#b00}.good{color:#070}
video{max-width:100%}code{background:#f4f4f4;padding:0 3px}"""


def folder_kind(folder: Path) -> str | None:
    """``"run"``, ``"compare"``, ``"sweep"`` or None (nothing to report) by the files."""
    folder = Path(folder)
    if (folder / "compare.json").is_file():
        return "compare"
    if (folder / "summary.json").is_file() and (folder / "sweep.csv").is_file():
        return "sweep"
    if (folder / "result.json").is_file():
        return "run"
    return None


def write_report(folder: str | Path) -> Path:
    """Write ``folder/index.html`` (and those of the runs it holds); returns its path.

    Raises:
        OutputError: the folder holds no run, comparison or sweep, or it has an
            ``index.html`` that vs-mujoco did not write.
    """
    folder = Path(folder)
    kind = folder_kind(folder)
    if kind is None:
        raise OutputError(f"{folder}: no result.json, compare.json or summary.json + sweep.csv "
                          "here; give the folder of a run, a compare or a sweep")
    page = {"run": _run_page, "compare": _compare_page, "sweep": _sweep_page}[kind](folder)
    return _write(folder, page)


def _write(folder: Path, html: str) -> Path:
    path = folder / INDEX
    if path.exists() and f'content="{GENERATOR}' not in path.read_text(errors="replace")[:2000]:
        raise OutputError(f"{path} exists and was not written by vs-mujoco: it is not "
                          "overwritten; move it away to get the report")
    write_text(path, html)  # aside, then renamed: a user's file is never touched
    add_marker_entry(folder, INDEX)  # a resumed sweep knows it as ours
    return path


def _doc(title: str, body: list[str]) -> str:
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='generator' content=\"{GENERATOR} {escape(__version__)}\">"
            f"<title>{escape(title)}</title><style>{_STYLE}</style></head><body>"
            f"<h1>{escape(title)}</h1>\n" + "\n".join(body) + "\n</body></html>\n")


def _href(rel: str) -> str:
    return quote(rel)


def _link(rel: str, text: str | None = None) -> str:
    return f"<a href='{_href(rel)}'>{escape(text or rel)}</a>"


def _table(header: list[str], rows: list[list[str]]) -> str:
    """Cells are HTML already (escape text before)."""
    h = "".join(f"<th>{escape(c)}</th>" for c in header)
    b = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{b}</table>"


def _fmt(v: object, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return escape(f"{v:.{digits}g}")
    return escape(str(v))


def _unit(v: object, unit: str) -> str:
    return "-" if v is None else f"{_fmt(v)} {escape(unit)}"


def _status(s: str | None) -> str:
    cls = "good" if s == "converged" else "bad"
    return f"<span class='{cls}'>{escape(str(s))}</span>"


def _run_page(folder: Path, title: str | None = None) -> str:
    r = json.loads((folder / "result.json").read_text())
    pe = r.get("final_pose_error") or {}
    m = r.get("min_margins") or {}
    tr = r.get("tracking") or {}

    def cm(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.2f} cm ({x:.4f} m)"

    rows = [["status", _status(r.get("status"))],
            ["message", escape(r.get("message") or "")],
            ["scene", escape(f"{r.get('scene')} ({r.get('scene_file')})")],
            ["strategy, seed", escape(f"{r.get('strategy')}, {r.get('seed')}")],
            ["frames, simulated time", escape(f"{r.get('frames')}, "
                                              f"{_fmt(r.get('simulated_time_s'))} s")],
            ["final error", _unit(r.get("final_error_px"), "px")],
            ["final pose error", escape(f"{cm(pe.get('translation_m'))}, " + (
                "-" if pe.get("rotation_rad") is None else
                f"{pe['rotation_rad'] * 57.29577951308232:.2f} deg"))],
            ["time to converge", _unit(tr.get("time_to_converge_s"), "s")],
            ["executed path", escape(cm(r.get("executed_path_length_m")))],
            ["smallest FOV margin", _unit(m.get("fov_px"), "px")],
            ["smallest occlusion gap", _unit(m.get("occlusion_gap_px"), "px")],
            ["largest distance from the tracked path", escape(cm(tr.get("max_deviation_m")))]]
    body = [_table(["quantity", "value"], rows)]
    if r.get("warnings"):
        body.append("<h2>Warnings</h2><ul>" + "".join(f"<li>{escape(w)}</li>"
                                                     for w in r["warnings"]) + "</ul>")
    if (folder / "video.mp4").is_file():
        body.append("<h2>Video</h2><video controls src='video.mp4'></video><p>"
                    + _link("video.mp4") + "</p>")
    figs = sorted((folder / "figures").glob("*.png")) if (folder / "figures").is_dir() else []
    if figs:
        body.append("<h2>Figures</h2>")
        body += [f"<figure><img src='{_href('figures/' + f.name)}' alt='{escape(f.stem)}'>"
                 f"<figcaption>{escape(f.name)}</figcaption></figure>" for f in figs]
    files = [n for n in ("result.json", "estimate.json", "plan.json", "trajectory.npz",
                         "scene.toml") if (folder / n).is_file()]
    body.append("<h2>Files</h2><ul>" + "".join(f"<li>{_link(n)}</li>" for n in files)
                + "</ul><p>trajectory.npz: <code>numpy.load</code>; its fields are listed in "
                "the documentation (docs/guide/outputs.md).</p>")
    return _doc(title or f"{r.get('scene')}: {r.get('strategy')} run", body)


def _compare_page(folder: Path) -> str:
    c = json.loads((folder / "compare.json").read_text())
    cols = ["run", "status", "final_error_px", "min_fov_px", "min_occlusion_gap_px",
            "time_to_converge_s", "path_length_m", "max_deviation_m"]
    rows = []
    for row in c["rows"]:
        sub = folder / row["run"]
        cell = row["run"]
        if folder_kind(sub) == "run":
            _write(sub, _run_page(sub))
            cell = _link(f"{row['run']}/{INDEX}", row["run"])
        else:
            cell = escape(cell)
        rows.append([cell, _status(row["status"])] + [_fmt(row.get(k)) for k in cols[2:]])
    seed = "the scene's" if c.get("seed") is None else c["seed"]
    body = [f"<p>seed {escape(str(seed))}; path lengths: "
            f"{escape(c.get('path_length', ''))}.</p>", _table(cols, rows)]
    for name in ("compare.png", "paths_3d.png"):
        if (folder / name).is_file():
            body.append(f"<figure><img src='{_href(name)}' alt='{name}'><figcaption>{name}"
                        "</figcaption></figure>")
    body.append("<ul><li>" + _link("compare.json") + "</li></ul>")
    return _doc(f"{c.get('scene')}: planned, classical IBVS and straight path", body)


def _sweep_page(folder: Path) -> str:
    s = json.loads((folder / "summary.json").read_text())
    head = ["strategy", "successes / runs", "95 % interval", "failures",
            "median time to converge [s]", "median pose error [cm]"]
    rows = []
    for name, r in s["runs"].items():
        ci = r.get("success_interval_95")
        fails = ", ".join(f"{k} {v}" for k, v in (r.get("failures") or {}).items()) or "-"
        pe = r.get("median_pose_error_m")
        rows.append([escape(name), escape(f"{r['success']} / {r['scenes']}"),
                     "-" if not ci else escape(f"{100 * ci[0]:.0f}-{100 * ci[1]:.0f} %"),
                     escape(fails), _fmt(r.get("median_time_to_converge_s")),
                     "-" if pe is None else escape(f"{100 * pe:.2f}")])
    body = [f"<p>{escape(str(s.get('family', 'easy')))} family, {escape(str(s['kind']))}, "
            f"{s['n']} scenes from seed {s['seed']}.</p>", _table(head, rows)]
    if (folder / "success.png").is_file():
        body.append("<figure><img src='success.png' alt='success'><figcaption>success.png"
                    "</figcaption></figure>")
    with open(folder / "sweep.csv", newline="") as f:
        table = list(csv.DictReader(f))
    scenes: dict[str, dict[str, dict]] = {}
    for row in table:
        scenes.setdefault(row.get("name", ""), {})[row.get("run", "")] = row
    strategies = list(s["runs"])
    srows = []
    for scene, runs in sorted(scenes.items()):
        cells = [escape(scene)]
        toml = f"scenes/{scene}.toml"
        cells.append(_link(toml, "scene") if (folder / toml).is_file() else "-")
        for st in strategies:
            found = runs.get(st)
            if found is None:
                cells.append("-")
                continue
            sub = folder / "runs" / scene / st
            if folder_kind(sub) == "run":
                _write(sub, _run_page(sub))
                cells.append(_link(f"runs/{scene}/{st}/{INDEX}", found.get("status", "?")))
            else:
                cells.append(escape(found.get("status", "?")))
        srows.append(cells)
    body += ["<h2>Scenes</h2>", _table(["scene", "file", *strategies], srows),
             "<ul><li>" + _link("summary.json") + "</li><li>" + _link("summary.md")
             + "</li><li>" + _link("sweep.csv") + "</li></ul>"]
    return _doc(f"sweep: {s.get('family', 'easy')} {s['kind']}", body)
