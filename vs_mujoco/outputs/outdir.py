"""Output folders that never delete what vs-mujoco did not write.

Every folder a command writes carries a marker, ``.vs-mujoco.json``: the command, the version
and the names of the entries that command wrote there. The policy (:class:`OutputFolder`):

* **Refused** (:class:`~vs_mujoco.exceptions.OutputError`, the CLI exits 2, nothing is touched):
  an ``--out`` that is the current folder or one of its ancestors, the folder holding the
  scene file or one of its ancestors, an existing file, or an existing folder that holds
  anything vs-mujoco did not write (an entry not in its marker, and not itself a marked
  vs-mujoco folder).
* **Written aside, then moved in.** Outputs go into a temporary sibling ``.NAME.tmp-*`` and are
  moved into place only at the end; the temporary folder is removed on every exit path
  (errors, Ctrl-C, SIGTERM; see :mod:`vs_mujoco.servo.signals`), and one left by a killed process
  is removed by the next command that writes to ``NAME``.
* **Replaced as a whole.** A command replaces exactly the entries its previous run listed in the
  marker, so a new ``run`` never leaves an earlier run's ``trajectory.npz`` beside its own
  ``result.json``; other commands' marked subfolders there (``out/<scene>/render/``, ...) are
  kept.
* **Locked.** A lock file ``.NAME.lock`` beside the folder (``flock``, released by the kernel
  if the process dies) makes a second command writing to the same folder fail at once. A lock
  whose writer (the pid in the file) is dead is stale: it is waited for while processes left
  over from that writer still hold it (a killed sweep's workers end within seconds), then
  taken.
* **Files complete or absent.** Each file is written aside and renamed into place
  (:mod:`vs_mujoco.outputs.atomic`); half files left by a killed command are removed by the
  next command that writes the folder. The final marker is written into space reserved when
  the temporary folder was made, so a full disk does not stop the outputs being moved in.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from types import TracebackType

from vs_mujoco import __version__
from vs_mujoco.exceptions import OutputError
from vs_mujoco.outputs.atomic import (
    is_storage_fault,
    is_temporary_file,
    publish,
    remove_temporaries,
    storage_error,
    temporary_sibling,
    write_text,
)

MARKER = ".vs-mujoco.json"
#: where a commit moves the previous run's entries, inside the temporary folder
_OLD = ".previous"
__all__ = ["MARKER", "FolderLock", "OutputFolder", "check_output_path", "is_marked", "publish",
           "read_marker", "temporary_sibling", "write_marker"]


def read_marker(folder: Path) -> dict | None:
    """The marker of a folder vs-mujoco wrote, or None (no marker, or not one of ours)."""
    try:
        m = json.loads((Path(folder) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(m, dict) or m.get("written_by") != "vs-mujoco":
        return None
    if not isinstance(m.get("entries"), list):
        return None
    return m


#: bytes a temporary folder's marker is padded to when it is made: the final marker is
#: written into that space at the end (:meth:`OutputFolder.commit`), so a full disk cannot
#: stop the outputs being moved into place
MARKER_RESERVE = 8192


def _marker_text(command: str, entries: list[str], temporary: bool) -> str:
    m = {"written_by": "vs-mujoco", "version": __version__, "command": command,
         "entries": sorted(entries), "temporary": temporary,
         "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    return json.dumps(m, indent=2) + "\n"


def write_marker(folder: Path, command: str, entries: list[str] | None = None,
                 temporary: bool = False) -> None:
    """Mark ``folder`` as written by vs-mujoco's ``command``; ``entries``: the names it wrote
    there (default: everything in it now). Written aside and renamed into place."""
    folder = Path(folder)
    if entries is None:
        entries = [p.name for p in folder.iterdir() if p.name != MARKER]
    text = _marker_text(command, entries, temporary)
    if temporary:  # space kept for the final marker (JSON allows the trailing blanks)
        text += " " * max(0, MARKER_RESERVE - len(text) - 1) + "\n"
    write_text(folder / MARKER, text)


def _rewrite_marker(folder: Path, command: str, entries: list[str]) -> None:
    """The final marker of a temporary folder, written over its reserved marker in place
    (no new disk space is needed when it fits)."""
    text = _marker_text(command, entries, False).encode()
    path = Path(folder) / MARKER
    if len(text) > path.stat().st_size:
        write_text(path, text.decode())
        return
    with open(path, "r+b") as f:
        f.write(text)
        f.truncate()


def add_marker_entry(folder: Path, name: str) -> None:
    """List ``name`` among the entries vs-mujoco wrote in ``folder``'s marker (nothing if the
    folder has no marker of ours, or lists it already): for a file written into a finished
    output folder, e.g. the sweep's ``index.html``, which a resumed sweep must not take for a
    user's file."""
    m = read_marker(folder)
    if m is None or name in m["entries"]:
        return
    m["entries"] = sorted([*m["entries"], name])
    write_text(Path(folder) / MARKER, json.dumps(m, indent=2) + "\n")


