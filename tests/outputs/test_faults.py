"""Fault injection into a run's outputs (as SQLite tests its I/O): a full disk at each output
in turn, a video that fails mid-run, a record that cannot be written; each leaves the run's
record and complete files only."""

import errno
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.cli.main import main
from vs_mujoco.exceptions import StorageError
from vs_mujoco.outputs import atomic
from vs_mujoco.outputs.run_folder import PENDING_MESSAGE, run_scene, write_outputs
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.views import resolve_views

#: the outputs of a run in the order write_outputs writes them (after result.json)
ORDER = ("estimate.json", "plan.json", "trajectory.npz", "figures/vvs_pose.png")
TEMPORARY = re.compile(r"^\.(?P<target>.+)\.[a-z0-9_]{8}\.tmp(\.\w+)?$")


@pytest.fixture(scope="module")
def quick():
    """The quick scene, its views and one run of it in memory (no files)."""
    scene = load_scene(SCENES / "quick.toml")
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    return scene, kin, views, run_pipeline(scene, kin=kin, views=views)


def _full_disk_at(monkeypatch, target):
    """ENOSPC when a temporary file of ``target`` (a file name) is flushed to the disk."""
    real = atomic.sync_file

    def sync(path):
        m = TEMPORARY.match(Path(path).name)
        if m and m["target"] == target:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path)

    monkeypatch.setattr(atomic, "sync_file", sync)


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*") if p.is_file())


def _complete(path):
    """Read a file back as its format (raises if it is not whole)."""
    if path.suffix == ".json":
        return json.loads(path.read_text())
    if path.suffix == ".npz":
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    import imageio.v3 as iio

    return iio.imread(path)


@pytest.mark.parametrize("target", ORDER)
def test_a_full_disk_at_each_output_in_turn(quick, tmp_path, monkeypatch, target):
    """The output that meets ENOSPC is absent (no half file, no temporary file), every other
    output is complete, and result.json (on disk and returned) says error, stage output, with
    the file, the device's message and the free space, and how the run itself ended."""
    scene, _, views, result = quick
    (tmp_path / "figures").mkdir()
    _full_disk_at(monkeypatch, Path(target).name)
    out = write_outputs(result, scene, views, tmp_path)
    files = _files(tmp_path)
    assert target not in files
    assert not [f for f in files if TEMPORARY.match(Path(f).name)], files
    for other in ORDER:
        if other != target:
            assert other in files, (target, other)
            _complete(tmp_path / other)
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["status"] == out.record.status == "error"
    assert r["stage"] == "output"
    assert r["message"].startswith(f"{target} could not be written: No space left on device (")
    assert " free on /" in r["message"]
    assert r["message"].endswith(f"; the run itself ended {result.record.status}")
    assert r["frames"] == result.record.frames  # the run's own outcome is kept
    assert r["final_error_px"] == pytest.approx(result.record.final_error_px)


def test_a_record_that_cannot_be_written_atomically_is_written_in_place(quick, tmp_path,
                                                                        monkeypatch):
    """The disk too full for a second result.json beside the first: the record still reaches
    the disk, complete, over the old one; no temporary file is left."""
    scene, _, views, result = quick
    (tmp_path / "result.json").write_text(json.dumps({"status": "error", "stage": "output",
                                                      "message": PENDING_MESSAGE}))
    _full_disk_at(monkeypatch, "result.json")
    write_outputs(result, scene, views, tmp_path, figures=False)
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["status"] == result.record.status and r["frames"] == result.record.frames
    assert not [f for f in _files(tmp_path) if TEMPORARY.match(Path(f).name)]


def test_no_disk_for_the_record_raises_and_leaves_the_first_record(quick, tmp_path,
                                                                  monkeypatch):
    """Nothing can be written at all: a StorageError naming result.json and the free space;
    no file but the record written before the run, and no temporary file."""
    scene, _, views, result = quick
    first = {"status": "error", "stage": "output", "message": PENDING_MESSAGE}
    (tmp_path / "result.json").write_text(json.dumps(first))

    def no_space(*a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic, "sync_file", no_space)
    monkeypatch.setattr("vs_mujoco.outputs.run_folder.open", no_space, raising=False)
    with pytest.raises(StorageError, match=r"^result\.json could not be written: No space "
                                           r"left on device \(.* free on /"):
        write_outputs(result, scene, views, tmp_path, figures=False)
    assert _files(tmp_path) == ["result.json"]
    assert json.loads((tmp_path / "result.json").read_text()) == first


