"""The static HTML reports: every link and image points to a file that exists, and a foreign
index.html is never overwritten."""

from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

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


def test_compare_and_sweep_reports(tmp_path):
    out = tmp_path / "cmp"
    main(["compare", str(SCENES / "quick.toml"), "--out", str(out), "--quiet", "--no-video"])
    assert (out / "paths_3d.png").stat().st_size > 0
    refs = _refs(out / "index.html")
    assert {"planned/index.html", "baseline/index.html", "straight/index.html"} <= set(refs)
    assert _check_all_links(out / "index.html") > 10
    sw = tmp_path / "sw"
    assert main(["sweep", "--n", "1", "--seed", "3", "--resolution", "160x120", "--quiet",
                 "--time-limit", "8", "--out", str(sw), "--figures"]) == 0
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