def is_marked(folder: Path) -> bool:
    """Whether ``folder`` is a folder vs-mujoco wrote (it has a valid marker)."""
    return Path(folder).is_dir() and read_marker(folder) is not None


def _within(a: Path, b: Path) -> bool:
    """Whether a == b or a lies inside b (both resolved)."""
    return a == b or b in a.parents


def foreign_entries(folder: Path, marker: dict | None) -> list[str]:
    """Entries of ``folder`` that vs-mujoco did not write: not listed in its marker, not the
    marker itself, and not marked vs-mujoco folders (other commands' outputs)."""
    listed = set(marker["entries"]) if marker else set()
    out = []
    for p in sorted(Path(folder).iterdir()):
        if p.name == MARKER or p.name in listed:
            continue
        if _is_our_scratch(p) or is_marked(p):
            continue
        out.append(p.name)
    return out


def _is_our_scratch(p: Path) -> bool:
    """A temporary or lock entry of ours (``.NAME.tmp-*`` with a marker, ``.NAME.lock``)."""
    if p.name.startswith(".") and p.name.endswith(".lock") and p.is_file():
        return True
    if is_temporary_file(p):
        return True
    return ".tmp-" in p.name and p.name.startswith(".") and is_marked(p)


def check_output_path(out: str | Path, scene_file: Path | None = None) -> Path:
    """Check that ``out`` may be written (see the module docstring); returns it resolved.

    Raises:
        OutputError: the folder is refused; the message says why and what to do.
    """
    raw = str(out)
    if raw.strip() == "":
        raise OutputError("--out is empty; give a folder name, e.g. --out out/run1")
    res = Path(raw).expanduser().resolve()
    for anc in res.parents:
        if anc.exists():
            if not anc.is_dir():
                raise OutputError(f"--out {raw!r} lies inside {anc}, which is a file, not a "
                                  "folder; choose another --out")
            break
    cwd = Path.cwd().resolve()
    if _within(cwd, res):
        what = "the current folder" if res == cwd else "an ancestor of the current folder"
        raise OutputError(f"--out {raw!r} is {what}; vs-mujoco writes its outputs into a "
                          "folder of their own, e.g. --out out/run1")
    if scene_file is not None:
        sf = Path(scene_file).resolve()
        if _within(sf.parent, res):
            raise OutputError(f"--out {raw!r} holds the scene file {scene_file}; choose a "
                              "folder of its own, e.g. --out out/run1")
    if res.exists() and not res.is_dir():
        raise OutputError(f"--out {raw!r} exists and is not a folder; choose another --out "
                          "or move the file away")
    if res.is_dir():
        marker = read_marker(res)
        foreign = foreign_entries(res, marker)
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            why = ("is not a vs-mujoco output folder" if marker is None
                   else "holds files vs-mujoco did not write")
            raise OutputError(f"--out {raw!r} {why} ({shown}); vs-mujoco replaces only "
                              "what it wrote: choose a new or empty folder, or move those "
                              "files away")
    return res


#: how long [s] a lock whose writer (the pid in the file) is dead is waited for: the dead
#: writer's workers still hold it until they notice (vs_mujoco.studies.sweep.map_tasks)
STALE_LOCK_WAIT_S = 15.0


def _alive(pid_text: str) -> bool:
    """Whether the process of the pid written in a lock file runs (True if unreadable)."""
    try:
        pid = int(pid_text)
        os.kill(pid, 0)
    except ValueError:
        return True
    except ProcessLookupError:
        return False
    except PermissionError:  # it runs, as another user
        return True
    return True


def _lock_or_wait_for_stale(fd: int) -> None:
    """``flock`` the lock file ``fd``; if another process holds it while the pid written in
    it is dead (a dead sweep's workers), wait up to :data:`STALE_LOCK_WAIT_S` for it.

    Raises:
        BlockingIOError: the lock is held (by a live writer, or still after the wait).
    """
    deadline = None
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip()
            now = time.monotonic()
            deadline = deadline or now + STALE_LOCK_WAIT_S
            if _alive(holder) or now > deadline:
                raise
            time.sleep(0.2)


