"""One writer per run folder: ``RUN/.lock``, held with ``fcntl.flock`` while train, defend or
``train --resume`` writes the run.

The kernel drops a flock when its process ends, however it ends (SIGKILL included), so a crashed
writer leaves no stale lock: the file stays, the lock does not. The file holds the writer's pid, for
the message a second writer gets.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import open_regular

LOCK_NAME = ".lock"


class RunLock:
    """``with RunLock(run_dir):`` holds the run's lock; a second holder is refused with one line.

    A folder the lock had to create is removed again on release if nothing but the lock was written
    into it (a command refused before its first write leaves nothing behind)."""

    def __init__(self, run_dir: str | Path, flag: str = "--out"):
        self.dir, self.flag = Path(run_dir), flag
        self.fd: int | None = None
        self.created = False

    def acquire(self) -> RunLock:
        if self.dir.exists() and not self.dir.is_dir():
            raise PixelpilotError(f"{self.flag} {self.dir} is a file, not a folder; choose a folder for the run")
        self.created = not self.dir.exists()
        self.top = self.dir  # the outermost folder this lock creates (parents of --out included)
        while self.created and not self.top.parent.exists():
            self.top = self.top.parent
        self.dir.mkdir(parents=True, exist_ok=True)
        try:
            self._lock()
        except BaseException:
            self._remove_created()
            raise
        return self

    def _remove_created(self) -> None:
        """Remove the folders this lock made if nothing but the lock was written into them."""
        if not self.created:
            return
        if {p.name for p in self.dir.iterdir()} <= {LOCK_NAME}:
            shutil.rmtree(self.dir, ignore_errors=True)
            d = self.dir.parent
            while d != self.top.parent and d.is_dir() and not any(d.iterdir()):
                d.rmdir()
                d = d.parent

    def _lock(self) -> None:
        path = self.dir / LOCK_NAME
        # O_NOFOLLOW and a regular file only: a .lock that is a link (or a FIFO) is not this run's, and
        # truncating it would truncate whatever it points to
        fd = open_regular(path, "lock file", "delete it (the run makes its own lock) and retry", follow=False,
                          flags=os.O_RDWR | os.O_CREAT)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            finally:
                os.close(fd)
            raise PixelpilotError(f"{self.dir} is being written by another pixelpilot process (pid {pid}); "
                                  "wait for it to finish or stop it, then retry") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd

    def release(self) -> None:
        if self.fd is None:
            return
        self._remove_created()
        os.close(self.fd)  # closing the descriptor drops the flock
        self.fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


__all__ = ["LOCK_NAME", "RunLock"]
