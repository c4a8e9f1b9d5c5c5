"""Tasks in worker processes, and the rows they leave.

:func:`map_tasks` runs a study's tasks (a sweep's scenes, the robustness study's cells) in
spawned worker processes that end with their parent however it ends (:func:`die_with_parent`:
a ``kill -9`` of the parent leaves no orphan holding memory). A task's row file is written
atomically (:func:`vs_mujoco.outputs.jsonio.write_json`), so after any kill it is complete or
absent; :func:`read_row` never takes a torn or garbled one for a finished task.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from vs_mujoco.exceptions import StorageError
from vs_mujoco.servo.records import RunRecord, Status

__all__ = ["PARENT_POLL_S", "die_with_parent", "map_tasks", "read_row",
           "stop_if_storage_failed"]


def stop_if_storage_failed(r: RunRecord) -> None:
    """A run whose outputs met a storage fault (disk full, I/O error: status ``error``, stage
    ``output``) is not a result, and the next run would meet it too: raise
    :class:`~vs_mujoco.exceptions.StorageError` before its row is written, so that the sweep
    stops and a rerun, with space, runs it again."""
    if r.status == Status.ERROR and r.stage == "output":
        raise StorageError(r.message.split("; the run itself ended")[0])


def read_row(path: Path, kind: type) -> Any | None:
    """A finished task's row file (a ``kind``: list or dict), or None if it is absent or not
    a complete row (a torn or garbled file is never read as data: the task runs again)."""
    try:
        row = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return row if isinstance(row, kind) else None


def map_tasks(fn: Callable[[Any], Any], tasks: list, jobs: int) -> Iterator[Any]:
    """``fn`` of every task, as each finishes: in this process when ``jobs`` <= 1, else in
    ``jobs`` spawned worker processes (each with its own renderer and GL context).

    When the caller stops early (Ctrl-C or SIGTERM raised in it, an exception, or it closes
    the iterator), the tasks not yet started are cancelled and only those already running
    are waited for (a pool's exit would otherwise run every queued task first)."""
    if jobs <= 1:
        for t in tasks:
            yield fn(t)
        return
    import multiprocessing as mp

    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                             initializer=die_with_parent, initargs=(os.getpid(),))
    try:
        for fut in as_completed([ex.submit(fn, t) for t in tasks]):
            yield fut.result()
    except BaseException:
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


#: how often [s] a worker's watchdog checks that its parent still runs
PARENT_POLL_S = 1.0


def die_with_parent(parent: int) -> None:
    """Make this worker process end when its parent (pid ``parent``) dies, however it dies
    (SIGKILL included): on Linux the kernel sends it SIGKILL (``prctl(PR_SET_PDEATHSIG)``),
    and everywhere a daemon thread checks ``os.getppid()`` every :data:`PARENT_POLL_S` s and
    ends the process when the parent has gone (a reparented worker's parent pid changes)."""
    import signal

    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL))
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="vs-mujoco-parent-watchdog", daemon=True).start()