class FolderLock:
    """An exclusive lock on writing ``folder``: ``flock`` on ``.NAME.lock`` beside it (the
    kernel releases it if the process dies; the file is removed on release). Use as a context
    manager, or :meth:`acquire` / :meth:`release`.

    Raises:
        OutputError: another process holds it (the message gives its pid).
    """

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.path = self.folder.parent / f".{self.folder.name}.lock"
        self._fd: int | None = None

    def acquire(self) -> None:
        for _ in range(10):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                _lock_or_wait_for_stale(fd)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                if not _alive(holder):
                    raise OutputError(
                        f"{self.folder} is locked by processes left over from pid {holder}, "
                        "which is no longer running (its workers exit within seconds of it); "
                        "wait and try again") from None
                raise OutputError(f"{self.folder} is being written by another vs-mujoco "
                                  f"(pid {holder}); wait for it to finish or choose another "
                                  "--out") from None
            # the file may have been unlinked by its previous holder between open and flock
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return
            os.close(fd)
        raise OutputError(f"could not lock {self.path}; try again")

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class OutputFolder:
    """A folder filled in a temporary sibling and moved over ``out`` when complete.

    Use as a context manager. On success (or, with ``keep_on_error``, on any exit) the new
    entries replace the ones the previous command listed in ``out``'s marker; the folder's
    other marked vs-mujoco subfolders are kept. Without ``keep_on_error``
    an exception discards the temporary folder and leaves ``out`` as it was.

    Attributes:
        out: the destination folder (resolved).
        tmp: the temporary folder to write into.
    """

    def __init__(self, out: str | Path, command: str, scene_file: Path | None = None,
                 keep_on_error: bool = False):
        self.out = check_output_path(out, scene_file)
        self.command = command
        self.keep_on_error = keep_on_error
        self._lock = FolderLock(self.out)
        parent = self.out.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._lock.acquire()
            self._remove_stale_tmp()
            if self.out.is_dir():
                remove_temporaries(self.out)  # our half files of a killed command
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=parent))
            write_marker(self.tmp, command, [], temporary=True)
        except OSError as e:
            self._lock.release()
            if is_storage_fault(e):
                raise storage_error(parent, e) from None
            raise OutputError(f"cannot write into {parent}: {e.strerror or e}; choose another "
                              "--out") from None

    def _remove_stale_tmp(self) -> None:
        # only our own temporary folders (marked) of this destination; we hold its lock
        for p in self.out.parent.glob(f".{self.out.name}.tmp-*"):
            if p.is_dir() and is_marked(p):
                shutil.rmtree(p, ignore_errors=True)

    # -- context ---------------------------------------------------------------------------
    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        from vs_mujoco.servo.signals import deferred

        with deferred():
            try:
                if exc_type is None or self.keep_on_error:
                    self.commit()
            finally:
                self.discard()
                self._lock.release()

    def commit(self) -> None:
        """Move the new entries into ``out``, replacing the previous run's entries there."""
        new = sorted(p.name for p in self.tmp.iterdir() if p.name not in (MARKER, _OLD))
        _rewrite_marker(self.tmp, self.command, new)
        if not self.out.exists():
            self.tmp.rename(self.out)
            return
        # check again at the end: the folder may have changed while we worked
        marker = read_marker(self.out)
        foreign = foreign_entries(self.out, marker)
        clash = [n for n in new if n in foreign]
        if clash:
            raise OutputError(f"{self.out} changed while vs-mujoco wrote it ({', '.join(clash)}"
                              " appeared there); the new outputs were not moved in")
        old = list(marker["entries"]) if marker else []
        trash = self.tmp / _OLD  # inside the marked temporary folder: removed with it
        trash.mkdir()
        for n in old:
            p = self.out / n
            if p.exists() or p.is_symlink():
                p.rename(trash / n)
        for n in new:
            (self.tmp / n).rename(self.out / n)
        shutil.rmtree(trash, ignore_errors=True)
        os.replace(self.tmp / MARKER, self.out / MARKER)

    def discard(self) -> None:
        """Remove the temporary folder (whatever is left in it)."""
        if self.tmp.exists():
            shutil.rmtree(self.tmp, ignore_errors=True)
