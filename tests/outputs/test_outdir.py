"""Output folders (issue 12, items 1-3 and 5): vs-mujoco never deletes what it did not write."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SCENES

from vs_mujoco.cli.main import main
from vs_mujoco.exceptions import OutputError
from vs_mujoco.outputs.outdir import MARKER, FolderLock, OutputFolder, read_marker, write_marker


def _tree(p: Path) -> dict:
    """Every file under p with its bytes (what a user would lose)."""
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()}


@pytest.fixture
def user_dir(tmp_path):
    """A folder of the user's: their scene and a notes file."""
    d = tmp_path / "work"
    d.mkdir()
    shutil.copy(SCENES / "quick.toml", d / "quick.toml")
    (d / "notes.txt").write_text("my notes\n")
    return d


@pytest.mark.parametrize("out", [".", "", "..", "./"])
def test_out_is_the_current_folder_or_above_is_refused(user_dir, monkeypatch, capsys, out):
    """Item 1: `cd somewhere && vs-mujoco render quick.toml --out .` used to delete every
    file there. Now: exit 2, a message saying why, and every file kept."""
    monkeypatch.chdir(user_dir)
    before = _tree(user_dir.parent)
    assert main(["render", "quick.toml", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and ("current folder" in err or "empty" in err), err
    assert _tree(user_dir.parent) == before


def test_out_holding_the_scene_file_is_refused(user_dir, capsys):
    before = _tree(user_dir)
    assert main(["render", str(user_dir / "quick.toml"), "--out", str(user_dir)]) == 2
    assert "holds the scene file" in capsys.readouterr().err
    assert _tree(user_dir) == before
    # an ancestor of the scene's folder as well
    sub = user_dir / "scenes"
    sub.mkdir()
    shutil.copy(SCENES / "quick.toml", sub / "q.toml")
    assert main(["model", str(sub / "q.toml"), "--out", str(user_dir)]) == 2


def test_non_empty_folder_not_written_by_vs_mujoco_is_refused(tmp_path, capsys):
    d = tmp_path / "results"
    d.mkdir()
    (d / "thesis.tex").write_text("x")
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(d)]) == 2
    err = capsys.readouterr().err
    assert "not a vs-mujoco output folder" in err and "thesis.tex" in err
    assert sorted(p.name for p in d.iterdir()) == ["thesis.tex"]


def test_a_file_added_to_an_output_folder_is_never_deleted(tmp_path, capsys):
    """A folder vs-mujoco wrote, to which the user added a file: replacing it is refused."""
    d = tmp_path / "m"
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(d)]) == 0
    (d / "mine.txt").write_text("keep")
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(d)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert (d / "mine.txt").read_text() == "keep"


def test_an_existing_file_as_out_is_refused(tmp_path, capsys):
    f = tmp_path / "out"
    f.write_text("data")
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert f.read_text() == "data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_output_folder_is_marked_and_replaced_only_as_it_was_written(tmp_path):
    d = tmp_path / "m"
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(d)]) == 0
    m = read_marker(d)
    assert m["command"] == "model" and m["entries"] == ["scene.xml"]
    first = (d / "scene.xml").read_text()
    assert main(["model", str(SCENES / "two_circles.toml"), "--out", str(d)]) == 0
    second = (d / "scene.xml").read_text()
    assert second != first and "ring_a" in second
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m"]  # no temporary or lock left


def test_run_replaces_the_previous_run_as_a_whole(tmp_path):
    """Item 3: a run whose estimate or plan fails must not leave an earlier run's
    trajectory.npz, plan.json or video beside its own result.json."""
    out = tmp_path / "scene"
    out.mkdir()
    for n in ("trajectory.npz", "plan.json", "estimate.json", "video.mp4", "result.json"):
        (out / n).write_text("old run")
    write_marker(out, "run")
    assert main(["model", str(SCENES / "infeasible.toml"), "--out", str(out / "model")]) == 0
    assert main(["run", str(SCENES / "infeasible.toml"), "--out", str(out), "--quiet",
                 "--no-video"]) == 1
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "infeasible_plan"
    names = sorted(p.name for p in out.iterdir())
    assert "trajectory.npz" not in names and "video.mp4" not in names, names
    assert "model" in names  # another command's folder is kept
    assert json.loads((out / "plan.json").read_text())["feasible"] is False
    assert set(read_marker(out)["entries"]) == set(names) - {MARKER, "model"}