def test_a_video_failing_mid_run_never_stops_the_run(quick, tmp_path, monkeypatch):
    """ffmpeg dies with "No space left on device" at frame 5 (as imageio relays it): the loop
    runs to its own end (the same frames as a run without video), video.mp4 and its temporary
    file are gone, the other files are complete, and the record says error, stage output."""
    from vs_mujoco.outputs.video import RunVideo

    scene, kin, views, ref = quick
    real = RunVideo._write

    def write(self, *a, **kw):
        if self.frames >= 5:
            raise OSError("[Errno 32] Broken pipe\n\nFFMPEG STDERR OUTPUT:\n"
                          "av_interleaved_write_frame(): No space left on device")
        real(self, *a, **kw)

    monkeypatch.setattr(RunVideo, "_write", write)
    res = run_scene(scene, kin, views, tmp_path, video=True, progress=False, figures=False)
    rec = res.record
    assert res.loop.status == ref.loop.status and rec.frames == ref.record.frames
    assert rec.status == "error" and rec.stage == "output"
    assert rec.message.startswith("video.mp4 could not be written: No space left on device")
    files = _files(tmp_path)
    assert "video.mp4" not in files
    assert not [f for f in files if TEMPORARY.match(Path(f).name)], files
    for f in ORDER[:3]:
        _complete(tmp_path / f)
    assert json.loads((tmp_path / "result.json").read_text())["message"] == rec.message


def test_the_external_view_failing_drops_the_video_not_the_run(quick, tmp_path, monkeypatch):
    """The external view cannot be rendered (as with a broken mesh cache): a warning naming
    video.mp4 and why, the run ends as it would without video, and no video file is left."""
    from vs_mujoco.sim.simulation import ExternalView

    scene, kin, views, ref = quick

    def broken(self, *a, **kw):
        raise ValueError("Error: at least 4 vertices required")

    monkeypatch.setattr(ExternalView, "render", broken)
    res = run_scene(scene, kin, views, tmp_path, video=True, progress=False, figures=False)
    assert res.record.status == ref.record.status and res.record.frames == ref.record.frames
    assert any(w.startswith("video.mp4 not written: ValueError: Error: at least 4 vertices")
               for w in res.record.warnings), res.record.warnings
    assert "video.mp4" not in _files(tmp_path)
    assert not [f for f in _files(tmp_path) if TEMPORARY.match(Path(f).name)]


def test_a_full_disk_ends_the_command_with_exit_3_and_one_line(tmp_path, monkeypatch, capsys):
    """`vs-mujoco run` on a disk that fills at trajectory.npz: exit 3, one line on stderr that
    names the folder, the file and the free space, no traceback; the folder holds the record
    and complete files only."""
    _full_disk_at(monkeypatch, "trajectory.npz")
    out = tmp_path / "q"
    code = main(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet",
                 "--no-video"])
    err = capsys.readouterr().err
    assert code == 3
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"error: {out}: trajectory.npz could not be written: No space "
                               "left on device (")
    r = json.loads((out / "result.json").read_text())
    assert r["status"] == "error" and r["stage"] == "output"
    files = _files(out)
    assert "trajectory.npz" not in files and "estimate.json" in files
    assert not [f for f in files if TEMPORARY.match(Path(f).name)], files
    assert not list(tmp_path.glob(".q.tmp-*"))  # the temporary folder is gone


def test_is_storage_fault_reads_errno_and_relayed_text():
    """ENOSPC, EDQUOT and EIO by errno or in a relayed message are storage faults; a
    permission error is not."""
    for n in (errno.ENOSPC, errno.EDQUOT, errno.EIO):
        assert atomic.is_storage_fault(OSError(n, os.strerror(n)))
    assert atomic.is_storage_fault(OSError("ffmpeg: No space left on device"))
    assert not atomic.is_storage_fault(PermissionError(errno.EACCES, "Permission denied"))
    assert not atomic.is_storage_fault(ValueError("at least 4 vertices required"))


def test_a_broken_pipe_to_ffmpeg_on_a_nearly_full_disk_is_a_full_disk(tmp_path, monkeypatch):
    """ffmpeg dies on a full disk and imageio only says "Broken pipe": a full disk when the
    filesystem has less than LOW_SPACE_BYTES left, not otherwise."""
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    pipe = OSError("[Errno 32] Broken pipe\n\nFFMPEG COMMAND:\nffmpeg -y ...")
    for free, full in ((0, True), (atomic.LOW_SPACE_BYTES - 1, True),
                       (atomic.LOW_SPACE_BYTES, False), (10 ** 10, False)):
        monkeypatch.setattr(shutil, "disk_usage", lambda p, f=free: usage(10 ** 11, 0, f))
        assert atomic.disk_full(tmp_path / "video.mp4", pipe) is full, free
        assert not atomic.disk_full(tmp_path / "video.mp4", ValueError("Broken pipe"))
