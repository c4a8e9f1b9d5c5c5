"""Faults under a sweep: its parent killed with SIGKILL (the workers end within 10 s, the
folder stays whole and unlocked), a kill during a row write (the row is whole or absent), a
torn row on a resume (never read as data), a dead writer's lock (stale)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT

from vs_mujoco.outputs.atomic import is_temporary_file, remove_temporaries
from vs_mujoco.outputs.jsonio import write_json
from vs_mujoco.outputs.outdir import FolderLock, read_marker
from vs_mujoco.studies.tasks import read_row

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _children(pid):
    """The pids whose parent is ``pid`` (live, not zombies)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(d.name))
    return out


def _alive(pid):
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


def _wait_for(cond, timeout):
    """Poll ``cond`` until true or ``timeout`` s; its last value."""
    end = time.monotonic() + timeout
    while not (v := cond()) and time.monotonic() < end:
        time.sleep(0.1)
    return v


def _kill_all(proc, workers):
    """Clean up after a failed test: the parent and any worker left (ours alone)."""
    if proc.poll() is None:
        proc.kill()
    for w in workers or ():
        if _alive(w):
            os.kill(w, signal.SIGKILL)


def _kill_parent_and_wait(proc, workers):
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    return _wait_for(lambda: not any(_alive(w) for w in workers), 10.0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_end_within_10_s_of_a_killed_parent():
    """map_tasks with two busy workers; the parent SIGKILLed: both are gone within 10 s."""
    code = ("import time\nfrom vs_mujoco.studies.tasks import map_tasks\n"
            "print('started', flush=True)\n"
            "for _ in map_tasks(time.sleep, [120, 120], 2):\n    pass\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env=ENV, stdout=subprocess.PIPE)
    workers = []
    try:
        assert _wait_for(lambda: len(_children(proc.pid)) >= 2, 60.0), "no workers started"
        time.sleep(2.0)  # the tasks running
        workers = _children(proc.pid)  # the workers (and multiprocessing's resource tracker)
        assert _kill_parent_and_wait(proc, workers), [w for w in workers if _alive(w)]
    finally:
        _kill_all(proc, workers)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_sweep_killed_with_sigkill_leaves_no_orphan_and_a_whole_folder(tmp_path):
    """`vs-mujoco sweep --jobs 2` SIGKILLed while its workers run: they end within 10 s; the
    folder keeps its marker, every row there is whole, no half file is left beside a run's
    record, and the folder's lock can be taken at once (the resume is not refused)."""
    out = tmp_path / "sw"
    proc = subprocess.Popen([sys.executable, "-m", "vs_mujoco.cli", "sweep", "--n", "2",
                             "--jobs", "2", "--resolution", "160x120", "--time-limit", "3",
                             "--strategy", "ibvs", "--quiet", "--out", str(out)],
                            env=ENV, cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers = []
    try:
        assert _wait_for(lambda: len(_children(proc.pid)) >= 2, 60.0), "no workers started"
        # the workers at work: a scene generated
        _wait_for(lambda: list((out / "scenes").glob("*.toml")) if out.exists() else [], 60.0)
        workers = _children(proc.pid)
        assert _kill_parent_and_wait(proc, workers), [w for w in workers if _alive(w)]
    finally:
        _kill_all(proc, workers)
    assert read_marker(out) is not None
    for row in out.glob("runs/*/row.json"):
        assert read_row(row, list) is not None, row
    for rec in out.glob("runs/*/*/result.json"):
        assert json.loads(rec.read_text())["status"]
    lock = FolderLock(out)
    lock.acquire()
    lock.release()


_WRITER = """
import pathlib, sys, time
from vs_mujoco.outputs.jsonio import write_json

def slow_write_bytes(self, data):  # a slow disk: 64 kB every 20 ms
    print("writing", flush=True)
    with open(self, "wb") as f:
        for i in range(0, len(data), 65536):
            f.write(data[i:i + 65536])
            f.flush()
            time.sleep(0.02)
    return len(data)

pathlib.Path.write_bytes = slow_write_bytes
pathlib.Path.write_text = lambda self, text, *a, **kw: slow_write_bytes(self, text.encode())
row = [{"name": "s%06d" % i, "seed": i, "status": "converged", "final_error_px": 0.1 * i}
       for i in range(20000)]
k = 0
while True:
    row[0]["seed"] = k
    write_json(sys.argv[1], row)
    k += 1
    print("wrote", k, flush=True)
"""


def test_a_kill_during_a_row_write_leaves_the_row_whole(tmp_path):
    """A process rewriting a 1.4 MB row on a slow disk is SIGKILLed in the middle of its
    second write: the row on disk is whole (the first write's complete list); the temporary
    file of the write it was killed in is removed by the next writer of the folder."""
    path = tmp_path / "row.json"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], env=ENV,
                            stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline().strip() for _ in range(3)]
        assert lines == ["writing", "wrote 1", "writing"], lines
        time.sleep(0.15)  # a third of the way into the second write
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    row = read_row(path, list)
    assert row is not None and len(row) == 20000 and row[-1]["name"] == "s019999"
    assert row[0]["seed"] == 0  # the first write's
    remove_temporaries(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["row.json"]


def test_a_torn_row_is_never_read_as_data(tmp_path):
    """A row cut short, empty, or of the wrong type is not a finished task; a whole one is."""
    path = tmp_path / "row.json"
    write_json(path, [{"seed": 1}])
    assert read_row(path, list) == [{"seed": 1}]
    text = path.read_text()
    for torn in (text[: len(text) // 2], "", '{"seed": 1}'):
        path.write_text(torn)
        assert read_row(path, list) is None, torn
    assert read_row(tmp_path / "absent.json", list) is None


def test_temporary_files_of_ours_are_removed_and_nothing_else(tmp_path):
    (tmp_path / ".row.json.abcd_123.tmp").write_text("half")
    (tmp_path / ".video.mp4.zz99aa00.tmp.mp4").write_text("half")
    for name in ("notes.tmp", ".notes.tmp", "row.json", ".row.json.short.tmp"):
        (tmp_path / name).write_text("user")
    assert remove_temporaries(tmp_path) == [".row.json.abcd_123.tmp",
                                            ".video.mp4.zz99aa00.tmp.mp4"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["notes.tmp", ".notes.tmp", "row.json", ".row.json.short.tmp"])
    assert not any(is_temporary_file(p) for p in tmp_path.iterdir())


def test_a_dead_writers_lock_held_by_its_leftover_process_is_stale(tmp_path):
    """The lock file names a dead writer, and a process it left still holds the lock for a
    moment: acquire waits for it and takes the lock (not refused as busy)."""
    folder = tmp_path / "sw"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock_path = tmp_path / ".sw.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import fcntl, os, sys, time\n"
         f"fd = os.open({str(lock_path)!r}, os.O_RDWR | os.O_CREAT)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\n"
         f"os.write(fd, b'{dead.pid}\\n')\n"
         "print('locked', flush=True)\ntime.sleep(2)\n"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        lock = FolderLock(folder)
        lock.acquire()
        assert holder.wait(timeout=10) == 0  # taken once the leftover holder had gone
        lock.release()
    finally:
        if holder.poll() is None:
            holder.kill()