def test_a_second_writer_is_refused_while_the_first_holds_the_folder(tmp_path, capsys):
    """Item 2: two runs into one --out: the second fails at once and writes nothing."""
    out = tmp_path / "run"
    with FolderLock(out):
        assert main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet",
                     "--no-video"]) == 2
        assert "being written by another vs-mujoco" in capsys.readouterr().err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the lock file is gone too


def test_lock_held_by_another_process_names_its_pid(tmp_path):
    out = tmp_path / "run"
    code = ("import sys, time; from vs_mujoco.outputs.outdir import FolderLock; "
            f"l = FolderLock({str(out)!r}); l.acquire(); print('locked', flush=True); "
            "sys.stdin.read()")
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match=f"pid {p.pid}"):
            OutputFolder(out, "test")
    finally:
        p.kill()
        p.wait()
    # the kernel released the dead process's lock: the folder can be written again
    with OutputFolder(out, "test") as o:
        (o.tmp / "a.txt").write_text("a")
    assert (out / "a.txt").read_text() == "a"


def test_failed_command_leaves_no_temporary_folder(tmp_path):
    """Item 5: an exception inside the block removes the temporary folder and leaves out."""
    out = tmp_path / "o"
    with pytest.raises(RuntimeError), OutputFolder(out, "test") as o:
        (o.tmp / "half.txt").write_text("x")
        raise RuntimeError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_stale_temporary_folder_of_a_killed_run_is_removed(tmp_path):
    """Item 5: a temporary folder left by SIGKILL is removed by the next command writing
    there; a hidden folder of the user's with a similar name is not touched."""
    out = tmp_path / "o"
    stale = tmp_path / ".o.tmp-abc123"
    stale.mkdir()
    write_marker(stale, "run", [], temporary=True)
    mine = tmp_path / ".o.tmp-mine"
    mine.mkdir()
    (mine / "x").write_text("user's")
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(out)]) == 0
    assert not stale.exists()
    assert (mine / "x").read_text() == "user's"


@pytest.fixture
def read_only_folder(tmp_path):
    """An empty folder this process cannot write into. Its mode 0500 stops a user; root writes
    through modes, so as root the folder is made immutable (``chattr +i``: no write, not even
    root's; needs CAP_LINUX_IMMUTABLE and a file system with the attribute) or, failing that, a
    read-only tmpfs is mounted on it (needs CAP_SYS_ADMIN); skipped only where root has
    neither."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o500)
        yield ro
        ro.chmod(0o700)
        return
    ways = [(["chattr", "+i", str(ro)], ["chattr", "-i", str(ro)]),
            (["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], ["umount", str(ro)])]
    for on, off in ways:
        if shutil.which(on[0]) and subprocess.run(on, capture_output=True).returncode == 0:
            try:
                (ro / "probe").mkdir()
            except OSError:
                yield ro
                subprocess.run(off, check=True)
                return
            (ro / "probe").rmdir()
            subprocess.run(off, check=True)
    pytest.skip("root here can neither make a folder immutable nor mount a read-only tmpfs")


def test_read_only_parent_is_refused_before_any_work(read_only_folder, capsys):
    """A parent folder that refuses writes (EACCES, EPERM or EROFS): exit 2 with "cannot
    write", and nothing is left in it."""
    assert main(["model", str(SCENES / "quick.toml"), "--out",
                 str(read_only_folder / "o")]) == 2
    assert "cannot write" in capsys.readouterr().err
    assert list(read_only_folder.iterdir()) == []


def test_unwritable_parent_is_an_output_error(tmp_path, capsys):
    """A parent that is a file (NotADirectoryError before): exit 2, a clear message, and
    nothing left beside it. (Runs as root too, unlike a read-only folder.)"""
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["model", str(SCENES / "quick.toml"), "--out", str(f / "o")]) == 2
    assert "which is a file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_compare_subfolders_are_marked(tmp_path):
    """Outputs inside outputs (compare's planned/ and baseline/) carry markers too, so they
    can be written into again."""
    out = tmp_path / "c"
    assert main(["compare", str(SCENES / "infeasible.toml"), "--out", str(out), "--quiet",
                 "--no-video", "--seed", "3"]) == 1
    for sub in ("planned", "baseline"):
        assert read_marker(out / sub)["command"] == "run"
        # the seed given reached every run (its estimate records the seed it drew with)
        assert json.loads((out / sub / "estimate.json").read_text())["seed"] == 3
    assert json.loads((out / "compare.json").read_text())["seed"] == 3
