"""Files that exist only when complete, and the storage faults that stop them.

Every file vs-mujoco writes goes through :func:`atomic_file`: its content is written into a
temporary sibling of a name of our own (``.NAME.<8 random characters>.tmp``, or with
NAME's suffix after it where a writer needs it, e.g. ffmpeg's ``.mp4``), flushed to the
disk (``fsync``) and renamed over ``NAME`` in one step, so that a kill, a full disk or an
I/O error at any moment leaves either the previous file or the new one, never a half one.
The temporary file is removed on every failure; one left by a killed process is removed by
:func:`remove_temporaries` when the folder is written again.

A write that fails because the machine's storage failed (:data:`STORAGE_ERRNOS`: the disk
or quota is full, an I/O error) is a *storage fault* (:func:`is_storage_fault`);
:func:`storage_error` turns it into a :class:`~vs_mujoco.exceptions.StorageError` whose one
line names the file and the space left on its filesystem.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from vs_mujoco.exceptions import StorageError

__all__ = ["LOW_SPACE_BYTES", "STORAGE_ERRNOS", "atomic_file", "disk_full", "first_line",
           "free_space", "is_storage_fault", "is_temporary_file", "publish",
           "remove_temporaries", "storage_error", "sync_file", "temporary_sibling",
           "write_bytes", "write_text"]

#: errno values of a storage fault: no space, quota exceeded, an I/O error of the device
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO})
#: the names of temporary files of ours (:func:`temporary_sibling`)
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?$")


def temporary_sibling(path: Path, keep_suffix: bool = False) -> Path:
    """A new, empty file of a name of our own beside ``path`` (``.NAME.XXXXXXXX.tmp``, with
    ``path``'s suffix appended if ``keep_suffix``), to write ``path``'s content into before
    :func:`publish` (no existing file is touched)."""
    path = Path(path)
    suffix = ".tmp" + (path.suffix if keep_suffix else "")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


def publish(tmp: Path, path: Path) -> None:
    """Give a :func:`temporary_sibling` the permissions of a newly created file (mkstemp made
    it 0600) and rename it to ``path`` in one step."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)


def sync_file(path: Path) -> None:
    """Flush a written file's content to the disk (``fsync``): a full disk or an I/O error
    that the writes did not report is reported here, before the file is renamed into place."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_file(path: Path, keep_suffix: bool = False) -> Iterator[Path]:
    """A temporary sibling of ``path`` to write into; when the block ends without an
    exception it is synced (:func:`sync_file`) and renamed over ``path``, otherwise removed.

    Raises:
        StorageError: the disk is full or failing (the file, and the space left, named).
        OSError: any other failure to write (the temporary file is removed all the same).
    """
    path = Path(path)
    try:
        tmp = temporary_sibling(path, keep_suffix)
    except OSError as e:
        raise storage_error(path, e) if is_storage_fault(e) else e from None
    try:
        yield tmp
        sync_file(tmp)
        publish(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(e, Exception) and is_storage_fault(e):
            raise storage_error(path, e) from None
        raise


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_file`)."""
    write_bytes(path, text.encode())


def is_storage_fault(e: BaseException) -> bool:
    """Whether ``e`` (or an exception it was raised from) is a storage fault: an ``OSError``
    with an errno of :data:`STORAGE_ERRNOS`, a :class:`StorageError`, or an error whose text
    carries such an errno's message (ffmpeg's "No space left on device", relayed by
    imageio)."""
    texts = [os.strerror(n) for n in STORAGE_ERRNOS]
    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        if isinstance(cur, StorageError):
            return True
        if isinstance(cur, OSError) and cur.errno in STORAGE_ERRNOS:
            return True
        if any(t in str(cur) for t in texts):
            return True
        cur = cur.__cause__ or cur.__context__
    return False


#: free space [bytes] under which a writer that died without saying why (ffmpeg's broken
#: pipe) is taken to have met a full disk
LOW_SPACE_BYTES = 1 << 20


def disk_full(path: Path, e: BaseException) -> bool:
    """Whether ``e``, raised while writing ``path``, is a storage fault: by its errno or text
    (:func:`is_storage_fault`), or a broken pipe to a writer process (ffmpeg) while the
    filesystem of ``path`` has less than :data:`LOW_SPACE_BYTES` left."""
    if is_storage_fault(e):
        return True
    if not isinstance(e, OSError) or "Broken pipe" not in str(e):
        return False
    p = Path(path).absolute().parent
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free < LOW_SPACE_BYTES
    except OSError:
        return False


def free_space(path: Path) -> str:
    """The space left on the filesystem of ``path`` (or of its nearest existing folder),
    e.g. ``"0 B free on /mnt/small"``; ``"free space unknown"`` if it cannot be read."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        free = shutil.disk_usage(p).free
    except OSError:
        return "free space unknown"
    mount = p if p.is_dir() else p.parent
    while not os.path.ismount(mount) and mount != mount.parent:
        mount = mount.parent
    units = ("B", "kB", "MB", "GB", "TB")
    v, k = float(free), 0
    while v >= 1000 and k < len(units) - 1:
        v, k = v / 1000, k + 1
    amount = f"{free} B" if k == 0 else f"{v:.1f} {units[k]}"
    return f"{amount} free on {mount}"


def storage_error(path: Path, e: BaseException, name: str | None = None) -> StorageError:
    """The :class:`StorageError` of a storage fault ``e`` while writing ``path``: one line
    with the file (``name``, default ``path``), the device's message and the free space."""
    if isinstance(e, StorageError):  # already one line: rename its file
        msg = str(e)
        if name is not None and e.path and msg.startswith(e.path):
            msg = name + msg[len(e.path):]
        return StorageError(msg, e.path)
    why = next((os.strerror(n) for n in sorted(STORAGE_ERRNOS)
                if os.strerror(n) in str(e)), None)
    if isinstance(e, OSError) and e.errno in STORAGE_ERRNOS:
        why = os.strerror(e.errno)
    return StorageError(f"{name or path} could not be written: {why or 'storage failed'} "
                        f"({free_space(Path(path).parent)})", str(path))


def first_line(e: BaseException) -> str:
    """The first line of an exception's message (imageio adds ffmpeg's command and log)."""
    return (str(e).splitlines() or [""])[0]


def is_temporary_file(p: Path) -> bool:
    """Whether ``p`` is a temporary file of ours (a :func:`temporary_sibling`'s name)."""
    return bool(_TEMPORARY.match(p.name)) and p.is_file() and not p.is_symlink()


def remove_temporaries(folder: Path) -> list[str]:
    """Remove the temporary files of ours (:func:`temporary_sibling`'s names) that a killed
    process left in ``folder``; returns their names. Nothing else is touched."""
    removed = []
    with contextlib.suppress(OSError):
        for p in Path(folder).iterdir():
            if is_temporary_file(p):
                with contextlib.suppress(OSError):
                    p.unlink()
                    removed.append(p.name)
    return sorted(removed)
