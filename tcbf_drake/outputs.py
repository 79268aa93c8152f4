"""Output folders that never claim more than they hold: atomic files, a lock, no symlinks.

Every file a command writes into its output folder goes through :func:`write_atomic`: the
bytes go to a fresh temporary name in the same folder (created with ``O_EXCL | O_NOFOLLOW``,
so a planted link is never opened), are flushed to disk (``fsync``), and are renamed onto the
final name (``os.replace``: a symlink planted at the final name is replaced, not followed); the
folder itself is synced after the rename. A reader sees the old file or the whole new one,
never a truncated one.

:class:`FolderLock` holds an exclusive ``flock`` on a lock file inside the folder for as long as
a command writes there, so that two commands never mix their outputs in one folder; a second
command fails at once with :class:`OutputError` (no waiting).
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from pathlib import Path

#: The lock file every writer of an output folder holds (:class:`FolderLock`); it stays in the
#: folder (removing it would let a waiting opener lock a dead inode), and a folder holding only
#: it counts as empty.
LOCK_NAME = ".tcbf.lock"


class OutputError(RuntimeError):
    """An output folder cannot be used: locked by another command, or not safe to write."""


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system syncs folders
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` (``str``: UTF-8) to ``path`` atomically (module docstring). On any error
    (a full disk: ``OSError`` with ``ENOSPC``; an interrupt) the temporary file is removed, an
    existing ``path`` is left as it was, and the error propagates."""
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(tmp, flags, 0o644)
    try:
        try:
            view = memoryview(raw)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


class FolderLock:
    """An exclusive, non-blocking ``flock`` on ``folder/``:data:`LOCK_NAME` (a context manager).

    Raises :class:`OutputError` if another process (or another open of the same folder in this
    process) holds it, or if the lock file is a symlink (it is opened with ``O_NOFOLLOW``)."""

    def __init__(self, folder: Path, what: str = "--out"):
        self.folder, self.what, self._fd = Path(folder), what, None

    def acquire(self) -> FolderLock:
        import fcntl

        path = self.folder / LOCK_NAME
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise OutputError(
                    f"{self.what}: {path} is a symlink; refusing to follow it"
                ) from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(
                    f"{self.what}: {self.folder} is being written by another tcbf-drake command; "
                    "wait for it or choose another folder"
                ) from None
            raise
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the description drops the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def contents(folder: Path) -> list[Path]:
    """The entries of ``folder`` other than the lock file."""
    return [p for p in Path(folder).iterdir() if p.name != LOCK_NAME]
