"""Creating files without ever following a link or truncating a file varigain did not write.

Every file varigain creates goes through this module:

* :func:`create` makes a new file and fails if anything (a file, a link, a dangling link)
  already has its name: ``O_CREAT | O_EXCL | O_NOFOLLOW``, so a planted link is never followed
  and a planted file never truncated.
* :func:`open_new` is the same for a writer that wants a file object (a figure, an archive).
* :func:`replace` writes a file whole: a new temporary file of a random name beside it, made
  by :func:`create`, then renamed over the destination. A rename replaces a link at the
  destination by the file (the link's target is untouched); it is used only for files inside
  folders varigain owns (a results folder being written, a store, a cache).
* :func:`lock` takes an exclusive ``flock`` on a lock file, creating it without following a
  link and refusing a file that is not one of varigain's own locks (a planted file or link,
  a hard link, someone else's file): it then stops with :class:`NotALock` and changes
  nothing.

Files are created with mode 0o666 less the umask, as ``open`` does.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import secrets
import signal
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

_NEW = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
#: What a varigain lock file holds: nothing, or the PID of the run that took it.
_LOCK_TEXT = re.compile(rb"\A(\d{1,12}\n)?\Z")


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def create(path: str | Path, data: bytes | str, mode: int = 0o666) -> None:
    """Create ``path`` holding ``data``; FileExistsError if any entry has that name.

    A failed write (disk full) removes the partial file before the error is raised.
    """
    raw = data.encode() if isinstance(data, str) else data
    fd = os.open(path, _NEW, mode)
    try:
        _write_all(fd, raw)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(path)
        raise
    os.close(fd)


def open_new(path: str | Path, mode: int = 0o666) -> BinaryIO:
    """A new file at ``path`` open for writing bytes, as :func:`create` makes it."""
    return os.fdopen(os.open(path, _NEW, mode), "wb")


def temporary_name(path: Path) -> Path:
    """A fresh hidden name beside ``path`` for writing it aside."""
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")


def replace(path: str | Path, data: bytes | str, mode: int = 0o666) -> None:
    """Write ``path`` whole: a new temporary file beside it, then renamed over it."""
    path = Path(path)
    while True:
        tmp = temporary_name(path)
        try:
            create(tmp, data, mode)
            break
        except FileExistsError:
            continue
    try:
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class Locked(Exception):
    """Another process holds the lock."""


class NotALock(Exception):
    """The lock's name holds something varigain did not write (the reason is the message)."""


def lock(path: Path) -> int:
    """An open descriptor of ``path`` holding an exclusive lock, with this PID written in it.

    The file is created if absent; an existing one is used only if it is a regular file of
    this user's with one name (no hard link) holding nothing or a PID, which is what a
    run killed outright leaves behind. Raises :class:`Locked` if another process holds it,
    :class:`NotALock` for anything else found at the name; neither changes a byte.
    """
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            if os.path.islink(path):
                raise NotALock(f"{path} is a symbolic link, not a varigain lock file") from None
            raise exc
        try:
            st = os.fstat(fd)
            why = _foreign(fd, st)
            if why:
                raise NotALock(f"{path} {why}")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise Locked(str(path)) from None
            # the holder before us may have unlinked the file between our open and our lock
            try:
                same = os.stat(path, follow_symlinks=False).st_ino == st.st_ino
            except FileNotFoundError:
                same = False
        except BaseException:
            os.close(fd)
            raise
        if same:
            os.ftruncate(fd, 0)  # a varigain lock (checked above), now ours
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return fd
        os.close(fd)


def _foreign(fd: int, st: os.stat_result) -> str:
    """Why the open file is not a varigain lock ("" when it is one)."""
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file, so not a varigain lock file"
    if st.st_nlink != 1:
        return "has other names (a hard link), so it is not a varigain lock file"
    if st.st_uid != os.geteuid():
        return "belongs to another user, so it is not this user's varigain lock file"
    head = os.pread(fd, 64, 0)
    if st.st_size > 16 or not _LOCK_TEXT.match(head):
        return "holds something other than a process id, so it is not a varigain lock file"
    return ""


def unlock(fd: int, path: Path) -> None:
    """Remove the lock file (if it is still the one ``fd`` holds) and release the lock."""
    try:
        if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
            os.unlink(path)
    except OSError:
        pass
    os.close(fd)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold off SIGINT, SIGTERM and SIGHUP (delivered on leaving), for steps that go together."""
    held = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
