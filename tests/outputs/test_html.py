"""The static HTML reports: every link and image points to a file that exists, and a foreign
index.html is never overwritten."""

import csv
import json
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from brute_force import wilson_bounds
from conftest import SCENES

from vs_mujoco.cli.main import main
from vs_mujoco.outputs.html import GENERATOR
from vs_mujoco.outputs.outdir import read_marker


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs: list[str] = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src") and v:
                self.refs.append(v)


def _refs(index: Path) -> list[str]:
    p = _Links()
    p.feed(index.read_text())
    return p.refs


def _check_all_links(index: Path, seen=None) -> int:
    """Every relative href/src of ``index`` (and of the reports it links) exists; returns
    the number of links followed."""
    seen = set() if seen is None else seen
    n = 0
    for ref in _refs(index):
        assert "://" not in ref, ref  # static: nothing outside the folder
        target = (index.parent / unquote(ref)).resolve()
        assert target.is_file(), f"{index}: {ref}"
        n += 1
        if target.name == "index.html" and target not in seen:
            seen.add(target)
            n += _check_all_links(target, seen)
    return n


def test_run_report(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet"]) == 0
    index = out / "index.html"
    text = index.read_text()
    assert GENERATOR in text and "converged" in text
    refs = _refs(index)
    assert "video.mp4" in refs and "result.json" in refs and "trajectory.npz" in refs
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figures and all(f"figures/{f}" in refs for f in figures)
    assert _check_all_links(index) >= len(figures) + 4



def _check_compare_figures(out: Path, fig) -> None:
    """compare.png read back from its artists: one panel per run, titled with the status of
    compare.json's row; each target's centroid track starts at its analytic image in the
    initial view (true K) and ends at its image from the run's last recorded camera pose
    (trajectory.npz). paths_3d.png's pixels: the classical IBVS and straight traces, the
    planned path (orange) and the planned run's trace unless a later, thicker trace covers
    them, in their unlit colours, beside the initial view's frustum."""
    import imageio.v3 as iio

    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.decorations import FRUSTUM_RGBA, PLANNED_RGBA, STRATEGY_RGBA

    scene = load_scene(SCENES / "quick.toml")
    rows = json.loads((out / "compare.json").read_text())["rows"]
    titles = [ax.get_title() for ax in fig.axes]
    assert len(titles) == len(rows) == 3
    for ax, row in zip(fig.axes, rows, strict=True):
        assert ax.get_title().startswith(row["run"] + " (") and \
            ax.get_title().endswith(": " + row["status"])
        T = np.load(out / row["run"] / "trajectory.npz")["T_world_camera"]
        tracks = {ln.get_label(): np.column_stack(ln.get_data()) for ln in ax.get_lines()
                  if ln.get_linestyle() == ":"}
        assert set(tracks) == {t.name for t in scene.targets}
        for pose, end in ((T[0], 0), (T[-1], -1)):
            for t, p in zip(scene.targets, project_targets(scene.targets, pose), strict=True):
                e = p.ellipse.to_pixels(scene.camera.intrinsics)
                np.testing.assert_allclose(tracks[t.name][end], [e.xc, e.yc], atol=1e-6)
    img = iio.imread(out / "paths_3d.png")[130:, :, :3].astype(int)  # below the legend

    def where(rgba):
        m = np.all(np.abs(img - np.round(255 * np.array(rgba[:3]))) <= 2, axis=-1)
        return np.argwhere(m)

    frustum = where(FRUSTUM_RGBA)
    assert len(frustum) > 100
    lo, hi = frustum.min(axis=0) - 20, frustum.max(axis=0) + 20
    # a trace drawn inside a later, thicker one is hidden: the planned path when the plan is
    # the straight line (b = d = 0), the planned run's trace when it equals the straight run's
    plan = json.loads((out / "planned" / "plan.json").read_text())
    traces = {r: np.load(out / r / "trajectory.npz")["T_world_camera"][:, :3, 3]
              for r in ("planned", "straight")}
    colours = [STRATEGY_RGBA["ibvs"], STRATEGY_RGBA["straight"]]
    if np.any(plan["b"]) or np.any(plan["d"]):
        colours.append(PLANNED_RGBA)
    if (traces["planned"].shape != traces["straight"].shape
            or np.max(np.abs(traces["planned"] - traces["straight"])) > 1e-3):
        colours.append(STRATEGY_RGBA["planned"])
    for rgba in colours:
        px = where(rgba)
        assert len(px) >= 5 and np.all((px >= lo) & (px <= hi)), (rgba, len(px))


def _check_success_bars(sw: Path, fig) -> None:
    """success.png read back from its artists: per strategy one bar, 100 x its share of
    converged runs in sweep.csv, with the Wilson interval of that count as its error bar."""
    with open(sw / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    (ax,) = fig.axes
    names = {"planned": "planned", "classical IBVS": "baseline", "straight path": "straight"}
    bars = {names[c.get_label()]: c for c in ax.containers if hasattr(c, "patches")}
    assert set(bars) == {"planned", "baseline", "straight"}
    for run, c in bars.items():
        ok = [r["status"] == "converged" for r in rows if r["run"] == run]
        (bar,) = c.patches
        assert bar.get_height() == pytest.approx(100 * sum(ok) / len(ok))
        ((seg,),) = (coll.get_segments() for coll in c.errorbar.lines[2])
        np.testing.assert_allclose(np.sort(seg[:, 1]),
                                   [100 * v for v in wilson_bounds(sum(ok), len(ok))],
                                   atol=1e-9)


def test_compare_and_sweep_reports(tmp_path, saved_figures):
    """compare's pages, figures and exit code (0: the planned run converged; 1 on a scene
    whose time limit, 0.3 s, ends it first: its plan is refused, the arm not settling in
    time), and a one-scene sweep's, whose three runs of seed 3 converge: success.png's bars
    are 100 % each, with the Wilson interval of 1 in 1 (20.65-100 %). (Bars of other
    heights: tests/outputs/test_figures.py.)"""
    out = tmp_path / "cmp"
    assert main(["compare", str(SCENES / "quick.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 0
    assert json.loads((out / "compare.json").read_text())["rows"][0]["status"] == "converged"
    _check_compare_figures(out, saved_figures["compare.png"])
    refs = _refs(out / "index.html")
    assert {"planned/index.html", "baseline/index.html", "straight/index.html"} <= set(refs)
    assert _check_all_links(out / "index.html") > 10
    short = tmp_path / "short.toml"
    short.write_text((SCENES / "quick.toml").read_text().replace("time_limit = 20.0",
                                                                 "time_limit = 0.3"))
    assert main(["compare", str(short), "--out", str(tmp_path / "cmp_short"), "--quiet",
                 "--no-video", "--strategy", "planned"]) == 1
    sw = tmp_path / "sw"
    assert main(["sweep", "--n", "1", "--seed", "3", "--resolution", "160x120", "--quiet",
                 "--time-limit", "8", "--out", str(sw), "--figures"]) == 0
    _check_success_bars(sw, saved_figures["success.png"])
    refs = _refs(sw / "index.html")
    assert "success.png" in refs and "sweep.csv" in refs
    assert any(r.startswith("runs/") and r.endswith("/planned/index.html") for r in refs)
    assert _check_all_links(sw / "index.html") > 5
    # --figures: each run's figures, linked from its page
    for run in sw.glob("runs/*/*/"):
        figs = sorted(p.name for p in (run / "figures").glob("*.png"))
        assert "servo_image.png" in figs and "vvs_pose.png" in figs, run
        assert all(f"figures/{f}" in _refs(run / "index.html") for f in figs)
    # the sweep resumes in its own folder: its index.html is not taken for a user's file
    # (it was, and `vs-mujoco sweep` then `scripts/hard_scenes.py` on that folder refused it)
    assert main(["sweep", "--n", "1", "--seed", "3", "--resolution", "160x120", "--quiet",
                 "--time-limit", "8", "--out", str(sw)]) == 0
    assert "index.html" in read_marker(sw)["entries"]


def test_a_foreign_index_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 0
    (out / "index.html").write_text("<html>mine</html>")
    assert main(["report", str(out)]) == 2
    assert (out / "index.html").read_text() == "<html>mine</html>"
    assert "not written by vs-mujoco" in capsys.readouterr().err
    (out / "index.html").unlink()
    (out / "index.html.tmp").write_text("mine too")  # a name a careless writer would use
    assert main(["report", str(out)]) == 0 and (out / "index.html").is_file()
    assert (out / "index.html.tmp").read_text() == "mine too"
    assert not [p.name for p in out.iterdir() if p.name.startswith(".index.html")]


def test_report_of_a_folder_without_results(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "no result.json" in capsys.readouterr().err


def test_report_opens_without_a_server(tmp_path):
    """No script, no remote resource: a plain file the browser opens."""
    out = tmp_path / "run"
    main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet", "--no-video"])
    text = (out / "index.html").read_text()
    assert "<script" not in text and "http://" not in text and "https://" not in text
