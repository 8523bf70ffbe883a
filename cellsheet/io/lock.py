"""One writer per output file: ``OUT.h5.lock`` beside it, held with ``flock``.

The lock file names its holder (host, pid, start time, command). Holding the lock is what
counts, not the file's existence: the kernel releases an ``flock`` when its process ends, however
it ends (SIGKILL included), so a lock left by a killed writer is taken over at once and a live
writer's never is. A second writer, an ``--overwrite`` or a ``--resume`` of a file whose
writer is alive is refused with one line naming that writer.

Release deletes the lock file while still holding it; a process that opened the old file in
the meantime sees, after it gets the lock, that the path no longer names what it locked,
and starts again (the usual unlink-while-locked protocol).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path

from ..errors import OutputError


def lock_path(path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".lock")


def read_holder(path) -> dict:
    """What the lock file of ``path`` says about its holder ({} if nothing readable)."""
    try:
        return json.loads(lock_path(path).read_text())
    except (OSError, ValueError):
        return {}


def _describe(holder: dict) -> str:
    if not holder:
        return "another process"
    where = f"pid {holder.get('pid', '?')} on {holder.get('host', '?')}"
    since = holder.get("started")
    if since:
        where += f", since {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(since))}"
    return where


class FileLock:
    """An exclusive, non-blocking lock on ``path`` (an output file)."""

    def __init__(self, path):
        self.path = Path(path)
        self.lock_file = lock_path(self.path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "FileLock":
        if self._fd is not None:
            return self
        try:
            self.lock_file.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the directory of {self.path}: "
                              f"{exc.strerror or exc}") from None
        for _ in range(20):
            try:
                fd = os.open(self.lock_file, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot lock {self.path}: {self.lock_file}: "
                                  f"{exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EACCES, errno.EAGAIN):
                    raise OutputError(
                        f"{self.path} is being written by {_describe(read_holder(self.path))} "
                        f"(lock {self.lock_file}); wait for it to finish or stop it "
                        "first") from None
                raise OutputError(f"cannot lock {self.path}: {exc.strerror or exc}") from None
            # the holder before us may have deleted the file we opened: lock the one on disk
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock_file).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            holder = {"host": socket.gethostname(), "pid": os.getpid(),
                      "started": time.time(), "command": " ".join(sys.argv)[:500]}
            try:
                os.ftruncate(fd, 0)
                os.write(fd, (json.dumps(holder) + "\n").encode())
            except OSError:  # the holder's name is a courtesy; the flock is the lock
                pass
            self._fd = fd
            return self
        raise OutputError(f"cannot lock {self.path}: its lock file keeps changing")

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if os.path.exists(self.lock_file) and \
                    os.fstat(fd).st_ino == os.stat(self.lock_file).st_ino:
                os.unlink(self.lock_file)
        except OSError:
            pass
        finally:
            os.close(fd)

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()

    def __del__(self):  # a writer dropped without close() must not keep its file locked
        try:
            self.release()
        except Exception:
            pass
